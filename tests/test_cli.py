"""The command line end to end, and every bad input: one line, non-zero exit, no traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        [sys.executable, "-m", "clearlane", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )


def run_here(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """:func:`run` in this process: for commands refused before or soon after they start
    (a subprocess spent 0.9 s importing clearlane, more than most refusals take). The
    entry point is the same (``clearlane.cli.main``: one-line errors, exit codes); its
    output is captured, and the signal handlers it installs are put back."""
    import contextlib
    import io
    import signal
    import traceback

    from clearlane import cli

    out, err = io.StringIO(), io.StringIO()
    names = [n for n in ("SIGTERM", "SIGHUP", "SIGINT") if hasattr(signal, n)]
    handlers = {n: signal.getsignal(getattr(signal, n)) for n in names}
    argv, code = sys.argv, 0
    sys.argv = ["clearlane", *args]
    try:
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            contextlib.chdir(cwd or os.getcwd()),
        ):
            try:
                cli.main()
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else int(e.code is not None)
            except Exception:
                traceback.print_exc()  # what the subprocess would have printed
                code = 1
    finally:
        sys.argv = argv
        for n, h in handlers.items():
            signal.signal(getattr(signal, n), h)
    return subprocess.CompletedProcess(["clearlane", *args], code, out.getvalue(), err.getvalue())


def assert_one_line_error(res: subprocess.CompletedProcess, *needles: str) -> None:
    assert res.returncode == 2, res.stderr
    err = res.stderr.strip()
    assert "Traceback" not in err
    last = err.splitlines()[-1]
    assert last.startswith("error: ")
    for n in needles:
        assert n in last, last


def test_help_lists_every_command():
    res = run("--help")
    assert res.returncode == 0
    for cmd in ("calibrate", "view", "detect", "run", "demo", "eval", "derain", "train"):
        assert cmd in res.stdout


@pytest.mark.parametrize(
    ("args", "needle"),
    [(["run", "x.mp4", "--no-such-option"], "No such option"), (["detect"], "Missing argument")],
)
def test_usage_errors_are_a_message_not_a_traceback(args, needle):
    res = run(*args)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and needle in res.stderr


def test_detect_bundled_clip_end_to_end(samples, tmp_path):
    out = tmp_path / "out"
    res = run("detect", str(samples / "udacity_clip.mp4"), "-o", str(out), "--debug")
    assert res.returncode == 0, res.stderr
    records = [json.loads(line) for line in (out / "lanes.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(60))
    assert sum(r["found"] for r in records) >= 57
    assert {"offset_m", "curvature_m", "confidence", "origin", "timings_ms"} <= set(records[0])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 60 and summary["found"] >= 57
    import av

    with av.open(str(out / "annotated.mp4")) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert sum(1 for _ in c.decode(stream)) == 60
    assert b"rc=cqp" in (out / "annotated.mp4").read_bytes()  # writers.ANNOTATED_QP
    assert "frames/s" in res.stdout
    assert not list(out.glob("*.part"))


def test_detect_images_and_no_track_and_basic(samples, tmp_path):
    out = tmp_path / "imgs"
    res = run(
        "detect",
        str(samples / "frames"),
        "-o",
        str(out),
        "--method",
        "basic",
        "--no-track",
        "--jsonl",
        str(tmp_path / "l.jsonl"),
    )
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in out.glob("*_lanes.jpg")) == [
        "straight_lines1_lanes.jpg",
        "test2_lanes.jpg",
        "test5_lanes.jpg",
    ]
    assert len((tmp_path / "l.jsonl").read_text().splitlines()) == 3


def test_folder_images_are_independent_unless_a_sequence(samples, tmp_path):
    res = run("detect", str(samples / "frames"), "-o", str(tmp_path / "a"))
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["tracking"] is False
    res = run("detect", str(samples / "frames"), "-o", str(tmp_path / "b"), "--sequence")
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["tracking"] is True


def test_demo_writes_its_outputs(tmp_path):
    res = run("demo", "-o", str(tmp_path / "demo"))
    assert res.returncode == 0, res.stderr
    clip = tmp_path / "demo" / "rainy_clip"
    assert (clip / "annotated.mp4").exists() and (clip / "report" / "index.html").exists()
    summary = json.loads((clip / "summary.json").read_text())
    assert summary["frames"] == 60 and summary["derained_frames"] > 0
    assert len(list((tmp_path / "demo" / "frames").glob("*_lanes.jpg"))) == 3


def test_eval_lanes_writes_tusimple_predictions(tmp_path, shared_data):
    root = shared_data / "tusimple" / "sample512"
    pred = tmp_path / "pred.json"
    res = run(
        "eval",
        "lanes",
        "--gt",
        str(root / "label_data.json"),
        "--root",
        str(root),
        "--save-pred",
        str(pred),
        "--json",
        str(tmp_path / "s.json"),
    )
    assert res.returncode == 0, res.stderr
    lines = [json.loads(x) for x in pred.read_text().splitlines()]
    assert len(lines) == 10
    assert {"lanes", "h_samples", "raw_file", "run_time"} <= set(lines[0])
    assert all(len(lane) == len(lines[0]["h_samples"]) for lane in lines[0]["lanes"])
    scores = json.loads((tmp_path / "s.json").read_text())
    assert 0.0 <= scores["ego_lanes"]["accuracy"] <= 1.0


def test_calibrate_cli_refuses_without_boards(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i}.png"), np.full((100, 120), 128, np.uint8))
    res = run_here("calibrate", str(tmp_path), "-o", str(tmp_path / "cam.json"))
    assert_one_line_error(res, "found in 0 of 3")
    assert not (tmp_path / "cam.json").exists()


def test_calibrate_cli_on_udacity_boards(tmp_path, shared_data):
    res = run(
        "calibrate",
        str(shared_data / "udacity" / "camera_cal"),
        "-o",
        str(tmp_path / "cam.json"),
        "--road-points",
        "204,719 583,460 700,460 1120,719",
    )
    assert res.returncode == 0, res.stderr
    assert "skipped" in res.stderr and "RMS" in res.stdout
    prof = json.loads((tmp_path / "cam.json").read_text())
    assert prof["calibration"]["rms_px"] < 1.5
    # no road points: the view is a guessed mounting, and the user is told how to check it
    res = run(
        "calibrate", str(shared_data / "udacity" / "camera_cal"), "-o", str(tmp_path / "g.json")
    )
    assert res.returncode == 0, res.stderr
    assert "assumes the camera 2 deg down" in res.stderr and "clearlane view" in res.stderr


@pytest.fixture
def bad_inputs(tmp_path):
    d = {}
    d["missing"] = tmp_path / "nope.mp4"
    (tmp_path / "seq").mkdir()
    d["sequence_pattern"] = tmp_path / "seq" / "%05d.png"
    (tmp_path / "corrupt.jpg").write_bytes(b"\xff\xd8garbage")
    d["corrupt_image"] = tmp_path / "corrupt.jpg"
    (tmp_path / "corrupt.mp4").write_bytes(os.urandom(4096))
    d["corrupt_video"] = tmp_path / "corrupt.mp4"
    (tmp_path / "notes.txt").write_text("not an image")
    d["non_image"] = tmp_path / "notes.txt"
    cv2.imwrite(str(tmp_path / "square.png"), np.zeros((600, 600, 3), np.uint8))
    d["wrong_aspect"] = tmp_path / "square.png"
    return d


@pytest.mark.parametrize(
    ("case", "needles"),
    [
        ("missing", ["nope.mp4", "no such file"]),
        ("sequence_pattern", ["%05d.png", "read from its folder", "--sequence"]),
        ("corrupt_image", ["corrupt.jpg", "not a readable image"]),
        ("corrupt_video", ["corrupt.mp4"]),
        ("non_image", ["notes.txt", "unknown input kind"]),
        ("wrong_aspect", ["square", "aspect ratio", "--camera auto"]),
    ],
)
def test_bad_inputs_fail_cleanly(bad_inputs, tmp_path, case, needles):
    out = tmp_path / "out"
    res = run_here("detect", str(bad_inputs[case]), "-o", str(out), "--camera", "udacity")
    assert_one_line_error(res, *needles)
    assert not out.exists()  # a refused run leaves nothing behind


@pytest.mark.parametrize("kind", ["gray", "rgba", "16bit", "half_size"])
def test_odd_but_valid_images_are_handled(samples, tmp_path, kind):
    img = cv2.imread(str(samples / "frames" / "test2.jpg"))
    if kind == "gray":
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif kind == "rgba":
        img = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    elif kind == "16bit":
        img = img.astype(np.uint16) * 257
    else:
        img = cv2.resize(img, (640, 360), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(tmp_path / "f.png"), img)
    # the Udacity camera's own frame: its profile, so that the width check means something
    res = run("detect", str(tmp_path / "f.png"), "-o", str(tmp_path / "out"), "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "out" / "lanes.jsonl").read_text())
    if kind != "gray":  # grey loses the yellow line's colour; finding it is not promised
        assert rec["found"]
        assert 3.0 <= rec["width_m"] <= 4.5


def test_bad_profile_is_named(tmp_path, samples):
    (tmp_path / "cam.json").write_text('{"image_size": [1280, 720], "calibration": {}}')
    res = run_here(
        "detect",
        str(samples / "frames" / "test2.jpg"),
        "--camera",
        str(tmp_path / "cam.json"),
        "-o",
        str(tmp_path / "o"),
    )
    assert_one_line_error(res, "cam.json")


def test_inputs_are_never_overwritten(tmp_path, samples):
    frames = tmp_path / "frames"
    frames.mkdir()
    src = samples / "frames" / "test2.jpg"
    (frames / "test2.jpg").write_bytes(src.read_bytes())
    res = run_here("detect", str(frames), "-o", str(frames))
    assert_one_line_error(res, "input folder")
    assert (frames / "test2.jpg").read_bytes() == src.read_bytes()


def test_unknown_method_lists_the_known_ones(samples, tmp_path):
    res = run_here(
        "detect", str(samples / "frames"), "--method", "magic", "-o", str(tmp_path / "o")
    )
    assert_one_line_error(res, "progressive, basic")


def test_help_shows_flags_as_flags():
    for cmd in ("detect", "run", "train"):
        res = run(cmd, "--help")
        assert res.returncode == 0, res.stderr
        assert "<bool>" not in res.stdout, cmd  # a flag takes no value
        if cmd == "run":
            assert "--no-rain-flicker" in res.stdout


def test_batch_takes_the_options_run_takes_for_a_quick_look():
    res = run("batch", "--help")
    assert res.returncode == 0 and "--max-frames" in res.stdout


def test_an_interrupted_run_exits_130_deaf_to_a_second_ctrl_c(monkeypatch):
    # a second Ctrl-C landing while the process left through SystemExit ended it by the
    # signal (-2 to a parent), not 130: once interrupted, main stops listening
    import signal

    from clearlane import cli

    class Interrupted:
        def main(self, **kw):
            return 130

    saved = {n: signal.getsignal(n) for n in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    monkeypatch.setattr(cli, "_command", lambda: Interrupted())
    monkeypatch.setattr(sys, "argv", ["clearlane", "detect", "x.mp4"])
    try:
        with pytest.raises(SystemExit) as e:
            cli.main()
        assert e.value.code == 130
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        for n, h in saved.items():
            signal.signal(n, h)
