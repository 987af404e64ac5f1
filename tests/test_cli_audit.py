"""The outside audit's cases (issue 14): each a one-line error with exit 2, no traceback,
nothing overwritten and nothing half-written that looks finished."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest

from test_cli import assert_one_line_error, run, run_here


@pytest.fixture
def clip(samples, tmp_path):
    dst = tmp_path / "in" / "clip.mp4"
    dst.parent.mkdir()
    shutil.copy(samples / "udacity_clip.mp4", dst)
    return dst


def test_run_into_the_folder_of_its_input_video_refuses_to_overwrite_it(tmp_path, clip):
    target = clip.parent / "annotated.mp4"
    shutil.copy(clip, target)
    before = target.read_bytes()
    res = run_here("detect", str(target), "-o", str(clip.parent), "--camera", "udacity")
    assert_one_line_error(res, "would overwrite an input")
    assert target.read_bytes() == before


def test_jsonl_pointed_at_the_input_is_refused(tmp_path, clip):
    before = clip.read_bytes()
    res = run_here(
        "detect", str(clip), "--jsonl", str(clip), "-o", str(tmp_path / "o"), "--camera", "udacity"
    )
    assert_one_line_error(res, "would overwrite an input")
    assert clip.read_bytes() == before


@pytest.mark.parametrize("command", ["synth", "derain"])
def test_synth_and_derain_into_the_inputs_folder_refuse(tmp_path, samples, command):
    src = tmp_path / "a.png"
    import cv2

    cv2.imwrite(str(src), cv2.imread(str(samples / "frames" / "test2.jpg")))
    before = src.read_bytes()
    res = run_here(command, str(src), "-o", str(tmp_path))
    assert_one_line_error(res, "a.png", "would overwrite an input")
    assert src.read_bytes() == before


def test_eval_outputs_pointed_at_their_inputs_are_refused(tmp_path, shared_data):
    root = tmp_path / "tu"
    shutil.copytree(shared_data / "tusimple" / "sample512", root)
    gt = root / "label_data.json"
    before = gt.read_bytes()
    res = run_here("eval", "lanes", "--gt", str(gt), "--root", str(root), "--save-pred", str(gt))
    assert_one_line_error(res, "would overwrite an input")
    assert gt.read_bytes() == before
    # "preds/" (a folder meant) was written as a file named preds
    res = run_here(
        "eval", "lanes", "--gt", str(gt), "--root", str(root), "--save-pred", f"{tmp_path}/preds/"
    )
    assert_one_line_error(res, "--save-pred", "name it .json")
    assert not (tmp_path / "preds").exists()
    rain12 = shared_data / "rain" / "rain12"
    pred, clean = tmp_path / "pred", tmp_path / "clean"
    shutil.copytree(rain12 / "rainy", pred)
    shutil.copytree(rain12 / "clean", clean)
    victim = sorted(clean.glob("*.png"))[0]
    before = victim.read_bytes()
    for flag in ("--plot", "--csv"):
        res = run_here("eval", "derain", "--pred", str(pred), "--gt", str(clean), flag, str(victim))
        assert_one_line_error(res, "would overwrite an input")
        assert victim.read_bytes() == before


def test_calibrate_output_pointed_at_a_board_photo_is_refused(tmp_path, shared_data):
    photos = tmp_path / "cal"
    shutil.copytree(shared_data / "udacity" / "camera_cal", photos)
    victim = sorted(photos.glob("*.jpg"))[0]
    before = victim.read_bytes()
    res = run_here("calibrate", str(photos), "-o", str(victim))
    assert_one_line_error(res, "would overwrite an input")
    assert victim.read_bytes() == before


def test_two_runs_into_one_folder_do_not_mix(tmp_path, samples):
    out = tmp_path / "o"
    cmd = [
        sys.executable,
        "-m",
        "clearlane",
        "detect",
        str(samples / "udacity_clip.mp4"),
        "-o",
        str(out),
        "--camera",
        "udacity",
    ]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out / ".clearlane.lock").exists() and time.time() < deadline:
        time.sleep(0.05)
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    first.communicate(timeout=120)
    assert first.returncode == 0
    if second.returncode != 0:  # it ran while the first held the folder
        assert_one_line_error(second, "another clearlane run")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 60


def png_claiming(width, height) -> bytes:
    def chunk(kind, data):
        body = kind + data
        return len(data).to_bytes(4, "big") + body + zlib.crc32(body).to_bytes(4, "big")

    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    idat = zlib.compress(b"\x00" * 3000)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_a_small_png_claiming_a_huge_size_is_a_clear_error(tmp_path):
    (tmp_path / "big.png").write_bytes(png_claiming(100000, 100000))
    res = run_here(
        "detect", str(tmp_path / "big.png"), "-o", str(tmp_path / "o"), "--camera", "udacity"
    )
    assert_one_line_error(res, "big.png")


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('{"image_size": ["a", 720]}', "not numeric"),
        ("[" * 100000 + "]" * 100000, "nested too deep"),
    ],
)
def test_bad_profiles_are_named(tmp_path, samples, text, needle):
    (tmp_path / "cam.json").write_text(text)
    res = run_here(
        "detect",
        str(samples / "frames" / "test2.jpg"),
        "--camera",
        str(tmp_path / "cam.json"),
        "-o",
        str(tmp_path / "o"),
    )
    assert_one_line_error(res, "cam.json", needle)


@pytest.mark.parametrize(
    ("record", "needle"),
    [
        ({"raw_file": "../../etc/passwd", "lanes": [], "h_samples": [1]}, "outside --root"),
        ({"raw_file": "/etc/passwd", "lanes": [], "h_samples": [1]}, "readable"),
        ({"raw_file": "a.jpg", "lanes": [], "h_samples": []}, "h_samples is empty"),
        ({"raw_file": "a.jpg", "lanes": [[1, 2]] * 40, "h_samples": [1, 2]}, "40 lanes"),
        ({"raw_file": "a.jpg", "lanes": "x", "h_samples": [1]}, "lists of finite pixel numbers"),
        ({"raw_file": 5, "lanes": [], "h_samples": [1]}, "raw_file"),
    ],
)
def test_bad_label_records_are_refused(tmp_path, record, needle):
    (tmp_path / "a.jpg").write_bytes(b"")
    (tmp_path / "labels.json").write_text(json.dumps(record) + "\n")
    res = run_here("eval", "lanes", "--gt", str(tmp_path / "labels.json"), "--root", str(tmp_path))
    assert_one_line_error(res, needle)


def test_same_stem_images_keep_their_own_outputs(tmp_path, samples):
    import cv2

    img = cv2.imread(str(samples / "frames" / "test2.jpg"))
    d = tmp_path / "in"
    d.mkdir()
    cv2.imwrite(str(d / "a.jpg"), img)
    cv2.imwrite(str(d / "a.png"), img)
    res = run("detect", str(d), "-o", str(tmp_path / "o"), "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    assert {p.name for p in (tmp_path / "o").glob("*_lanes.jpg")} == {
        "a_jpg_lanes.jpg",
        "a_png_lanes.jpg",
    }


def test_an_onnx_model_of_another_output_shape_is_refused(tmp_path, samples):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    # rainy (N, 3, H, W) -> a single channel: a "derainer" that would write grey images
    node = helper.make_node("ReduceMean", ["rainy"], ["derained"], axes=[1], keepdims=1)
    graph = helper.make_graph(
        [node],
        "g",
        [helper.make_tensor_value_info("rainy", TensorProto.FLOAT, ["n", 3, "h", "w"])],
        [helper.make_tensor_value_info("derained", TensorProto.FLOAT, ["n", 1, "h", "w"])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, tmp_path / "grey.onnx")
    (tmp_path / "grey.json").write_text(json.dumps({"receptive_field_px": 1}))
    res = run_here(
        "derain",
        str(samples / "frames" / "test2.jpg"),
        "-o",
        str(tmp_path / "o"),
        "--model",
        str(tmp_path / "grey.onnx"),
    )
    assert_one_line_error(res, "grey.onnx", "returned shape")
    assert not list((tmp_path / "o").glob("*.png")) if (tmp_path / "o").exists() else True


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_like_ctrl_c(tmp_path, samples, sig):
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "clearlane",
            "run",
            str(samples / "udacity_clip.mp4"),
            "-o",
            str(out),
            "--derain",
            "rrbc_fast",
            "--camera",
            "udacity",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        # a suite started under nohup or in the background hands its children SIGHUP or
        # SIGINT ignored, and the CLI rightly keeps an ignored signal ignored
        preexec_fn=lambda: signal.signal(sig, signal.SIG_DFL),
    )
    deadline = time.time() + 60
    while time.time() < deadline:
        part = out / "lanes.jsonl.part"
        if part.exists() and part.read_text().count("\n") >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert not list(out.glob("*.part"))  # everything finalised under its real name
    records = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    assert 3 <= len(records) < 60
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(records) and "interrupted" in summary["warnings"][-1]
    assert summary["ended"] == "interrupted"
    assert "outputs are valid up to the last frame written" in err


def test_ctrl_c_while_setting_up_says_nothing_was_written(tmp_path, samples, monkeypatch, capsys):
    """Ctrl-C before the outputs open (the view's set-up derains rainy frames first, which
    takes seconds) said the outputs were valid, with no output folder there."""
    import clearlane.runner
    from clearlane import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(clearlane.runner, "camera_for", interrupted)
    out = tmp_path / "o"
    clip = str(samples / "udacity_clip.mp4")
    monkeypatch.setattr(sys, "argv", ["clearlane", "run", clip, "-o", str(out)])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 130
    assert capsys.readouterr().err.strip() == "interrupted before any output was written"
    assert not out.exists()


def test_a_truncated_web_layout_mp4_says_so(tmp_path, samples):
    from test_cli_stream import faststart_copy

    full = faststart_copy(samples / "udacity_clip.mp4", tmp_path / "web.mp4")
    data = full.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])  # index first, so the start still plays
    out = tmp_path / "o"
    res = run_here("detect", str(cut), "-o", str(out), "--camera", "udacity")
    assert_one_line_error(res, "cut.mp4", "a truncated file?")
    records = (out / "lanes.jsonl").read_text().splitlines()
    assert 5 < len(records) < 60
    summary = json.loads((out / "summary.json").read_text())
    assert any("truncated" in w for w in summary["warnings"])


def test_a_short_truncated_clip_sets_up_its_camera_from_the_frames_before_the_cut(
    tmp_path, samples
):
    """The set-up's first seconds reach the cut of a clip this short: the frames before it
    set the view up, and the run ends as with a profile, outputs kept and the cut named."""
    from test_cli_stream import faststart_copy

    full = faststart_copy(samples / "udacity_clip.mp4", tmp_path / "web.mp4")
    data = full.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / "o"
    res = run_here("detect", str(cut), "-o", str(out), "--no-video")
    assert_one_line_error(res, "cut.mp4", "a truncated file?")
    assert "camera auto: confidence" in res.stdout + res.stderr
    records = (out / "lanes.jsonl").read_text().splitlines()
    assert 5 < len(records) < 60 and (out / "camera.json").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(records)
    assert any("truncated" in w for w in summary["warnings"])


def test_run_with_the_network_keeps_every_frame_before_a_cut(tmp_path, samples):
    """The frames the network still had in flight when the reader hit the cut were dropped
    (a 10-frame cut kept 8): run keeps as many as detect."""
    from clearlane.io.sources import iter_frames
    from test_cli_stream import faststart_copy

    full = faststart_copy(samples / "udacity_clip.mp4", tmp_path / "web.mp4")
    data = full.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 4])
    counts = {}
    for cmd, *more in (("detect", "--no-video"), ("run", "--derain", "rrbc_fast_s2")):
        out = tmp_path / cmd
        res = run_here(
            cmd, str(cut), "-o", str(out), "--camera", "udacity", "--video-scale", "0.25", *more
        )
        assert_one_line_error(res, "cut.mp4", "a truncated file?")
        counts[cmd] = len((out / "lanes.jsonl").read_text().splitlines())
        assert f"the {counts[cmd]} frames" in res.stderr
    assert counts["run"] == counts["detect"] > 3, counts
    # derain's video of the frames before the cut is kept too (it was deleted)
    res = run_here("derain", str(cut), "-o", str(tmp_path / "d"))
    assert_one_line_error(res, "cut.mp4", "a truncated file?", "derained.mp4 holds")
    frames = list(iter_frames(tmp_path / "d" / "derained.mp4"))
    assert len(frames) == counts["detect"]


def test_a_truncated_matroska_clip_says_so_in_detect_and_derain(tmp_path, samples):
    # Matroska lists no frame count; its header's duration still says what it held
    import cv2

    from clearlane.io.sources import iter_frames
    from synthetic import encode_video

    small = [cv2.resize(f.image, (320, 180)) for f in iter_frames(samples / "udacity_clip.mp4")]
    mkv = encode_video(tmp_path / "full.mkv", small)
    data = mkv.read_bytes()
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[: len(data) // 2])
    res = run_here(
        "detect", str(cut), "-o", str(tmp_path / "o"), "--camera", "udacity", "--no-video"
    )
    assert_one_line_error(res, "cut.mkv", "s into its 2.4 s")
    res = run_here("derain", str(cut), "-o", str(tmp_path / "d"))
    assert_one_line_error(res, "cut.mkv", "s into its 2.4 s", "derained.mp4 holds")
    whole = run("detect", str(mkv), "-o", str(tmp_path / "w"), "--camera", "udacity", "--no-video")
    assert whole.returncode == 0, whole.stderr
    # a variable rate (a phone's, a screen recorder's): 20 frames cover the whole 1.2 s
    # that the header says, which its nominal 30 frames/s would count as 35 frames
    steps = np.random.default_rng(1).choice([33, 33, 66, 100], 20)
    vfr = encode_video(
        tmp_path / "vfr.mkv", small[:20], rate=30, stamps_ms=[0, *np.cumsum(steps)[:-1]]
    )
    for cmd, *more in (("detect", "--camera", "udacity", "--no-video"), ("derain",)):
        res = run(cmd, str(vfr), "-o", str(tmp_path / f"v{cmd}"), *more)
        assert res.returncode == 0 and "truncated file" not in res.stdout + res.stderr, res.stderr


def test_detect_after_run_leaves_no_stale_report(tmp_path, samples):
    out = tmp_path / "o"
    clip = samples / "udacity_clip.mp4"
    res = run("run", str(clip), "-o", str(out), "--camera", "udacity", "--derain", "none")
    assert res.returncode == 0, res.stderr
    assert (out / "report" / "index.html").exists() and (out / "annotated.mp4").exists()
    res = run("detect", str(clip), "-o", str(out), "--camera", "udacity", "--no-video")
    assert res.returncode == 0, res.stderr
    assert not (out / "report").exists() and not (out / "annotated.mp4").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["outputs"]) == {"jsonl", "summary"}


def test_a_run_of_other_images_removes_the_pictures_an_earlier_run_left(tmp_path, samples):
    import shutil

    frames = sorted((samples / "frames").glob("*.jpg"))[:3]
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    for f in frames[:2]:
        shutil.copy(f, a / f.name)
    shutil.copy(frames[2], b / frames[2].name)
    out = tmp_path / "o"
    assert run("detect", str(a), "-o", str(out), "--camera", "udacity").returncode == 0
    (out / "mine_lanes.jpg").write_bytes(b"a user's own file")
    res = run("detect", str(b), "-o", str(out), "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    left = sorted(p.name for p in out.glob("*_lanes.jpg"))
    assert left == sorted([f"{frames[2].stem}_lanes.jpg", "mine_lanes.jpg"])
    # the same when the first run's JSON lines went elsewhere (--jsonl): they name its
    # pictures, and are read where they are
    out2 = tmp_path / "o2"
    args = ["--camera", "udacity"]
    jsonl = ["--jsonl", str(tmp_path / "elsewhere" / "a.jsonl")]
    assert run("detect", str(a), "-o", str(out2), *args, *jsonl).returncode == 0
    assert run("detect", str(b), "-o", str(out2), *args).returncode == 0
    assert sorted(p.name for p in out2.glob("*_lanes.jpg")) == [f"{frames[2].stem}_lanes.jpg"]


@pytest.fixture
def mounted(tmp_path):
    """A tiny tmpfs (``mounted("size=96k")``): a real full disk or read-only folder. Needs
    the right to mount (root in a container that allows it); skipped otherwise."""
    points = []

    def mount(options: str):
        point = tmp_path / f"mnt{len(points)}"
        point.mkdir()
        res = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)], capture_output=True
        )
        if res.returncode:
            pytest.skip("cannot mount a tmpfs here")
        points.append(point)
        return point

    yield mount
    for p in points:
        subprocess.run(["umount", "-l", str(p)], capture_output=True)


@pytest.mark.parametrize(
    "command",
    [
        ("detect", "CLIP", "--camera", "udacity"),
        ("detect", "CLIP", "--camera", "udacity", "--no-video"),
        ("run", "CLIP", "--camera", "udacity", "--report"),
        ("derain", "FRAMES"),
        ("synth", "FRAMES"),
    ],
)
def test_a_full_disk_is_one_line_naming_the_file_and_leaves_no_scraps(mounted, samples, command):
    disk = mounted("size=96k")
    out = disk / "out"
    args = [
        {"CLIP": str(samples / "udacity_clip.mp4"), "FRAMES": str(samples / "frames")}.get(a, a)
        for a in command
    ]
    res = run_here(*args, "-o", str(out))
    assert_one_line_error(res, str(out), "the disk is full", "-o")
    assert not list(disk.rglob("*.part"))  # scraps would hold the space the user needs
    # what is left is whole: finished files parse, never a cut one
    for f in out.rglob("*.jsonl") if out.exists() else ():
        for line in f.read_text().splitlines():
            json.loads(line)
    for f in out.rglob("*.json") if out.exists() else ():
        json.loads(f.read_text())


@pytest.mark.parametrize("command", ["detect", "derain"])
def test_a_read_only_output_folder_is_one_line(mounted, samples, command):
    ro = mounted("ro,size=64k")
    src = samples / ("udacity_clip.mp4" if command == "detect" else "frames")
    res = run_here(command, str(src), "-o", str(ro / "out"))
    assert_one_line_error(res, str(ro / "out"), "read-only", "-o")


def test_a_failed_encoder_write_is_named_and_removes_the_runs_scraps(
    tmp_path, samples, monkeypatch
):
    """The same without mounting anything: the encoder's write fails as on a full disk."""
    import errno

    from clearlane.errors import ClearlaneError
    from clearlane.io.writers import VideoWriter
    from clearlane.runner import run_to_outputs

    def full(self, frame):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(VideoWriter, "_encode", full)
    out = tmp_path / "out"
    with pytest.raises(ClearlaneError, match=r"annotated\.mp4: No space left.*disk is full"):
        run_to_outputs(samples / "udacity_clip.mp4", out, camera="udacity")
    assert not out.exists()  # nothing was finished, so the folder goes too


# -- the second audit (session 8): more cases, each one line and exit 2 ----------------


@pytest.fixture
def frame(samples, tmp_path):
    dst = tmp_path / "f.jpg"
    shutil.copy(samples / "frames" / "test2.jpg", dst)
    return dst


def test_jsonl_at_a_folder_is_refused_before_any_output(tmp_path, frame):
    (tmp_path / "jdir").mkdir()
    out = tmp_path / "out"
    res = run_here(
        "detect",
        str(frame),
        "-o",
        str(out),
        "--camera",
        "udacity",
        "--jsonl",
        str(tmp_path / "jdir"),
    )
    assert_one_line_error(res, "jdir", "is a folder")
    assert not out.exists() and not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("name", ["summary.json", "f_lanes.jpg", "annotated.mp4"])
def test_jsonl_at_one_of_the_runs_own_outputs_is_refused(tmp_path, frame, name):
    out = tmp_path / "out"
    res = run_here(
        "detect", str(frame), "-o", str(out), "--camera", "udacity", "--jsonl", str(out / name)
    )
    assert_one_line_error(res, name, "own outputs")


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--threads", "99999"], ["--threads 99999", "1..256"]),
        (["--focal-px", "1e-6"], ["--focal-px", "px for a"]),
        (["--focal-px", "1e12"], ["--focal-px", "px for a"]),
        (["--rain-every", "0"], ["--rain-every 0"]),
        (["--lines-beyond", "5"], ["--lines-beyond 5"]),
    ],
)
def test_run_options_out_of_range_are_refused(tmp_path, frame, args, needles):
    res = run_here("run", str(frame), "-o", str(tmp_path / "o"), *args)
    assert_one_line_error(res, *needles)
    assert not (tmp_path / "o").exists()


def test_an_output_path_under_a_file_says_so(tmp_path, frame):
    blocker = tmp_path / "afile.txt"
    blocker.write_text("x")
    for args in (
        ["synth", str(frame), "-o", str(blocker)],
        ["derain", str(frame), "-o", str(blocker)],
    ):
        res = run_here(*args)
        assert_one_line_error(res, "afile.txt", "choose another path")
    res = run_here("detect", str(frame), "-o", str(blocker / "out"), "--camera", "udacity")
    assert_one_line_error(res, "afile.txt", "not a folder")
    assert blocker.read_text() == "x"


def test_a_1x1_image_is_called_too_small(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "p.png"), np.zeros((1, 1, 3), np.uint8))
    res = run_here(
        "detect", str(tmp_path / "p.png"), "-o", str(tmp_path / "o"), "--camera", "udacity"
    )
    assert_one_line_error(res, "p.png", "too small")


def test_camera_auto_on_a_blank_video_names_it(tmp_path):
    from clearlane.io.writers import VideoWriter

    clip = tmp_path / "grey.mp4"
    with VideoWriter(clip, fps=25) as w:
        for _ in range(10):
            w.write(np.full((360, 640, 3), 120, np.uint8))
    res = run_here("detect", str(clip), "-o", str(tmp_path / "o"))
    assert_one_line_error(res, "grey.mp4", "cannot set up the view")


def test_export_refuses_its_own_input_and_names_without_onnx(tmp_path):
    ck = tmp_path / "ck.pt"
    ck.write_bytes(b"not a checkpoint")
    res = run_here("export", str(ck), "-o", str(ck))
    assert_one_line_error(res, "ck.pt", ".onnx")
    res = run_here("export", str(ck), "-o", str(tmp_path / "model"))
    assert_one_line_error(res, "must end in .onnx")
    assert ck.read_bytes() == b"not a checkpoint"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--batch", "0"], "--batch 0"),
        (["--patch", "0"], "--patch 0"),
        (["--val-every", "0"], "--val-every 0"),
        (["--steps", "0"], "--steps 0"),
        (["--lr", "nan"], "--lr nan"),
        (["--resume"], "nothing to resume"),
    ],
)
def test_train_options_are_checked_before_anything_is_written(tmp_path, frame, args, needle):
    pytest.importorskip("torch")
    out = tmp_path / "run"
    res = run_here("train", "--data", str(frame), "-o", str(out), *args)
    assert_one_line_error(res, needle)
    assert not out.exists()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--pattern", "2x2"], "at least 3x3"),
        (["--square-size", "0"], "--square-size 0"),
        (["--square-size", "nan"], "--square-size nan"),
        (["--bev-size", "10x"], "e.g. 480x480"),  # a size's example, not a chessboard's
        (["--pattern", "9"], "e.g. 9x6"),
        # before the boards are looked for (minutes on a big set), not after
        (["--road-points", "1,2 3,4"], "need 4 points"),
    ],
)
def test_calibrate_options_are_checked(tmp_path, frame, args, needle):
    res = run_here("calibrate", str(frame), "-o", str(tmp_path / "c.json"), *args)
    assert_one_line_error(res, needle)


def test_serve_refuses_a_folder_that_is_not_there_and_makes_none(tmp_path):
    pytest.importorskip("fastapi")
    res = run_here("serve", str(tmp_path / "rusn"))
    assert_one_line_error(res, "rusn: no such folder", "mkdir -p")
    assert not (tmp_path / "rusn").exists()


def test_a_missing_profile_file_is_called_missing(tmp_path, samples):
    frame = str(samples / "frames" / "test2.jpg")
    res = run_here("detect", frame, "--camera", str(tmp_path / "camera.json"), "-o", str(tmp_path))
    assert_one_line_error(res, "camera.json: no such file", "--camera auto wrote")


def test_serve_refuses_a_bad_or_busy_port(tmp_path):
    pytest.importorskip("fastapi")
    import socket

    res = run_here("serve", str(tmp_path), "--port", "99999")
    assert_one_line_error(res, "--port 99999")
    res = run_here("serve", str(tmp_path), "--max-upload-mb", "-1")
    assert_one_line_error(res, "--max-upload-mb -1")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        res = run_here("serve", str(tmp_path), "--port", str(port))
    assert_one_line_error(res, f"127.0.0.1:{port}", "cannot listen")


def test_synth_refuses_an_absurd_density_and_names_unknown_fields(tmp_path, frame):
    res = run_here("synth", str(frame), "-o", str(tmp_path / "s"), "--param", "density=1e12")
    assert_one_line_error(res, "density")
    res = run_here("synth", str(frame), "-o", str(tmp_path / "s"), "--param", "foo=1")
    assert_one_line_error(res, "no field 'foo'", "density")


def test_derain_refuses_a_tile_smaller_than_its_overlap(tmp_path, frame):
    res = run_here("derain", str(frame), "-o", str(tmp_path / "d"), "--tile", "8")
    assert_one_line_error(res, "tile_px 8 (--tile)")


def _eval_derain(tmp_path, *args):
    """``eval derain`` of the ``p`` folder against the ``g`` folder under ``tmp_path``."""
    return run("eval", "derain", "--pred", str(tmp_path / "p"), "--gt", str(tmp_path / "g"), *args)


def _pngs(folder, arrays):
    import cv2

    folder.mkdir()
    for k, a in enumerate(arrays):
        cv2.imwrite(str(folder / f"{k}.png"), a)


def test_eval_derain_small_images_bad_crop_and_identical_pairs(tmp_path):
    rng = np.random.default_rng(0)
    big = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
    # a 300x1 image reads, and stopped the set (to_bgr8 refuses under 2x2): now skipped
    small = [np.zeros((4, 4, 3), np.uint8), np.zeros((1, 300, 3), np.uint8)]
    _pngs(tmp_path / "p", [big, *small])
    _pngs(tmp_path / "g", [big, *small])
    assert_one_line_error(_eval_derain(tmp_path, "--crop-border", "-5"), "--crop-border -5")
    # refused before the scoring, not a matplotlib traceback after it
    res = _eval_derain(tmp_path, "--plot", str(tmp_path / "p.txt"))
    assert_one_line_error(res, "--plot", "picture file", ".png")
    assert "psnr" not in res.stdout.lower()
    out = tmp_path / "scores.json"
    res = _eval_derain(tmp_path, "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "under the 11x11" in res.stderr  # the 4x4 pair is skipped, said so
    scores = json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert len(scores["rows"]) == 1 and "300x1 px after cropping" in res.stderr
    assert scores["rows"][0]["psnr"] is None and "identical" in scores["note"]
    # one identical pair among others: the mean PSNR is theirs, not infinite
    noisy = np.clip(big.astype(int) + rng.integers(-3, 4, big.shape), 0, 255).astype(np.uint8)
    _pngs(tmp_path / "p2", [big, noisy])
    _pngs(tmp_path / "g2", [big, big])
    args = ["eval", "derain", "--pred", str(tmp_path / "p2"), "--gt", str(tmp_path / "g2")]
    res = run(*args, "--json", str(out), "--plot", str(tmp_path / "psnr.png"))
    assert res.returncode == 0, res.stderr
    assert "1 of 2 pairs are identical" in res.stderr and "Warning" not in res.stderr
    scores = json.loads(out.read_text())
    assert scores["mean"]["psnr"] == pytest.approx(scores["rows"][1]["psnr"])
    assert (tmp_path / "psnr.png").stat().st_size > 0
    # what a paper needs beside the means: n, spread, where from, by which version
    assert scores["n"] == 2 and scores["std"]["psnr"] is None  # one finite PSNR only
    assert scores["std"]["ssim"] > 0 and scores["clearlane_version"]
    assert scores["gt"].endswith("g2") and "not rounded" in scores["protocol"]
    res = run(*args, "--json", str(out), "--round-y")
    assert res.returncode == 0, res.stderr
    rounded = json.loads(out.read_text())
    assert "rounded to 8 bits" in rounded["protocol"] and rounded["round_y"] is True
    assert rounded["rows"][1]["psnr"] != pytest.approx(scores["rows"][1]["psnr"], abs=1e-6)


def test_eval_derain_keeps_its_columns_with_long_names(tmp_path):
    import cv2

    rng = np.random.default_rng(1)
    for folder in ("p", "g"):
        (tmp_path / folder).mkdir()
    for name in ("a.png", "a_rather_long_file_name_from_a_benchmark.png"):
        clean = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
        cv2.imwrite(str(tmp_path / "g" / name), clean)
        cv2.imwrite(
            str(tmp_path / "p" / name), np.clip(clean.astype(int) + 3, 0, 255).astype(np.uint8)
        )
    res = _eval_derain(tmp_path)
    assert res.returncode == 0, res.stderr
    table = [ln for ln in res.stdout.splitlines() if ln.split()[:1] in (["image"], ["a"], ["mean"])]
    table += [ln for ln in res.stdout.splitlines() if ln.startswith("a_rather")]
    assert len(table) == 4 and len({len(ln.split("   (")[0]) for ln in table}) == 1


def test_eval_derain_reads_a_16_bit_pair_at_one_scale(tmp_path):
    # a rainy 16-bit frame whose streak pixels reach 30000, and its derained copy without
    # them, under 4096: read each at its own depth, the copy came out 16x brighter
    rng = np.random.default_rng(3)
    clean = rng.integers(0, 4096, (64, 64, 3)).astype(np.uint16)
    rainy = clean.copy()
    rainy[10:40, 20] = 30000
    _pngs(tmp_path / "g", [rainy])
    _pngs(tmp_path / "p", [clean])
    out = tmp_path / "s.json"
    res = _eval_derain(tmp_path, "--json", str(out))
    assert res.returncode == 0, res.stderr
    # the streak alone keeps them apart; read each at its own depth: 7.3 dB
    assert json.loads(out.read_text())["mean"]["psnr"] > 25


@pytest.mark.parametrize("value", ["NaN", "1e300"])
def test_label_coordinates_must_be_finite_pixels(tmp_path, value):
    labels = tmp_path / "l.json"
    labels.write_text(f'{{"raw_file": "a.jpg", "lanes": [[{value}, 10]], "h_samples": [1, 2]}}\n')
    res = run_here("eval", "lanes", "--gt", str(labels), "--root", str(tmp_path))
    assert_one_line_error(res, "finite pixel numbers")


def test_a_corrupt_labelled_image_is_scored_as_a_miss_not_the_end(tmp_path, samples):
    import shutil

    for name in ("a.jpg", "b.jpg"):
        shutil.copy(samples / "frames" / "test2.jpg", tmp_path / name)
    (tmp_path / "b.jpg").write_bytes((tmp_path / "b.jpg").read_bytes()[:2000])  # cut off
    labels = tmp_path / "l.json"
    rec = {"lanes": [[300, 310]], "h_samples": [600, 700]}
    labels.write_text(
        "".join(json.dumps({"raw_file": n, **rec}) + "\n" for n in ("a.jpg", "b.jpg"))
    )
    out = tmp_path / "s.json"
    args = ["--gt", str(labels), "--root", str(tmp_path), "--json", str(out)]
    res = run_here("eval", "lanes", *args, "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    assert "1 of 2 labelled images could not be read" in res.stderr
    scores = json.loads(out.read_text())
    assert scores["unreadable_images"] == 1 and scores["missing_images"] == 0
    assert [f["status"] for f in scores["per_frame"]][1] == "image unreadable"


def test_eval_lanes_names_a_missing_root(tmp_path):
    labels = tmp_path / "l.json"
    labels.write_text('{"raw_file": "a.jpg", "lanes": [[1, 10]], "h_samples": [1, 2]}\n')
    res = run_here("eval", "lanes", "--gt", str(labels), "--root", str(tmp_path / "nope"))
    assert_one_line_error(res, "nope", "--root")


def test_a_model_without_its_metadata_names_the_model(tmp_path, frame):
    (tmp_path / "m.onnx").write_bytes(b"")
    res = run_here(
        "derain", str(frame), "-o", str(tmp_path / "d"), "--model", str(tmp_path / "m.onnx")
    )
    assert_one_line_error(res, "m.onnx", "clearlane export")


def test_batch_checks_its_options_once_before_starting(tmp_path, samples):
    pytest.importorskip("dask")
    res = run_here(
        "batch",
        str(samples / "udacity_clip.mp4"),
        "-o",
        str(tmp_path / "b"),
        "--no-dashboard",
        "--camera",
        str(tmp_path / "nope.json"),
    )
    assert_one_line_error(res, "nope.json")
    assert not (tmp_path / "b" / "fleet.parquet").exists()


def test_batch_names_the_manifest_of_a_missing_clip(tmp_path):
    pytest.importorskip("dask")
    manifest = tmp_path / "clips.txt"
    manifest.write_text("missing.mp4\n")
    res = run_here("batch", str(manifest), "-o", str(tmp_path / "b"), "--no-dashboard")
    assert_one_line_error(res, "missing.mp4", "clips.txt")


def test_ctrl_c_during_synth_of_a_video_keeps_what_was_written(tmp_path, shared_data):
    out = tmp_path / "s"
    clip = shared_data / "udacity" / "clips" / "project_video_short.mp4"
    proc = subprocess.Popen(
        [sys.executable, "-m", "clearlane", "synth", str(clip), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as above
    )
    deadline = time.time() + 60
    while time.time() < deadline and not (
        (out / "rainy.mp4.part").exists() and (out / "rainy.mp4.part").stat().st_size > 50_000
    ):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    from clearlane.io.sources import count_frames

    assert not list(out.glob("*.part"))
    assert 0 < count_frames(out / "rainy.mp4") < 200
    record = json.loads((out / "rain_params.json").read_text())
    assert record["interrupted_after_frames"] > 0


@pytest.mark.parametrize(
    "args",
    [
        ("synth", "{img}", "-o", "{out}", "--seed", "-1"),
        ("synth", "{img}", "-o", "{out}", "--look", "mix", "--seed", "-3"),
        ("train", "--data", "{img}", "-o", "{out}", "--steps", "1", "--seed", "-1"),
    ],
)
def test_a_negative_seed_is_refused_before_any_work(tmp_path, samples, args):
    # numpy's generators take no negative seed: it used to end in their traceback
    img, out = samples / "frames" / "test2.jpg", tmp_path / "o"
    res = run(*(a.format(img=img, out=out) for a in args))
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "--seed" in res.stderr
    assert not out.exists()


def test_a_bad_label_line_is_named_by_its_line_in_the_file(tmp_path):
    from clearlane.errors import ClearlaneError
    from clearlane.evaluate import read_labels

    good = json.dumps({"raw_file": "a.jpg", "lanes": [], "h_samples": []})
    path = tmp_path / "labels.json"
    path.write_text(f"{good}\n\n{good}\nnot json\n{good}\n")
    with pytest.raises(ClearlaneError, match="line 4 column 1"):
        read_labels(path)
    path.write_text(f"{good}\n{good}\n{good[:20]}")  # cut off in line 3
    with pytest.raises(ClearlaneError, match="line 3 column"):
        read_labels(path)
    # one JSON list: json's own line count is the file's
    path.write_text("[\n" + good + ",\n oops]\n")
    with pytest.raises(ClearlaneError, match="line 3 column"):
        read_labels(path)


def test_text_inputs_saved_as_utf_16_are_read_and_binary_ones_refused(tmp_path, samples):
    """A profile and a label file that Windows PowerShell wrote (UTF-16 with a byte-order
    mark) are read; an image given where text goes is one line, not a traceback."""
    from importlib import resources

    profile = (resources.files("clearlane") / "data" / "profiles" / "udacity.json").read_text()
    (tmp_path / "u16.json").write_bytes(profile.encode("utf-16"))
    res = run(
        "detect",
        str(samples / "udacity_clip.mp4"),
        "--camera",
        str(tmp_path / "u16.json"),
        "-o",
        str(tmp_path / "o"),
        "--no-video",
        "--max-frames",
        "3",
    )
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["frames"] == summary["max_frames"] == 3 and summary["ended"] == "complete"
    image = samples / "frames" / sorted(p.name for p in (samples / "frames").iterdir())[0]
    res = run_here("detect", str(image), "--camera", str(image), "-o", str(tmp_path / "o2"))
    assert_one_line_error(res, "not a text file")
    res = run_here("eval", "lanes", "--gt", str(image), "--root", str(tmp_path))
    assert_one_line_error(res, "not a text file")
    assert not (tmp_path / "o2").exists()


@pytest.mark.parametrize(
    "args",
    [
        ["run", "{clip}", "-o", ""],
        ["detect", "{clip}", "--output=", "--no-video"],
        ["derain", "{frame}", "-o", "  "],
    ],
)
def test_an_empty_output_path_is_refused_not_read_as_the_working_folder(tmp_path, samples, args):
    clip, frame = samples / "udacity_clip.mp4", samples / "frames" / "test2.jpg"
    args = [a.format(clip=clip, frame=frame) for a in args]
    res = run_here(*args, cwd=tmp_path)
    assert_one_line_error(res, "an empty path")
    assert not list(tmp_path.iterdir())  # nothing written where it ran


@pytest.mark.parametrize(
    ("derain", "needle"), [("none", "no network runs"), ("rrbc_fast", "names its model itself")]
)
def test_a_model_that_would_be_ignored_is_refused(tmp_path, samples, derain, needle):
    clip = samples / "udacity_clip.mp4"
    res = run_here(
        "run", str(clip), "-o", str(tmp_path / "o"), "--derain", derain, "--model", "rrbc_fast"
    )
    assert_one_line_error(res, "--model rrbc_fast", needle)
    assert not (tmp_path / "o").exists()
