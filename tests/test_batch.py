"""`clearlane batch`: inputs, resume keys, one clip in-process, and real Dask clusters
(worker processes on loopback) with a broken clip, a resume and an interrupt."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

import clearlane as cl  # noqa: E402
from clearlane.batch import (  # noqa: E402
    FLEET_COLUMNS,
    earlier_result,
    expand_inputs,
    is_complete,
    plan,
    process_clip,
    run_batch,
)
from clearlane.errors import ClearlaneError  # noqa: E402
from clearlane.io.writers import VideoWriter  # noqa: E402
from clearlane.runner import RunOptions  # noqa: E402

FAST = RunOptions(report=False)  # what run does, less the plots: the tests' clips are short


@pytest.fixture(scope="module")
def sample_frames():
    return [f.image for f in cl.iter_frames(cl.sample("udacity_clip.mp4"))]


def write_clip(path: Path, frames) -> Path:
    with VideoWriter(path, fps=25) as w:
        for im in frames:
            w.write(im)
    return path


@pytest.fixture(scope="module")
def clips(tmp_path_factory, sample_frames) -> Path:
    """Three 10-frame clips of the bundled drive and one file that is no video."""
    folder = tmp_path_factory.mktemp("clips")
    for k in range(3):
        write_clip(folder / f"clip{k}.mp4", sample_frames[10 * k : 10 * k + 10])
    (folder / "broken.mp4").write_bytes(b"\0" * 2000)
    return folder


def touch(p: Path, data: bytes = b"") -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(data)
    return p


def test_inputs_are_folders_globs_and_manifests(tmp_path):
    a = tmp_path / "a"
    x, y = touch(a / "x.mp4"), touch(a / "sub" / "y.MOV")
    touch(a / "frames" / "1.jpg")
    touch(a / "frames" / "2.jpg")
    touch(a / "notes.txt")  # inside a folder only videos and image folders count
    touch(a / "out" / "annotated.mp4")  # a batch's own output must not come back as input
    frames = str((a / "frames").resolve())
    assert expand_inputs([str(a)], exclude=a / "out") == [str(y), str(x), frames]
    assert expand_inputs([f"{a}/*.mp4", str(x)]) == [str(x)]  # repeats once
    assert expand_inputs([f"file://{x}"]) == [str(x)]
    (tmp_path / "list.txt").write_text("# drives\na/x.mp4\n\n" + f"{y}\n")
    assert expand_inputs([str(tmp_path / "list.txt")]) == [str(x), str(y)]
    (tmp_path / "list.csv").write_text("car,path\n7,a/sub/y.MOV\n")
    assert expand_inputs([str(tmp_path / "list.csv")]) == [str(y)]
    (tmp_path / "videos.csv").write_text("Video,note\na/sub/y.MOV,rain\n")  # not "path"
    assert expand_inputs([str(tmp_path / "videos.csv")]) == [str(y)]
    # as Windows PowerShell's `>` writes it: UTF-16 with a byte-order mark, CRLF
    (tmp_path / "ps.txt").write_bytes("a/x.mp4\r\na/sub/y.MOV\r\n".encode("utf-16"))
    assert expand_inputs([str(tmp_path / "ps.txt")]) == [str(x), str(y)]
    # a clip a fleet's list names but that is gone is kept, to fail alone in the run
    (tmp_path / "gone.txt").write_text("a/x.mp4\na/deleted.mp4\n")
    gone = str((a / "deleted.mp4").resolve())
    assert expand_inputs([str(tmp_path / "gone.txt")]) == [str(x), gone]
    jobs = plan([str(tmp_path / "gone.txt")], tmp_path / "o", RunOptions())
    assert [j.source for j in jobs] == [str(x), gone] and jobs[1].size == 0
    # a camera's clips without a suffix are known by their first bytes, as run knows them
    import numpy as np

    from synthetic import encode_video

    cam = tmp_path / "cam"
    cam.mkdir()
    bare = encode_video(cam / "c.mp4", [np.zeros((48, 64, 3), np.uint8)] * 3).rename(
        cam / "clip_0001"
    )
    (cam / "README").write_text("The free clips of one camera\n")
    assert expand_inputs([str(cam)]) == expand_inputs([str(bare)]) == [str(bare.resolve())]
    for bad, why in [
        (tmp_path / "nope.mp4", "no such file"),
        (f"{a}/*.avi", "matches nothing"),
        (a / "frames" / "1.jpg", "not a video"),
        (tmp_path / "empty", "names no video"),
        ("nosuch://host/a.mp4", "Protocol not known"),  # one line, not fsspec's traceback
    ]:
        if str(bad).endswith("empty"):
            Path(bad).mkdir()
        with pytest.raises(ClearlaneError, match=why):
            expand_inputs([str(bad)])


def test_plan_names_are_unique_and_keys_follow_input_and_settings(tmp_path, sample_frames):
    one = write_clip(tmp_path / "a" / "drive.mp4", sample_frames[:3])
    write_clip(tmp_path / "b" / "drive.mp4", sample_frames[:3])
    jobs = plan([str(tmp_path / "a"), str(tmp_path / "b")], tmp_path / "out", FAST)
    assert len({j.name for j in jobs}) == 2 and all(j.name.startswith("drive-") for j in jobs)
    again = plan([str(tmp_path / "a"), str(tmp_path / "b")], tmp_path / "out", FAST)
    assert [j.key for j in again] == [j.key for j in jobs]
    other = plan([str(tmp_path / "a")], tmp_path / "out", RunOptions(derain="none"))
    assert other[0].key != jobs[0].key
    write_clip(one, sample_frames[:5])  # the clip changed: its outputs are stale
    assert plan([str(one)], tmp_path / "out", FAST)[0].key != jobs[0].key


def test_one_clip_from_a_url_and_a_broken_one_in_process(tmp_path, clips):
    import fsspec

    mem = fsspec.filesystem("memory")
    mem.pipe("/fleet/car1.mp4", (clips / "clip0.mp4").read_bytes())
    out = tmp_path / "out"
    job = plan(["memory://fleet/car1.mp4"], out, FAST)[0]
    assert job.source == "memory:///fleet/car1.mp4" and job.name == "car1"
    r = process_clip(job, str(out), FAST)
    assert r.status == "done", r.error
    assert r.summary["frames"] == 10 and is_complete(job, out)
    rows = pq.read_table(out / "car1" / "frames.parquet")
    assert rows.column_names == list(FLEET_COLUMNS) and rows.num_rows == 10
    assert set(rows.column("video").to_pylist()) == {job.source}
    bad = plan([str(clips / "broken.mp4")], out, FAST)[0]
    r = process_clip(bad, str(out), FAST)
    assert r.status == "failed" and "not a readable video" in r.error and "\n" not in r.error
    assert not is_complete(bad, out)


def test_a_truncated_clip_is_cut_short_with_its_rows_kept(tmp_path, sample_frames):
    # it was "failed", with no rows in the fleet table, while its folder held the outputs
    # of the frames read, and every resume ran it again
    import cv2

    from clearlane.batch import CUT_SHORT, gather
    from synthetic import encode_video

    small = [cv2.resize(f, (320, 180)) for f in sample_frames]
    data = encode_video(tmp_path / "full.mkv", small).read_bytes()
    cut = tmp_path / "in" / "cut.mkv"
    touch(cut, data[: len(data) // 2])
    out = tmp_path / "out"
    job = plan([str(cut)], out, FAST)[0]
    r = process_clip(job, str(out), FAST)
    assert r.status == CUT_SHORT and "a truncated file?" in r.error, r.error
    n = r.summary["frames"]
    assert 5 < n < len(sample_frames) and r.summary["ended"] == "cut short"
    assert pq.read_table(out / "cut" / "frames.parquet").num_rows == n
    assert is_complete(job, out)  # the same file runs the same again
    # and a resume says so again: it was listed as complete, the cut unsaid
    again = earlier_result(job, out)
    assert again.status == CUT_SHORT and again.error == r.error
    summary = json.loads(Path(gather(out, [r])["summary"]).read_text())
    assert summary["cut_short"] == 1 and summary["failed"] == 0 and summary["frames"] == n
    assert pq.read_table(out / "fleet.parquet").num_rows == n


def test_a_pipeline_error_mid_clip_fails_the_clip_not_cuts_it_short(tmp_path, clips, monkeypatch):
    # a model that will not load surfaces on the first rainy frame: that is no input that
    # ended early, and a resume must run the clip again
    from clearlane.pipeline import LanePipeline

    real = LanePipeline.process_frame

    def broken(self, image, index, **kw):
        if index == 3:
            raise ClearlaneError("model.onnx: not a loadable ONNX model (RuntimeException)")
        return real(self, image, index, **kw)

    monkeypatch.setattr(LanePipeline, "process_frame", broken)
    out = tmp_path / "out"
    job = plan([str(clips / "clip0.mp4")], out, FAST)[0]
    r = process_clip(job, str(out), FAST)
    assert r.status == "failed" and "not a loadable ONNX model" in r.error
    assert "outputs hold the 3 frames before it" in r.error and not is_complete(job, out)


def test_batch_on_local_clusters_isolates_failures_and_resumes(tmp_path, clips, sample_frames):
    from distributed import LocalCluster

    inputs = tmp_path / "in"
    inputs.mkdir()
    for p in clips.iterdir():
        (inputs / p.name).write_bytes(p.read_bytes())
    out = tmp_path / "out"
    res = run_batch([str(inputs)], out, FAST, workers=2, dashboard=False, progress=False)
    status = {c.name: c.status for c in res.clips}
    assert status == {"broken": "failed", "clip0": "done", "clip1": "done", "clip2": "done"}
    assert "not a readable video" in res.failed[0].error
    table = pq.read_table(out / "fleet.parquet")
    assert table.column_names == list(FLEET_COLUMNS)
    assert table.num_rows == 30 and sorted(set(table.column("clip").to_pylist())) == [
        "clip0",
        "clip1",
        "clip2",
    ]
    for name in ("clip0", "clip1", "clip2"):
        for f in ("annotated.mp4", "lanes.jsonl", "summary.json", "camera.json"):
            assert (out / name / f).is_file(), (name, f)
    fleet = json.loads((out / "fleet_summary.json").read_text())
    assert (fleet["done"], fleet["failed"], fleet["frames"]) == (3, 1, 30)
    page = (out / "fleet.html").read_text()
    assert "broken.mp4" in page and "not a readable video" in page
    assert 'href="clip0/annotated.mp4"' in page  # relative: the folder moves as a whole

    # the same command again, on a cluster that is already running: complete clips are
    # skipped; the broken one is tried again; a clip that changed is redone
    write_clip(inputs / "clip1.mp4", sample_frames[40:50])
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        res = run_batch(
            [str(inputs)], out, FAST, scheduler=cluster.scheduler_address, progress=False
        )
    status = {c.name: c.status for c in res.clips}
    assert status == {"broken": "failed", "clip0": "skipped", "clip1": "done", "clip2": "skipped"}
    assert pq.read_table(out / "fleet.parquet").num_rows == 30


def test_batch_cli_exit_code_and_interrupt(tmp_path, sample_frames):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    exe = [sys.executable, "-m", "clearlane", "batch"]
    inputs = tmp_path / "in clips"  # the command the summary records, pasted back, runs
    for k in range(3):
        write_clip(inputs / f"long{k}.mp4", sample_frames)
    out = tmp_path / "out"
    # Ctrl-C after the first clip, as a terminal sends it: to the whole process group, the
    # workers too (each printed two tracebacks): the fleet outputs hold what finished
    p = subprocess.Popen(
        [*exe, str(inputs), "-o", str(out), "--workers", "1", "--no-dashboard"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
        # a suite run in the background hands its children SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while not (out / "long0" / "batch.json").exists() and time.time() < deadline:
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    if p.returncode == 0:
        pytest.skip("the batch finished before the signal arrived")
    assert p.returncode == 130, err
    assert "same command goes on" in err and "Traceback" not in err
    fleet = json.loads((out / "fleet_summary.json").read_text())
    assert fleet["done"] >= 1 and fleet["failed"] == 0
    # resumed with a broken clip added: the finished clips are skipped, the exit code is 1
    (inputs / "broken.mp4").write_bytes(b"\0" * 100)
    r = subprocess.run(
        [*exe, str(inputs), "-o", str(out), "--workers", "2", "--no-dashboard"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 1, r.stderr
    assert "failed: broken" in r.stdout and "complete from an earlier run" in r.stderr
    said = [ln for ln in r.stderr.splitlines() if ln.startswith("failed: ")]
    broken = f"{inputs / 'broken.mp4'}: "
    assert len(said) == 1 and said[0].count(broken) == 1, said  # not "path: path: why"
    fleet = json.loads((out / "fleet_summary.json").read_text())
    assert fleet["done"] + fleet["skipped"] == 3 and fleet["skipped"] >= 1
    assert fleet["failed"] == 1
    again = [str(inputs), "-o", str(out), "--workers", "2", "--no-dashboard"]
    assert shlex.split(fleet["command"]) == ["clearlane", "batch", *again]


def test_batch_refuses_bad_settings(tmp_path, clips):
    with pytest.raises(ClearlaneError, match="at least one"):
        run_batch([str(clips / "clip0.mp4")], tmp_path / "o", FAST, workers=0)
    (tmp_path / "file").write_text("")
    with pytest.raises(ClearlaneError, match="not a folder"):
        run_batch([str(clips / "clip0.mp4")], tmp_path / "file", FAST)
    with pytest.raises(ClearlaneError, match="cannot reach"):
        run_batch(
            [str(clips / "clip0.mp4")],
            tmp_path / "o",
            FAST,
            scheduler="tcp://127.0.0.1:9",
            connect_timeout_s=1,
            progress=False,
        )
