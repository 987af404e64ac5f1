"""``clearlane serve``: the web viewer and its JSON API, on FastAPI.

Pages: ``/`` lists the runs under the served folder; ``/runs/<id>`` shows one (video with a
panel choice, timelines synced to it, lost stretches, the current frame's record; a
gallery for an image folder). API: ``/api/runs`` (list, and ``POST`` an upload),
``/api/runs/<id>`` (status and summary), ``.../frames``, ``.../frames/<n>``,
``.../timeline``, ``.../events`` (server-sent progress), ``.../thumbnail``; ``/files/<path>``
serves what the runs wrote, with HTTP Range requests, from inside the served folder only.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import shutil
import threading
from importlib import resources
from pathlib import Path

# at module level: FastAPI reads the handlers' annotations (strings here) in this namespace
from fastapi import FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from fastapi.staticfiles import StaticFiles

from ..errors import ClearlaneError
from ..runner import RunOptions, locate_output
from .jobs import (
    JOB_FILE,
    UPLOADS,
    JobQueue,
    UnrunnableLog,
    probe_upload,
    read_state,
)
from .runs import FrameIndex, RunInfo, find_runs, jsonl_of, run_at, safe_path, timeline

STATIC = Path(str(resources.files("clearlane") / "web" / "static"))
#: What an upload may ask for: names only, never paths on the server.
UPLOAD_DERAIN = ("auto", "none")
ID_SEP = "~"


def create_app(root: str | Path, *, max_upload_mb: float = 500, jobs: int = 1, warm: bool = True):
    """The FastAPI application serving the runs under ``root``.

    Args:
        max_upload_mb: larger uploads get 413.
        jobs: uploaded runs processed at once (worker processes).
        warm: read the newest runs' JSON lines in the background at start-up.
    """
    from ..camera.profile import BUNDLED
    from ..derain.infer import bundled_models

    root = Path(root).resolve()
    if not root.is_dir():
        raise ClearlaneError(f"{root}: no such folder to serve")
    limit = int(max_upload_mb * 1_000_000)  # MB as it says, not MiB
    index = FrameIndex()
    queue: dict = {}  # made on the first upload: no worker process until one is needed
    queue_lock = threading.Lock()
    thumbs: dict = {}

    def warm_up(newest: int = 8) -> None:
        """Read the newest runs' JSON lines ahead of their pages (a cold 10-minute run
        costs 0.36 s on the first request otherwise)."""
        for info in find_runs(root)[:newest]:
            path = jsonl_of(info) if info.kind in ("video", "frames") else None
            if path is not None:
                try:
                    index.light(path)
                except OSError:
                    pass

    @contextlib.asynccontextmanager
    async def lifespan(app):
        jobs_queue()  # at start: it fails the jobs a previous server left unfinished
        if warm:
            threading.Thread(target=warm_up, daemon=True, name="clearlane-warm").start()
        yield
        if "q" in queue:  # stop the job workers with the server
            queue["q"].close()

    app = FastAPI(title="clearlane", docs_url="/api/docs", redoc_url=None, lifespan=lifespan)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.middleware("http")
    async def upload_limit(request: Request, call_next):
        # refuse a body that says it is too big before reading any of it
        if request.method == "POST":
            size = request.headers.get("content-length")
            if size is not None and size.isdigit() and int(size) > limit:
                return JSONResponse(
                    {"detail": f"upload over the limit of {max_upload_mb:g} MB"}, status_code=413
                )
        return await call_next(request)

    def jobs_queue() -> JobQueue:
        with queue_lock:
            if "q" not in queue:
                queue["q"] = JobQueue(root, jobs=jobs)
            return queue["q"]

    def lookup(rid: str) -> tuple[Path, RunInfo | None, dict | None]:
        """(folder, run, job state) of an id; 404 unless it is a run or a job inside root."""
        folder = safe_path(root, from_id(rid), folder=True)
        if folder is None:
            raise HTTPException(404, "no such run")
        state = read_state(folder) if (folder / JOB_FILE).is_file() else None
        run_folder = folder / "run" if state is not None else folder
        info = run_at(root, run_folder) if run_folder.is_dir() else None
        if info is None and state is None:
            raise HTTPException(404, "no such run")
        return folder, info, state

    def url_of(path: str | Path | None, info: RunInfo) -> str | None:
        """``/files/...`` for an output path a summary names (moved folders included)."""
        if not path:
            return None
        found = locate_output(info.folder, path, within=root)
        return None if found is None else "/files/" + found.resolve().relative_to(root).as_posix()

    def describe(rid: str) -> dict:
        _folder, info, state = lookup(rid)
        out: dict = {"id": rid, "status": "done", "progress": None, "error": None}
        if state is not None:
            out["status"] = state.get("status", "queued")
            total, n = state.get("total"), state.get("frames") or 0
            out["progress"] = {"frames": n, "total": total}
            out["error"] = state.get("error")
            out["upload"] = state.get("upload_name")
            if out["status"] != "done":
                return out
        if info is None:
            return {**out, "status": "failed", "error": out["error"] or "no outputs"}
        outputs = info.summary.get("outputs", {})
        out.update(
            kind=info.kind,
            summary=info.summary,
            headline=_named(info.headline(), state),
            run_id=to_id(info.id),
            video=url_of(outputs.get("video"), info) if info.kind == "video" else None,
            report=url_of(outputs.get("report"), info),
            fps=info.summary.get("fps_video") or 25.0,
            panels=_panels(info.summary),
        )
        if info.kind == "batch":
            out["clips"] = [
                {**c, "id": _clip_id(info, c)} for c in info.summary.get("per_clip", [])
            ]
            out["fleet_report"] = url_of(info.folder / "fleet.html", info)
        else:
            short = _jsonl_short(info)
            if short:
                said = info.summary.get("warnings")
                said = said if isinstance(said, list) else []
                out["summary"] = {**info.summary, "warnings": [*said, short]}
        return out

    def _jsonl_short(info) -> str | None:
        """What the page says when lanes.jsonl holds fewer readable frames than the run
        wrote (a copy cut short, a line damaged): its timelines stop early otherwise."""
        path, total = jsonl_of(info), info.summary.get("frames")
        if path is None or not isinstance(total, int):
            return None
        got = len(index.light(path)[0])
        if got >= total:
            return None
        return (
            f"lanes.jsonl holds {got} readable frames of the {total} this run wrote (cut short "
            "or damaged): the timelines and the per-frame results stop there"
        )

    def jsonl_for(rid: str) -> Path:
        _, info, _state = lookup(rid)
        if info is None or info.kind == "batch":
            raise HTTPException(404, "this run has no per-frame results (yet)")
        path = jsonl_of(info)
        if path is None:
            raise HTTPException(404, "this run's lanes.jsonl is missing")
        return path

    @app.get("/", include_in_schema=False)
    def page_index():
        return FileResponse(STATIC / "index.html")

    @app.get("/runs/{rid}", include_in_schema=False)
    def page_run(rid: str):
        lookup(rid)
        return FileResponse(STATIC / "run.html")

    @app.get("/api/runs")
    def list_runs():
        runs = []
        for info in find_runs(root):
            if info.folder.name == "run" and (info.folder.parent / JOB_FILE).is_file():
                continue  # an upload's run: listed by its job below
            rid = to_id(info.id)
            runs.append(
                {
                    "id": rid,
                    "kind": info.kind,
                    # a run that stopped early (Ctrl-C, a cut file) is listed as partial
                    "status": "done"
                    if info.summary.get("ended", "complete") == "complete"
                    else "partial",
                    "headline": info.headline(),
                    "thumbnail": f"/api/runs/{rid}/thumbnail" if info.kind != "batch" else None,
                }
            )
        up = root / UPLOADS
        if up.is_dir():
            for d in sorted(up.iterdir(), key=lambda p: p.stat().st_mtime, reverse=True):
                st = read_state(d) if d.is_dir() else None
                if st is None:
                    continue
                rid = to_id(f"{UPLOADS}/{d.name}")
                info = run_at(root, d / "run") if (d / "run").is_dir() else None
                runs.append(
                    {
                        "id": rid,
                        "kind": info.kind if info else "upload",
                        "status": st.get("status"),
                        "headline": _named(info.headline(), st)
                        if info
                        else {"input": st.get("upload_name")},
                        "thumbnail": f"/api/runs/{rid}/thumbnail" if info else None,
                    }
                )
        return {"root": str(root), "runs": runs}

    @app.post("/api/runs", status_code=201)
    async def upload(
        file: UploadFile = File(...),
        derain: str = Form("auto"),
        camera: str = Form("auto"),
        compare: bool = Form(True),
        report: bool = Form(True),
    ):
        if derain not in UPLOAD_DERAIN and derain not in bundled_models():
            raise HTTPException(422, f"derain must be auto, none or a bundled model: {derain!r}")
        if camera != "auto" and camera not in BUNDLED:
            raise HTTPException(422, f"camera must be auto or a bundled profile: {camera!r}")
        q = jobs_queue()
        rid, folder = q.new_folder()
        rid = to_id(rid)
        raw = folder / "upload.bin"  # the upload's own name is never a path
        size = 0
        try:
            with open(raw, "wb") as fh:
                while chunk := await file.read(1 << 20):
                    size += len(chunk)
                    if size > limit:
                        raise HTTPException(413, f"upload over the limit of {max_upload_mb:g} MB")
                    fh.write(chunk)
            if size == 0:
                raise HTTPException(422, "the upload is empty")
            try:
                suffix = await asyncio.to_thread(probe_upload, raw)
            except UnrunnableLog as e:
                raise HTTPException(415, str(e)) from None
            except ClearlaneError as e:
                raise HTTPException(415, f"not a video or image clearlane can read: {e}") from None
        except HTTPException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        name = "input" + suffix
        if suffix == ".png":
            from ..io.sources import read_image
            from ..io.writers import write_image

            write_image(folder / name, read_image(raw))
            raw.unlink()
        else:
            raw.replace(folder / name)
        options = RunOptions(derain=derain, camera=camera, compare=compare, report=report)
        upload_name = Path(file.filename or "upload").name[:200]
        q.submit(folder, name, options, upload_name=upload_name, bytes=size)
        return {"id": rid, "status": "queued", "url": f"/runs/{rid}"}

    @app.get("/api/runs/{rid}/frames/{n}")
    def one_frame(rid: str, n: int):
        path = jsonl_for(rid)
        rec = index.record(path, n)
        if rec is None:
            count = len(index.light(path)[1])
            raise HTTPException(404, f"frame {n} is not in this run ({count} frames)")
        return rec

    @app.get("/api/runs/{rid}/frames")
    def frames(rid: str, start: int = 0, count: int | None = None):
        recs = index.records(jsonl_for(rid))
        start = max(0, start)  # a negative start counted from the end, like a slice
        end = len(recs) if count is None else start + max(0, count)
        return {"frames": len(recs), "start": start, "records": recs[start:end]}

    @app.get("/api/runs/{rid}/timeline")
    def run_timeline(rid: str, points: int = 1500):
        recs, _ = index.light(jsonl_for(rid))
        return timeline(recs, points=max(10, min(points, 20000)))

    @app.get("/api/runs/{rid}/events")
    async def events(rid: str):
        lookup(rid)

        async def stream():
            last, quiet = None, 0.0
            while True:
                d = describe(rid)
                msg = {k: d.get(k) for k in ("id", "status", "progress", "error")}
                if msg != last:
                    yield f"data: {json.dumps(msg)}\n\n"
                    last, quiet = msg, 0.0
                elif quiet > 10:
                    yield ": keep-alive\n\n"  # proxies close silent streams
                    quiet = 0.0
                if msg["status"] in ("done", "failed"):
                    return
                await asyncio.sleep(0.3)
                quiet += 0.3

        return StreamingResponse(
            stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"}
        )

    @app.get("/api/runs/{rid}/thumbnail")
    def thumbnail(rid: str):
        _, info, _ = lookup(rid)
        if info is None or info.kind == "batch":
            raise HTTPException(404, "no thumbnail")
        data = _thumbnail(info, thumbs)
        if data is None:
            raise HTTPException(404, "no thumbnail")
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "max-age=60"})

    @app.get("/api/runs/{rid}/images")
    def images(rid: str):
        _, info, _ = lookup(rid)
        if info is None or info.kind != "images":
            raise HTTPException(404, "not an image-folder run")
        out = []
        for i, r in enumerate(index.records(jsonl_for(rid))):
            name = r.get("name", f"{i}")
            img = Path(info.summary["outputs"]["images"]) / f"{name}_lanes.jpg"
            out.append({"index": i, "name": name, "url": url_of(img, info), "record": r})
        return {"images": out}

    @app.get("/api/runs/{rid}")
    def run_status(rid: str):
        return describe(rid)

    @app.get("/files/{rel:path}")
    def files(rel: str):
        p = safe_path(root, rel)
        if p is None:
            raise HTTPException(404, "no such file")
        return FileResponse(p)  # answers Range requests with 206: video seeking works

    return app


def to_id(rel: str) -> str:
    """A run's id in URLs: its folder under the served root with ``~`` for ``/``, one
    path segment, so ``/api/runs/<id>/frames`` cannot be read as a run named ``frames``."""
    return rel.replace("/", ID_SEP) if rel else ID_SEP


def from_id(rid: str) -> str:
    return "" if rid == ID_SEP else rid.replace(ID_SEP, "/")


def _named(headline: dict, state: dict | None) -> dict:
    """An upload's headline names the file as uploaded, not the job's ``input.mp4``."""
    name = (state or {}).get("upload_name")
    return {**headline, "input": name} if name else headline


def _panels(summary: dict) -> list[str]:
    """The panels of a run's video, left to right."""
    panels = summary.get("panels")
    if isinstance(panels, list) and all(isinstance(p, str) for p in panels) and panels:
        return panels
    return ["lanes"]  # a run from before panels were recorded: show the picture whole


def _clip_id(info: RunInfo, clip: dict) -> str | None:
    name = clip.get("clip")
    if not isinstance(name, str):
        return None
    return to_id(f"{info.id}/{name}" if info.id else name)


def _thumbnail(info: RunInfo, cache: dict) -> bytes | None:
    """A 320-px-wide JPEG of the run's first picture, kept per file and modification time."""
    import cv2

    outputs = info.summary.get("outputs", {})
    src = None
    if info.kind == "video":
        for cand in (Path(outputs["video"]), info.folder / "annotated.mp4"):
            if cand.is_file():
                src = cand
                break
    elif info.kind == "images":
        folder = Path(outputs["images"])
        folder = folder if folder.is_dir() else info.folder
        src = next(iter(sorted(folder.glob("*_lanes.jpg"))), None)
    if src is None:
        return None
    key = (str(src), src.stat().st_mtime_ns)
    if key in cache:
        return cache[key]
    if info.kind == "video":
        from ..io.sources import VideoReader

        try:
            image = next(iter(VideoReader(src))).image
        except (ClearlaneError, StopIteration):
            return None
    else:
        image = cv2.imread(str(src))
        if image is None:
            return None
    panels = _panels(info.summary)
    if info.kind == "video" and len(panels) > 1 and "lanes" in panels:
        # a side-by-side video: the lanes panel alone reads at thumbnail size
        k, w = panels.index("lanes"), image.shape[1] // len(panels)
        image = image[:, k * w : (k + 1) * w]
    h, w = image.shape[:2]
    small = cv2.resize(image, (320, max(1, round(h * 320 / w))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])
    if not ok:
        return None
    if len(cache) > 256:
        cache.clear()
    cache[key] = buf.tobytes()
    return cache[key]


def serve(
    root: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8765,
    max_upload_mb: float = 500,
    jobs: int = 1,
    log=print,
) -> None:
    """Serve ``root`` until Ctrl-C (uvicorn).

    Raises:
        ClearlaneError: a port outside 1-65535, or an address and port it cannot listen on
            (in use, or not this machine's), found before the server starts.
    """
    import socket

    import uvicorn

    if not 1 <= port <= 65535:
        raise ClearlaneError(f"--port {port}: give a port from 1 to 65535")
    if not 0 < max_upload_mb < float("inf"):  # NaN fails too
        raise ClearlaneError(f"--max-upload-mb {max_upload_mb:g}: give a size above 0 MB")
    try:
        info = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
        with socket.socket(info[0], socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(info[4])
    except OSError as e:
        raise ClearlaneError(
            f"{host}:{port}: cannot listen there ({e.strerror or e}); choose another --port "
            "or --host"
        ) from None
    app = create_app(root, max_upload_mb=max_upload_mb, jobs=jobs)
    unreadable: list[Path] = []
    hidden: list[Path] = []
    find_runs(root, unreadable=unreadable, hidden=hidden)
    for path in unreadable:
        log(
            f"warning: {path}: not a run's summary (unreadable, not JSON, or without its "
            "outputs); that run is left out"
        )
    for path in hidden:
        log(f"warning: {path}: a folder name with '~' is not served (run ids use it); rename it")
    if host not in ("127.0.0.1", "localhost", "::1"):
        log(
            f"warning: serving on {host}: anyone who can reach this machine can see the runs "
            "and upload files; there is no login"
        )
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    log(f"clearlane serve: {Path(root).resolve()} at http://{shown}:{port}/ (Ctrl-C stops)")
    # an open event stream (a page watching a job) must not hold the stop for the job
    uvicorn.run(app, host=host, port=port, log_level="warning", timeout_graceful_shutdown=3)
