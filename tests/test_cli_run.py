"""`clearlane run` end to end, `eval lanes` with rain and deraining, and the awkward videos:
a resolution change, zero frames, a corrupt tail, Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import av
import numpy as np
import pytest

from test_cli import assert_one_line_error, run, run_here


def write_video(path, sizes, *, fmt="mp4", options=None, seed=0):
    """Encode noise frames; ``sizes`` lists (w, h) per frame."""
    rng = np.random.default_rng(seed)
    c = av.open(str(path), "w", format=fmt, options=options or {})
    s = c.add_stream("libx264", rate=25)
    s.width, s.height = sizes[0]
    s.pix_fmt = "yuv420p"
    for w, h in sizes:
        img = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    return path


def decoded_frames(path) -> int:
    with av.open(str(path)) as c:
        return sum(1 for _ in c.decode(video=0))


def read_jsonl(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_run_on_rainy_clip_writes_side_by_side_jsonl_and_report(rainy_clip_dir, tmp_path):
    out = tmp_path / "out"
    res = run("run", str(rainy_clip_dir / "rainy.mp4"), "-o", str(out), "--rain-every", "5")
    assert res.returncode == 0, res.stderr
    records = read_jsonl(out / "lanes.jsonl")
    assert [r["frame"] for r in records] == list(range(60))
    assert sum(r["derained"] for r in records) >= 55  # auto called the heavy rain rainy
    assert sum(r["found"] for r in records) >= 55
    scored = [r["rain_score"] for r in records if r["rain_score"] is not None]
    assert len(scored) == 12  # every 5th frame
    with av.open(str(out / "annotated.mp4")) as c:
        st = c.streams.video[0]
        assert st.codec_context.width == 3 * 640  # input | derained | lanes at 360 px high
        assert sum(1 for _ in c.decode(st)) == 60
    page = (out / "report" / "index.html").read_text()
    assert "drawTimelines(" in page and "annotated.mp4" in page
    assert (out / "report" / "timeline.js").stat().st_size > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["derained_frames"] >= 55 and "derain" in summary["stage_ms"]


def test_rain_that_sets_in_after_the_first_frame_is_derained_when_the_set_up_saw_it(
    samples, tmp_path
):
    """14 dry frames, then heavy rain. The first frame scores dry; the view's set-up,
    sampling the whole clip, saw the rain, so ``auto`` scores every 24th frame, not every
    240th (which never came in a 60-frame clip: nothing was derained)."""
    from clearlane.io.sources import iter_frames
    from clearlane.rain.model import synthesize
    from clearlane.runner import RAIN_SEEN_EVERY, RunOptions, run_clip

    path = tmp_path / "onset.mp4"
    c = av.open(str(path), "w", format="mp4")
    s = c.add_stream("libx264", rate=25)
    s.width, s.height, s.pix_fmt = 640, 360, "yuv420p"
    for k, f in enumerate(iter_frames(samples / "udacity_clip.mp4")):
        img = f.image if k < 14 else synthesize(f.image, "heavy", seed=k).rainy
        for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    logged = []
    summary = run_clip(
        path, tmp_path / "o", RunOptions(video=False), log=logged.append, progress=None
    )
    assert summary["derain_ran_frames"] == summary["frames"] - RAIN_SEEN_EVERY
    records = read_jsonl(tmp_path / "o" / "lanes.jsonl")
    scored = [r["frame"] for r in records if r["rain_score"] is not None]
    assert scored[:2] == [0, RAIN_SEEN_EVERY] and not records[0]["derain_ran"]
    # ran on each (``derained`` says whether the derained frame's lanes won)
    assert all(r["derain_ran"] for r in records[RAIN_SEEN_EVERY:])
    assert not any(r["derain_ran"] for r in records[:RAIN_SEEN_EVERY])
    assert any("rain seen while setting up" in m for m in logged)
    # a cadence the user gives is kept, rain seen or not
    run_clip(path, tmp_path / "o2", RunOptions(video=False, rain_every=240), progress=None)
    records = read_jsonl(tmp_path / "o2" / "lanes.jsonl")
    assert [r["frame"] for r in records if r["rain_score"] is not None] == [0]


def test_run_auto_on_clean_images_derains_nothing(samples, tmp_path):
    out = tmp_path / "o"
    res = run("run", str(samples / "frames"), "-o", str(out))
    assert res.returncode == 0, res.stderr
    records = read_jsonl(out / "lanes.jsonl")
    assert len(records) == 3 and not any(r["derained"] for r in records)
    assert all(r["rain_score"] is not None for r in records)  # unrelated images: each scored


def test_max_frames_stops_early_without_calling_the_clip_truncated(samples, tmp_path):
    out = tmp_path / "o"
    res = run(
        "detect",
        str(samples / "udacity_clip.mp4"),
        "-o",
        str(out),
        "--max-frames",
        "5",
        "--camera",
        "udacity",
    )
    assert res.returncode == 0, res.stderr
    assert [r["frame"] for r in read_jsonl(out / "lanes.jsonl")] == [0, 1, 2, 3, 4]
    assert decoded_frames(out / "annotated.mp4") == 5
    assert json.loads((out / "summary.json").read_text())["warnings"] == []
    bad = run("detect", str(samples / "udacity_clip.mp4"), "-o", str(out), "--max-frames", "0")
    assert bad.returncode == 2 and "--max-frames" in bad.stderr


def test_run_without_the_video_writes_the_rest(samples, tmp_path):
    out = tmp_path / "o"
    res = run_here(
        "run",
        str(samples / "udacity_clip.mp4"),
        "-o",
        str(out),
        "--max-frames",
        "8",
        "--camera",
        "udacity",
        "--no-video",
    )
    assert res.returncode == 0, res.stderr
    assert not (out / "annotated.mp4").exists() and len(read_jsonl(out / "lanes.jsonl")) == 8
    summary = json.loads((out / "summary.json").read_text())
    assert "video" not in summary["outputs"] and (out / "report" / "index.html").is_file()


def test_a_folders_unreadable_image_is_skipped_and_said(samples, tmp_path):
    import shutil

    src = tmp_path / "in"
    shutil.copytree(samples / "frames", src)
    (src / "broken.jpg").write_bytes(b"not a jpeg")
    out = tmp_path / "o"
    res = run("detect", str(src), "-o", str(out), "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    assert "1 image skipped: broken.jpg (unreadable)" in res.stdout + res.stderr
    assert len(read_jsonl(out / "lanes.jsonl")) == 3
    summary = json.loads((out / "summary.json").read_text())
    assert any("broken.jpg" in w for w in summary["warnings"])


def test_resolution_change_is_handled(tmp_path):
    # MPEG-TS can be concatenated: one file whose frames change size midway
    a = write_video(tmp_path / "a.ts", [(640, 360)] * 6, fmt="mpegts")
    b = write_video(tmp_path / "b.ts", [(320, 180)] * 6, fmt="mpegts", seed=1)
    both = tmp_path / "both.ts"
    both.write_bytes(a.read_bytes() + b.read_bytes())
    out = tmp_path / "o"
    res = run("run", str(both), "-o", str(out), "--derain", "none")
    assert res.returncode == 0, res.stderr
    assert "resolution changed at frame 6" in res.stdout
    assert len(read_jsonl(out / "lanes.jsonl")) == 12
    assert decoded_frames(out / "annotated.mp4") == 12
    # said from the input, not from a picture's size: no picture, or run's 360 px panels
    res = run("detect", str(both), "-o", str(tmp_path / "j"), "--no-video")
    assert (
        res.returncode == 0
        and "resolution changed at frame 6 (320x180, from 640x360)" in res.stdout
    )
    # derain and synth write such a clip as well, scaled to its first size (a check on
    # frame sizes in the video writer once refused them)
    res = run("derain", str(both), "-o", str(tmp_path / "d"), "--model", "rrbc_fast")
    assert res.returncode == 0 and "resolution changed at frame 6" in res.stderr, res.stderr
    assert decoded_frames(tmp_path / "d" / "derained.mp4") == 12
    res = run("synth", str(both), "-o", str(tmp_path / "s"), "--look", "texture", "--save-layers")
    assert res.returncode == 0 and "layers for images only" in res.stderr, res.stderr
    assert decoded_frames(tmp_path / "s" / "rainy.mp4") == 12


def test_video_with_no_frames_is_refused(tmp_path):
    path = tmp_path / "empty.mp4"
    c = av.open(str(path), "w", format="mp4")
    s = c.add_stream("libx264", rate=25)
    s.width, s.height, s.pix_fmt = 320, 180, "yuv420p"
    c.start_encoding()
    c.close()
    res = run_here("run", str(path), "-o", str(tmp_path / "o"))
    assert_one_line_error(res, "empty.mp4")
    assert not (tmp_path / "o" / "lanes.jsonl").exists()


def test_corrupt_tail_keeps_what_was_processed_and_names_the_frame(tmp_path):
    path = write_video(tmp_path / "clip.mp4", [(320, 180)] * 30, options={"movflags": "faststart"})
    data = bytearray(path.read_bytes())
    cut = int(len(data) * 0.8)
    data[cut:] = np.random.default_rng(0).integers(0, 255, len(data) - cut, np.uint8).tobytes()
    path.write_bytes(bytes(data))
    out = tmp_path / "o"
    # noise frames have no road to set a view up from: a profile, as a user would give
    res = run_here("run", str(path), "-o", str(out), "--derain", "none", "--camera", "udacity")
    # damage to the end: its packets are skipped, and the last one is the file's end
    assert_one_line_error(res, "clip.mp4", "ends inside frame", "outputs hold")
    records = read_jsonl(out / "lanes.jsonl")
    assert 10 < len(records) < 30
    assert decoded_frames(out / "annotated.mp4") == len(records)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == len(records) and summary["ended"] == "cut short"
    assert any("damaged packets skipped" in w for w in summary["warnings"])


def damage_packets(path, packets, seed=0):
    """Overwrite the payload of the given packets of ``path`` (their first 8 bytes kept)
    with noise: damage inside the file, its index intact."""
    with av.open(str(path)) as c:
        where = [(p.pos, p.size) for p in c.demux(video=0) if p.size]
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    for k in packets:
        pos, size = where[k]
        data[pos + 8 : pos + size] = rng.integers(0, 255, size - 8, np.uint8).tobytes()
    path.write_bytes(bytes(data))
    return path


def test_damage_inside_a_clip_is_skipped_and_said(tmp_path):
    """Players decode on past a bad packet; one ended the run (a judge's dashcam-like clip
    with two damaged stretches: 32 of its 120 frames kept)."""
    path = damage_packets(write_video(tmp_path / "clip.mp4", [(320, 180)] * 30), (12, 20))
    out = tmp_path / "o"
    res = run_here("run", str(path), "-o", str(out), "--derain", "none", "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    assert "warning: 2 damaged packets skipped" in res.stdout + res.stderr
    records = read_jsonl(out / "lanes.jsonl")
    assert 26 <= len(records) < 30 and decoded_frames(out / "annotated.mp4") == len(records)
    steps = np.diff([r["stamp_ns"] for r in records])
    assert steps.min() > 0 and steps.max() >= 80_000_000  # the gap is kept
    summary = json.loads((out / "summary.json").read_text())
    assert any(w.startswith("2 damaged packets skipped") for w in summary["warnings"])


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
def test_ctrl_c_leaves_valid_outputs(samples, tmp_path):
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
            "--region",
            "full",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        # a shell's background jobs inherit SIGINT ignored, and Python then keeps it so
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    part = out / "lanes.jsonl.part"
    # mid-run: after the first frame is written (the network's sessions start on the first
    # frames, which on a loaded machine can take longer than a fixed wait)
    while not (part.exists() and part.read_text().count("\n") >= 1) and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert b"Traceback" not in err
    records = read_jsonl(out / "lanes.jsonl")
    assert 0 < len(records) < 60
    assert [r["frame"] for r in records] == list(range(len(records)))
    assert decoded_frames(out / "annotated.mp4") == len(records)


def test_eval_lanes_with_rain_and_deraining(shared_data, tmp_path):
    root = shared_data / "tusimple" / "sample512"
    common = ["eval", "lanes", "--gt", str(root / "label_data.json"), "--root", str(root)]
    res = run(*common, "--rain", "heavy", "--seed", "1", "--json", str(tmp_path / "r.json"))
    assert res.returncode == 0, res.stderr
    res = run(
        *common,
        "--rain",
        "heavy",
        "--seed",
        "1",
        "--derain",
        "rrbc_fast",
        "--json",
        str(tmp_path / "d.json"),
    )
    assert res.returncode == 0, res.stderr
    rainy, derained = (json.loads((tmp_path / n).read_text()) for n in ("r.json", "d.json"))
    assert derained["derained_rate"] == 1.0 and rainy["derained_rate"] == 0.0
    assert derained["psnr_y_db"] > rainy["psnr_y_db"]  # the detector read a cleaner road


def test_eval_lanes_unknown_rain_preset(shared_data, tmp_path):
    root = shared_data / "tusimple" / "sample512"
    res = run_here(
        "eval",
        "lanes",
        "--gt",
        str(root / "label_data.json"),
        "--root",
        str(root),
        "--rain",
        "drizzle",
    )
    assert_one_line_error(res, "drizzle")
    common = ["eval", "lanes", "--gt", str(root / "label_data.json"), "--root", str(root)]
    assert_one_line_error(run_here(*common, "--look", "texture"), "--rain PRESET")
    assert_one_line_error(run_here(*common, "--rain", "heavy", "--look", "hail"), "hail")


def test_a_clip_of_variable_frame_rate_keeps_its_timing(tmp_path):
    # phones drop the rate in the dark: synth's (and derain's) video stays in step with
    # them; the annotated video is frame-indexed at the mean rate, as the viewer reads it
    from fractions import Fraction

    from synthetic import render_camera_road

    times_s = [0.0, 0.033, 0.066, 0.2, 0.4, 0.433, 0.466, 0.7, 0.733, 0.9]
    src = tmp_path / "vfr.mp4"
    c = av.open(str(src), "w", format="mp4")
    s = c.add_stream("libx264", rate=30)
    s.width, s.height, s.pix_fmt = 1280, 720, "yuv420p"
    s.codec_context.time_base = Fraction(1, 1000)
    for i, t in enumerate(times_s):
        vf = av.VideoFrame.from_ndarray(render_camera_road(frame=i, seed=1), format="bgr24")
        vf.pts, vf.time_base = round(t * 1000), Fraction(1, 1000)
        for p in s.encode(vf):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()

    def frame_times(path):
        with av.open(str(path)) as c:
            return [round(f.time, 3) for f in c.decode(video=0)]

    res = run("synth", str(src), "-o", str(tmp_path / "s"), "--preset", "light")
    assert res.returncode == 0, res.stderr
    assert frame_times(tmp_path / "s" / "rainy.mp4") == pytest.approx(times_s, abs=0.002)
    out = tmp_path / "o"
    res = run("detect", str(src), "-o", str(out), "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    fps = json.loads((out / "summary.json").read_text())["fps_video"]
    records = read_jsonl(out / "lanes.jsonl")
    got = frame_times(out / "annotated.mp4")
    assert got == pytest.approx([i / fps for i in range(len(times_s))], abs=0.002)
    assert [r["stamp_ns"] / 1e9 for r in records] == pytest.approx(times_s, abs=0.002)


def test_frames_the_tracker_coasted_through_are_counted_apart(tmp_path, samples):
    """A covered lens: the tracker predicts the lanes for a few frames. They count as
    found (a controller gets lanes), and the summary says how many had no paint seen."""
    from clearlane.io.sources import iter_frames
    from synthetic import encode_video

    frames = [f.image for f in iter_frames(samples / "udacity_clip.mp4")][:30]
    rng = np.random.default_rng(0)
    for k in range(8, 22):
        frames[k] = np.clip(rng.normal((40, 50, 70), 4, frames[k].shape), 0, 255).astype(np.uint8)
    clip = encode_video(tmp_path / "covered.mp4", frames)
    out = tmp_path / "o"
    res = run("detect", str(clip), "-o", str(out), "--camera", "udacity", "--no-video")
    assert res.returncode == 0, res.stderr
    records = read_jsonl(out / "lanes.jsonl")
    coasted = sum(r["found"] and r["origin"] == "predicted" for r in records)
    summary = json.loads((out / "summary.json").read_text())
    assert 1 <= coasted == summary["predicted_frames"] < summary["found"]
    assert f"{coasted} of them predicted, no paint seen" in res.stdout
