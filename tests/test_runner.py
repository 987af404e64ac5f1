"""The runner's hold on stopping signals while a frame is written whole (``_Stopping``)."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from clearlane.runner import _Stopping

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="POSIX signals")


@pytest.fixture
def handlers():
    """The three handlers as they were, put back after the test whatever it did."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    saved = {s: signal.getsignal(s) for s in sigs}
    yield saved
    for s, h in saved.items():
        signal.signal(s, h)


def _mine(signum, frame):
    raise RuntimeError(f"handler {signum}")


def test_a_signal_in_the_block_stops_the_run_when_it_ends(handlers):
    signal.signal(signal.SIGTERM, _mine)
    done = []
    with pytest.raises(KeyboardInterrupt):
        with _Stopping():
            os.kill(os.getpid(), signal.SIGTERM)
            done.append("rest of the frame")
    assert done == ["rest of the frame"]
    assert signal.getsignal(signal.SIGTERM) is _mine  # put back
    for s, h in handlers.items():
        if s != signal.SIGTERM:
            assert signal.getsignal(s) is h


def test_a_quiet_block_changes_nothing(handlers):
    with _Stopping():
        pass
    assert {s: signal.getsignal(s) for s in handlers} == handlers


def test_ignore_drops_the_signal(handlers):
    signal.signal(signal.SIGHUP, _mine)
    with _Stopping(ignore=True):
        os.kill(os.getpid(), signal.SIGHUP)
    assert signal.getsignal(signal.SIGHUP) is _mine


def test_a_signal_the_process_ignores_stays_ignored(handlers):
    # nohup, or a job started with & (SIGINT ignored): not turned into a stop
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    with _Stopping():
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGHUP)
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN


def test_off_the_main_thread_the_block_changes_nothing(handlers):
    seen = []

    def work():
        with _Stopping():
            seen.append({s: signal.getsignal(s) for s in handlers})

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert seen == [handlers]


def test_a_topic_given_for_a_video_is_said_to_be_ignored(samples, tmp_path):
    from clearlane.runner import RunOptions, run_clip

    options = RunOptions(camera="udacity", derain="none", topic="/camera", max_frames=2)
    said = run_clip(samples / "udacity_clip.mp4", tmp_path / "o", options)["warnings"]
    assert any("--topic /camera ignored" in s and "not a robot log" in s for s in said)


@pytest.mark.parametrize("fps", [25, 4])
def test_a_spliced_clip_starts_its_track_over_at_the_cut(samples, tmp_path, fps):
    import json

    import cv2
    import numpy as np

    import clearlane as cl
    from clearlane.io.writers import VideoWriter
    from clearlane.runner import RunOptions, run_clip

    frames = [f.image for f in cl.iter_frames(samples / "udacity_clip.mp4")][:24]
    h, w = frames[0].shape[:2]
    zoom = np.float32([[1.6, 0, -0.3 * w], [0, 1.6, -0.42 * h]])
    clip = tmp_path / "spliced.mp4"
    with VideoWriter(clip, fps=fps) as vw:
        for k, f in enumerate(frames):
            vw.write(
                f if k < 12 else cv2.warpAffine(f, zoom, (w, h), borderMode=cv2.BORDER_REFLECT)
            )
    run_clip(clip, tmp_path / "o", RunOptions(camera="udacity", derain="none"))
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    cut = [x for x in summary["warnings"] if x.startswith("scene cut")]
    if fps < 8:  # a timelapse: every frame is as far from the last as a cut is
        assert cut == []
        return
    assert cut and cut[0].startswith("scene cut at frame 12:")
    records = [json.loads(x) for x in (tmp_path / "o" / "lanes.jsonl").read_text().splitlines()]
    assert records[12]["origin"] != "prior"  # searched afresh, not from the old road's track
    # and the timelines mark it (they showed nothing where the track started over)
    from clearlane.web.runs import timeline

    assert [r["frame"] for r in records if r.get("scene_cut")] == [12]
    assert timeline(records)["cuts"] == [12]
    assert "scene cut" in (tmp_path / "o" / "report" / "index.html").read_text()


def test_the_default_output_folder_has_no_tilde(tmp_path, monkeypatch):
    """``clearlane serve`` cannot list a folder named with "~" (it joins folders in run
    ids), so a run on GX01~2.mp4 writes to clearlane-out/GX01_2."""
    from clearlane.runner import output_folder

    clip = tmp_path / "GX01~2.mp4"
    clip.write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    assert output_folder(clip, None).name == "GX01_2"
    assert output_folder(clip, tmp_path / "a~b").name == "a~b"  # a name given is kept


def test_a_pipeline_given_for_a_second_input_starts_afresh(tmp_path, samples):
    # its track and rain decision were the first clip's: a judge's rainy clip after a dry
    # one was derained on none of its frames, and its frame 0 tracked from the other road
    import json

    from clearlane.io.sources import iter_frames
    from clearlane.pipeline import LanePipeline
    from clearlane.runner import run_to_outputs

    clip = samples / "udacity_clip.mp4"
    pipe = LanePipeline("udacity", derain="auto")
    origins = []
    for k in range(2):
        run_to_outputs(clip, tmp_path / str(k), pipeline=pipe, max_frames=4, video=False)
        rows = (tmp_path / str(k) / "lanes.jsonl").read_text().splitlines()
        first = json.loads(rows[0])
        origins.append(first["origin"])
        assert first["rain_score"] is not None  # scored again on the first frame
    assert origins[1] == origins[0] == "search"
    # and a frame given to process() without its index is numbered after the last
    pipe.reset()
    image = next(iter_frames(clip)).image
    assert [pipe.process(image).frame_index for _ in range(3)] == [0, 1, 2]


def test_a_folder_lock_refuses_a_second_holder_and_leaves_no_file(tmp_path):
    from clearlane.errors import ClearlaneError
    from clearlane.runner import folder_lock

    lock = folder_lock(tmp_path)
    with pytest.raises(ClearlaneError, match="another clearlane run is writing there"):
        folder_lock(tmp_path)
    lock.close()
    lock.close()  # twice: nothing
    assert list(tmp_path.iterdir()) == []
    folder_lock(tmp_path).close()  # free again


def test_a_lock_taken_on_a_file_already_removed_is_taken_again(tmp_path, monkeypatch):
    # a second process that opened the lock file just before the first removed it would
    # hold a lock on a file no longer in the folder, beside a third on the new one
    import fcntl

    import clearlane.runner as runner

    real_flock, calls = fcntl.flock, []

    def flock_after_removal(fh, op):
        calls.append(fh.name)
        if len(calls) == 1:  # the holder finishes between our open and our lock
            os.unlink(fh.name)
        return real_flock(fh, op)

    monkeypatch.setattr(fcntl, "flock", flock_after_removal)
    lock = runner.folder_lock(tmp_path)
    assert len(calls) == 2  # the removed file's lock was let go, the new file locked
    assert (tmp_path / ".clearlane.lock").exists()
    lock.close()
    assert not (tmp_path / ".clearlane.lock").exists()


def test_a_finished_run_leaves_no_lock(samples, tmp_path):
    from clearlane.runner import RunOptions, run_clip

    out = tmp_path / "o"
    run_clip(samples / "udacity_clip.mp4", out, RunOptions(camera="udacity", max_frames=3))
    names = {p.name for p in out.iterdir()}
    assert "summary.json" in names and not any(n.endswith(".lock") for n in names)


def test_a_folder_that_cannot_be_locked_is_written_unlocked(tmp_path, monkeypatch):
    # an NFS mount without a lock daemon answers ENOLCK: no other run holds it
    import errno
    import fcntl

    import clearlane.runner as runner

    def no_locks(fh, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    lock = runner.folder_lock(tmp_path)
    lock.close()
    assert list(tmp_path.iterdir()) == []


def test_a_release_leaves_another_runs_lock_in_place(tmp_path):
    # ours removed from outside, and a new run's lock there: ours must not remove it
    from clearlane.runner import folder_lock

    first = folder_lock(tmp_path)
    (tmp_path / ".clearlane.lock").unlink()
    second = folder_lock(tmp_path)
    first.close()
    assert (tmp_path / ".clearlane.lock").exists()
    second.close()
    assert not (tmp_path / ".clearlane.lock").exists()


def test_a_view_set_up_again_that_fits_no_better_is_not_adopted():
    """The recent frames are of the same road and camera: a view set up from them is
    about as sure, but fits them no better than the one in force, so it is not taken."""
    from types import SimpleNamespace

    from clearlane.camera.auto import ViewWatch, estimate_camera
    from clearlane.pipeline import LanePipeline
    from clearlane.runner import _reestimate
    from synthetic import render_camera_road

    frames = [
        render_camera_road(pitch_deg=3.0, focal_px=500.0, size=(640, 360), frame=i, seed=3)
        for i in range(0, 72, 2)
    ]
    old = estimate_camera(frames[::3], focal_px=500.0)
    watch = ViewWatch(every=3)
    for f in frames:
        watch.update(f, SimpleNamespace(found=False, origin=None, width_m=None))
    pipe = LanePipeline(old.profile)
    files = SimpleNamespace(warnings=[], save_camera=lambda p: None)
    frame = SimpleNamespace(image=frames[-1], index=len(frames) - 1)
    assert _reestimate(pipe, old, watch, frame, files) is old
    assert files.warnings == [] and pipe.camera is old.profile
