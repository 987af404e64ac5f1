"""The viewer's API over httpx: runs, per-frame results, Range requests, paths that try to
leave the served folder, and uploads (limits, bad files, a real job to the end)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient

from clearlane.web.app import create_app, serve
from clearlane.web.runs import stretches, timeline


@pytest.fixture(scope="module")
def client(runs_root):
    with TestClient(create_app(runs_root, max_upload_mb=2)) as c:
        yield c


def serve_warnings(root, monkeypatch) -> list[str]:
    """What ``serve`` warns of on starting over ``root`` (the server itself not started)."""
    import uvicorn

    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: None)
    said: list[str] = []
    serve(root, log=said.append)
    return [s for s in said if "warning" in s]


def test_lists_runs_with_thumbnails(client):
    runs = {r["id"]: r for r in client.get("/api/runs").json()["runs"]}
    assert runs["drive"]["kind"] == "video" and runs["photos"]["kind"] == "images"
    assert runs["drive"]["headline"]["frames"] == 60
    t = client.get(runs["drive"]["thumbnail"])
    assert t.status_code == 200 and t.headers["content-type"] == "image/jpeg"
    assert t.content[:2] == b"\xff\xd8"
    page = client.get("/")
    assert page.status_code == 200 and "/static/index.js" in page.text


def test_a_run_its_frames_and_its_timeline(client):
    d = client.get("/api/runs/drive").json()
    assert d["status"] == "done" and d["panels"] == ["input", "derained", "lanes"]
    assert d["video"] == "/files/drive/annotated.mp4" and d["fps"] == 25
    recs = client.get("/api/runs/drive/frames").json()
    assert recs["frames"] == 60 and len(recs["records"]) == 60
    page = client.get("/api/runs/drive/frames?start=58&count=5").json()["records"]
    assert [r["frame"] for r in page] == [58, 59]
    page = client.get("/api/runs/drive/frames?start=-5&count=2").json()["records"]
    assert [r["frame"] for r in page] == [0, 1]  # from the start, not 37 from the end
    one = client.get("/api/runs/drive/frames/3").json()
    assert one["frame"] == 3 and one["derain_ran"] is True
    assert client.get("/api/runs/drive/frames/60").status_code == 404
    tl = client.get("/api/runs/drive/timeline?points=10").json()
    assert tl["frames"] == 60 and len(tl["frame"]) == 10 and tl["frame"][::9] == [0, 59]
    assert client.get("/runs/drive").status_code == 200
    imgs = client.get("/api/runs/photos/images").json()["images"]
    assert len(imgs) == 3 and all(client.get(i["url"]).status_code == 200 for i in imgs)


def test_thinned_timelines_keep_every_lost_stretch():
    recs = [
        {
            "frame": i,
            "found": i not in (5, 6, 7, 900),
            "origin": "predicted" if i == 50 else "search",
        }
        for i in range(1000)
    ]
    tl = timeline(recs, points=100)
    assert len(tl["frame"]) == 100
    assert tl["lost"] == [[5, 7], [900, 900]] and tl["coasting"] == [[50, 50]]
    assert stretches([], lambda r: True) == []


def test_the_light_reader_gives_every_scalar_field(runs_root, tmp_path):
    from clearlane.web.runs import FrameIndex

    jsonl = runs_root / "drive" / "lanes.jsonl"
    full = [json.loads(line) for line in jsonl.read_text().splitlines()]
    light, offsets = FrameIndex().light(jsonl)
    assert len(light) == len(offsets) == 60
    for a, b in zip(light, full):
        assert a == {
            k: v for k, v in b.items() if not isinstance(v, list | dict) or k == "timings_ms"
        }
    assert FrameIndex().record(jsonl, 33) == full[33]
    other = tmp_path / "other.jsonl"  # another writer's key order, and a torn last line
    other.write_text('{"found": true, "frame": 0, "left": {"a": 1}, "x": [1]}\n{"frame": 1, "fo')
    assert FrameIndex().light(other)[0] == [{"found": True, "frame": 0}]


def test_video_is_served_with_range_requests(client, runs_root):
    size = (runs_root / "drive" / "annotated.mp4").stat().st_size
    full = client.get("/files/drive/annotated.mp4")
    assert full.status_code == 200 and len(full.content) == size
    part = client.get("/files/drive/annotated.mp4", headers={"Range": "bytes=100-199"})
    assert part.status_code == 206 and part.content == full.content[100:200]
    assert part.headers["content-range"] == f"bytes 100-199/{size}"


def test_nothing_outside_the_served_folder(client, runs_root, tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("no")
    (runs_root / "drive" / "link.txt").symlink_to(secret)
    (runs_root / "linked").symlink_to(tmp_path, target_is_directory=True)
    try:
        for url in (
            "/files/drive/../../secret.txt",
            "/files/drive/%2e%2e/%2e%2e/secret.txt",
            "/files/%2e%2e%2fsecret.txt",
            "/files//etc/passwd",
            "/files/drive/link.txt",
            "/files/linked/secret.txt",
            "/files/drive/..%5c..%5csecret.txt",
            "/api/runs/..~..~etc",
            "/api/runs/%2e%2e/frames",
        ):
            r = client.get(url)
            assert r.status_code == 404, url
            assert "no" != r.text
        ids = [r["id"] for r in client.get("/api/runs").json()["runs"]]
        assert not any(i.startswith("linked") for i in ids)  # symlinked folders not followed
    finally:
        (runs_root / "drive" / "link.txt").unlink()
        (runs_root / "linked").unlink()


def test_uploads_refused_with_json_errors(client, runs_root, tmp_path):
    big = os.urandom(3 * 1024 * 1024)
    r = client.post("/api/runs", files={"file": ("big.mp4", big)})
    assert r.status_code == 413 and "limit" in r.json()["detail"]
    r = client.post("/api/runs", files={"file": ("notes.mp4", b"hello, not a video" * 50)})
    assert r.status_code == 415 and "not a video or image" in r.json()["detail"]
    r = client.post("/api/runs", files={"file": ("empty.mp4", b"")})
    assert r.status_code == 422
    # an animated GIF was run on its first frame alone, unsaid (run takes no GIF)
    import io

    from PIL import Image

    gif = io.BytesIO()
    frames = [Image.new("RGB", (32, 24), (40 * k, 0, 0)) for k in range(3)]
    frames[0].save(gif, "GIF", save_all=True, append_images=frames[1:])
    r = client.post("/api/runs", files={"file": ("clip.gif", gif.getvalue())})
    assert r.status_code == 415 and "a GIF" in r.json()["detail"]
    r = client.post("/api/runs", files={"file": ("a.mp4", b"x")}, data={"derain": "/etc/passwd"})
    assert r.status_code == 422 and "derain" in r.json()["detail"]
    r = client.post("/api/runs", files={"file": ("a.mp4", b"x")}, data={"camera": "../x.json"})
    assert r.status_code == 422
    # refused uploads leave nothing behind
    assert not any((runs_root / "uploads").glob("*/upload.bin"))


def test_an_upload_runs_to_the_end(client, runs_root, upload_clip):
    with open(upload_clip, "rb") as fh:
        r = client.post(
            "/api/runs",
            files={"file": ("../../outside/evil name.mp4", fh, "video/mp4")},
            data={"derain": "none", "camera": "udacity"},
        )
    assert r.status_code == 201, r.text
    rid = r.json()["id"]
    assert rid.startswith("uploads~") and r.json()["status"] == "queued"
    folder = runs_root / "uploads" / rid.split("~")[1]
    assert (folder / "input.mp4").is_file() and not (runs_root.parent / "outside").exists()
    with client.stream("GET", f"/api/runs/{rid}/events") as events:
        seen = [json.loads(line[6:]) for line in events.iter_lines() if line.startswith("data: ")]
    assert seen[-1]["status"] == "done", seen[-1]
    assert {"queued", "running"} & {m["status"] for m in seen[:-1]} or len(seen) == 1
    d = client.get(f"/api/runs/{rid}").json()
    assert d["status"] == "done" and d["upload"] == "evil name.mp4"
    assert d["headline"]["input"] == "evil name.mp4"  # not the job's input.mp4
    assert d["summary"]["frames"] == 12
    assert len(client.get(f"/api/runs/{rid}/frames").json()["records"]) == 12
    listed = {x["id"]: x for x in client.get("/api/runs").json()["runs"]}
    assert listed[rid]["status"] == "done" and f"{rid}~run" not in listed
    assert listed[rid]["headline"]["input"] == "evil name.mp4"


def test_a_failed_upload_says_why(runs_root, tmp_path):
    # a job the server never finished (it was stopped) is failed, not queued forever
    from clearlane.web.jobs import write_state

    folder = runs_root / "uploads" / "deadbeef00000000"
    folder.mkdir(parents=True)
    write_state(folder, status="running", frames=3, total=10)
    with TestClient(create_app(runs_root)) as c:  # at the server's start, before any upload
        d = c.get("/api/runs/uploads~deadbeef00000000").json()
    assert d["status"] == "failed" and "stopped" in d["error"]


def test_a_truncated_upload_is_done_with_what_was_read(tmp_path, samples):
    # it was "failed" while its run folder held the frames read, as `run` keeps them
    import cv2

    from clearlane.io.sources import iter_frames
    from clearlane.runner import RunOptions
    from clearlane.web.jobs import _run_job, read_state
    from synthetic import encode_video

    small = [cv2.resize(f.image, (320, 180)) for f in iter_frames(samples / "udacity_clip.mp4")]
    data = encode_video(tmp_path / "full.mkv", small).read_bytes()
    job = tmp_path / "job"
    job.mkdir()
    (job / "input.mkv").write_bytes(data[: len(data) // 2])
    _run_job(str(job), "input.mkv", RunOptions(camera="udacity", report=False, video=False))
    state = read_state(job)
    assert state["status"] == "done" and "a truncated file?" in state["warning"]
    assert 5 < state["frames"] < len(small)


def test_serve_binds_loopback_and_warns_otherwise(monkeypatch, runs_root):
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: calls.append(kw))
    said: list[str] = []
    serve(runs_root, log=said.append)
    assert calls[-1]["host"] == "127.0.0.1" and not any("warning" in s for s in said)
    serve(runs_root, host="0.0.0.0", log=said.append)
    assert calls[-1]["host"] == "0.0.0.0" and any("warning" in s for s in said)


def test_a_run_cut_short_and_a_broken_summary_are_said(monkeypatch, runs_root, tmp_path):
    import shutil

    root = tmp_path / "runs"
    shutil.copytree(runs_root / "photos", root / "photos")
    # a copy of the drive whose lanes.jsonl stopped after 20 frames, mid-line
    shutil.copytree(runs_root / "drive", root / "drive")
    lines = (runs_root / "drive" / "lanes.jsonl").read_text().splitlines(keepends=True)
    (root / "drive" / "lanes.jsonl").write_text("".join(lines[:20]) + lines[20][:40])
    (root / "broken").mkdir()
    (root / "broken" / "summary.json").write_text('{"frames": 3, "outp')
    with TestClient(create_app(root, warm=False)) as c:
        d = c.get("/api/runs/drive").json()
        assert any("holds 20 readable frames of the 60" in w for w in d["summary"]["warnings"])
        assert not any(
            "readable" in w for w in c.get("/api/runs/photos").json()["summary"].get("warnings", [])
        )
        assert {r["id"] for r in c.get("/api/runs").json()["runs"]} == {"drive", "photos"}
    # a run that ended early (Ctrl-C, a cut file) is listed as partial, not done
    summary = json.loads((root / "photos" / "summary.json").read_text())
    assert summary["ended"] == "complete"
    (root / "photos" / "summary.json").write_text(json.dumps({**summary, "ended": "interrupted"}))
    with TestClient(create_app(root, warm=False)) as c:
        listed = {r["id"]: r["status"] for r in c.get("/api/runs").json()["runs"]}
        assert listed == {"drive": "done", "photos": "partial"}
    assert serve_warnings(root, monkeypatch) == [
        f"warning: {root / 'broken' / 'summary.json'}: not a run's summary (unreadable, not "
        "JSON, or without its outputs); that run is left out"
    ]


def test_poll_status_while_queued(client, upload_clip):
    with open(upload_clip, "rb") as fh:
        rid = client.post(
            "/api/runs", files={"file": ("c.mp4", fh)}, data={"derain": "none"}
        ).json()["id"]
    deadline = time.time() + 120
    statuses = []
    while time.time() < deadline:
        d = client.get(f"/api/runs/{rid}").json()
        statuses.append(d["status"])
        if d["status"] in ("done", "failed"):
            break
        assert d["progress"] is not None
        time.sleep(0.2)
    assert statuses[-1] == "done" and set(statuses) <= {"queued", "running", "done"}


def test_a_robot_log_upload_is_read_as_a_log_not_as_a_video(client, runs_root, tmp_path):
    # FFmpeg reads the JPEG messages of an .mcap as one video: two cameras interleaved
    pytest.importorskip("rosbags")
    import clearlane as cl
    from logs import write_log

    frames = [f.image for f in cl.iter_frames(cl.sample("frames"))][:4]
    two = write_log(tmp_path / "two", frames, extra_topics=("/rear/image",))
    one = write_log(tmp_path / "one", frames)
    (mcap_two,), (mcap_one,) = two.glob("*.mcap"), one.glob("*.mcap")
    r = client.post("/api/runs", files={"file": ("drive.mcap", mcap_two.read_bytes())})
    assert r.status_code == 415, r.text
    detail = r.json()["detail"]
    assert "several image topics" in detail and "/rear/image" in detail
    assert "--topic" in detail and str(tmp_path) not in detail and "probe" not in detail
    r = client.post(
        "/api/runs",
        files={"file": ("drive.bin", mcap_one.read_bytes())},
        data={"derain": "none", "camera": "udacity"},
    )
    assert r.status_code == 201, r.text
    folder = runs_root / "uploads" / r.json()["id"].split("~")[1]
    assert (folder / "input.mcap").is_file() and not list(folder.glob("probe*"))


def _alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_stopping_the_queue_ends_a_running_job_and_says_so(tmp_path):
    import shutil

    import clearlane as cl
    from clearlane.runner import RunOptions
    from clearlane.web.jobs import JobQueue, read_state

    q = JobQueue(tmp_path)
    _, folder = q.new_folder()
    shutil.copy(cl.sample("udacity_clip.mp4"), folder / "input.mp4")
    # the network on every frame: a job long enough to be stopped in the middle
    q.submit(folder, "input.mp4", RunOptions(derain="rrbc_fast", camera="udacity"))
    deadline = time.time() + 60
    while (read_state(folder) or {}).get("status") != "running" and time.time() < deadline:
        time.sleep(0.1)
    procs = list(q._pool._processes.values())
    assert procs and all(p.is_alive() for p in procs)
    t0 = time.time()
    q.close()
    # Not p.join()/is_alive(): the pool's own thread reaps its workers at the same time,
    # and a join that loses that race returns at once and says "alive" (ECHILD).
    while any(_alive(p.pid) for p in procs) and time.time() - t0 < 10:
        time.sleep(0.05)
    assert not any(_alive(p.pid) for p in procs)
    state = read_state(folder)
    assert state["status"] == "failed" and "stopped" in state["error"]


def test_links_of_a_run_moved_or_run_elsewhere_and_folders_with_a_tilde(
    monkeypatch, runs_root, tmp_path
):
    """A summary names its outputs relative to where the run ran; served from elsewhere
    (or copied), the report link was lost. A folder named with "~" cannot have an id, and
    serve now says it is left out instead of skipping it in silence."""
    import shutil

    root = tmp_path / "served"
    shutil.copytree(runs_root / "drive", root / "trip")
    summary = json.loads((root / "trip" / "summary.json").read_text())
    outputs = summary["outputs"]
    # as a run in another working directory wrote them
    for key in ("report", "video"):
        tail = Path(outputs[key]).relative_to(runs_root / "drive")
        outputs[key] = str(Path("clearlane-out") / "drive" / tail)
    (root / "trip" / "summary.json").write_text(json.dumps(summary))
    shutil.copytree(runs_root / "photos", root / "GX01~2")
    with TestClient(create_app(root, warm=False)) as c:
        d = c.get("/api/runs/trip").json()
        assert d["report"] == "/files/trip/report/index.html"
        assert d["video"] == "/files/trip/annotated.mp4"
        assert c.get(d["report"]).status_code == 200
        assert {r["id"] for r in c.get("/api/runs").json()["runs"]} == {"trip"}
    assert serve_warnings(root, monkeypatch) == [
        f"warning: {root / 'GX01~2'}: a folder name with '~' is not served (run ids use it); "
        "rename it"
    ]
