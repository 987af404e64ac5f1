"""Uploaded runs for ``clearlane serve``: checked, queued, and run in worker processes.

A job's state lives in ``job.json`` in its folder (``queued``, ``running``, ``done``,
``failed``, with progress and the error), written atomically by whoever changes it: the
server when it queues, the worker process while it runs. The server reads it back for the
API and the event stream, so a job's state survives the request that made it.
"""

from __future__ import annotations

import json
import multiprocessing
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from ..errors import ClearlaneError, CutShort
from ..runner import RunOptions

JOB_FILE = "job.json"
STATUSES = ("queued", "running", "done", "failed")
UPLOADS = "uploads"


def write_state(folder: Path, **state) -> dict:
    """Merge ``state`` into ``folder/job.json`` (atomically: temporary name, rename)."""
    path = folder / JOB_FILE
    old = read_state(folder) or {}
    new = {**old, **state, "updated": time.time()}
    tmp = folder / (JOB_FILE + ".part")
    tmp.write_text(json.dumps(new))
    tmp.replace(path)
    return new


def read_state(folder: Path) -> dict | None:
    try:
        d = json.loads((folder / JOB_FILE).read_text())
    except (OSError, ValueError, RecursionError):
        return None
    return d if isinstance(d, dict) else None


#: Robot logs by their first bytes: FFmpeg would read the JPEG messages inside one as a
#: video (every camera of the log interleaved, the stamps lost).
LOG_MAGIC = ((b"\x89MCAP", ".mcap"), (b"#ROSBAG V2.0", ".bag"))


class UnrunnableLog(ClearlaneError):
    """An uploaded robot log the server cannot run (its message says why, whole)."""


def probe_upload(path: Path) -> str:
    """What an uploaded file is, by its content (never its name): ``".png"`` for an
    image (it is re-saved as PNG), ``".mcap"`` or ``".bag"`` for a robot log with one image
    topic, or the suffix its video container gets.

    Raises:
        UnrunnableLog: a robot log with no image topic or several, or one the server
            cannot read (the ``ros`` extra missing).
        ClearlaneError: neither a decodable image nor a video with a decodable frame.
    """
    import cv2

    from ..io.sources import read_image

    with open(path, "rb") as fh:
        head = fh.read(16)
    for magic, suffix in LOG_MAGIC:
        if head.startswith(magic):
            return _probe_log(path, suffix)
    if head.startswith((b"GIF87a", b"GIF89a")):
        # OpenCV reads a GIF's first frame only, so an animation lost the rest unsaid;
        # `clearlane run` takes no GIF either
        raise ClearlaneError("a GIF (animated or not): give a video (mp4, mkv) or an image")

    if cv2.haveImageReader(str(path)):
        read_image(path)  # decodes it: a truncated or oversized image says so here
        return ".png"
    import av

    from ..io.sources import main_video_stream

    try:
        with av.open(str(path)) as container:
            stream = main_video_stream(container)
            if stream is None:
                raise ClearlaneError("the file holds no video stream")
            fmt = container.format.name
            for _ in container.decode(stream):
                break
            else:
                raise ClearlaneError("the video holds no decodable frame")
    except (av.FFmpegError, ValueError, OSError) as e:
        raise ClearlaneError(f"neither an image nor a video ({type(e).__name__})") from None
    return ".mp4" if "mp4" in fmt or "mov" in fmt else ".mkv"


def _probe_log(path: Path, suffix: str) -> str:
    """``suffix`` for a log the upload can run (one image topic: a form has no --topic)."""
    import os

    from ..io.logs import image_topics, pick_topic

    named = path.with_name("probe" + suffix)  # the log readers go by the suffix
    os.link(path, named)
    try:
        pick_topic(image_topics(named), None, source=f"the robot log ({suffix})")
    except ClearlaneError as e:
        why = str(e).replace(str(named), "the robot log")  # not the server's folders
        raise UnrunnableLog(
            f"{why}. The upload form takes a log with one image topic; `clearlane run` "
            "takes any, with --topic"
        ) from None
    finally:
        named.unlink()
    return suffix


def _run_job(folder: str, input_name: str, options: RunOptions) -> None:
    """The worker process's side of a job: ``run_clip`` with its progress in ``job.json``."""
    from ..runner import run_clip

    out = Path(folder)
    write_state(out, status="running", started=time.time(), frames=0)
    last = [0.0]

    class Bar:
        def __init__(self, total, desc):
            self.total, self.n = total, 0
            write_state(out, total=total)

        def update(self, k=1):
            self.n += k
            now = time.monotonic()
            if now - last[0] > 0.25:  # a few writes a second, not one per frame
                last[0] = now
                write_state(out, frames=self.n)

        def close(self):
            write_state(out, frames=self.n)

    try:
        summary = run_clip(out / input_name, out / "run", options, progress=Bar)
    except CutShort as e:
        if e.summary is None:
            write_state(out, status="failed", error=str(e))
            return
        # a truncated upload: its run holds the frames read, as `run` keeps them
        summary = e.summary
        write_state(out, warning=str(e))
    except ClearlaneError as e:
        write_state(out, status="failed", error=str(e))
        return
    except Exception as e:  # the job fails; the server goes on
        write_state(out, status="failed", error=f"{type(e).__name__}: {e}")
        return
    write_state(out, status="done", frames=summary["frames"], finished=time.time())


def _fail_unfinished(folders, error: str) -> None:
    """Mark the jobs among ``folders`` still queued or running as failed, saying why."""
    for d in folders:
        s = read_state(d) if d.is_dir() else None
        if s and s.get("status") in ("queued", "running"):
            write_state(d, status="failed", error=error)


class JobQueue:
    """Runs uploaded clips ``jobs`` at a time in worker processes.

    Args:
        root: the served folder; jobs go to ``root/uploads/<id>/``.
        jobs: worker processes (jobs that run at once); the rest wait as ``queued``.
    """

    def __init__(self, root: Path, *, jobs: int = 1) -> None:
        self.root = Path(root)
        self.folder = self.root / UPLOADS
        self._pool = ProcessPoolExecutor(
            max_workers=jobs, mp_context=multiprocessing.get_context("spawn")
        )
        self._futures: dict = {}
        self._closing = False
        # jobs a previous server left will never finish (the app builds its queue at
        # start, so that a page waiting on one is not left waiting)
        if self.folder.is_dir():
            _fail_unfinished(self.folder.iterdir(), "the server stopped before it finished")

    def new_folder(self) -> tuple[str, Path]:
        """A fresh job id and its folder (the id is random: no upload name in a path)."""
        jid = uuid.uuid4().hex[:16]
        folder = self.folder / jid
        folder.mkdir(parents=True)
        return f"{UPLOADS}/{jid}", folder

    def submit(self, folder: Path, input_name: str, options: RunOptions, **info) -> None:
        write_state(folder, status="queued", frames=0, total=None, error=None, **info)
        fut = self._pool.submit(_run_job, str(folder), input_name, options)
        self._futures[folder.name] = fut

        def done(f, folder=folder):
            exc = None if f.cancelled() else f.exception()
            # the worker process died (killed, out of memory); not when close() ended it,
            # which says so itself
            if exc is not None and not self._closing:
                write_state(folder, status="failed", error=f"worker stopped: {exc!r}")

        fut.add_done_callback(done)

    def close(self) -> None:
        """Stop now: queued jobs are cancelled and running ones ended, each marked failed.
        Waiting for a running job kept Ctrl-C waiting for minutes, and a second signal
        then hung the interpreter's exit inside the pool's own join."""
        self._closing = True
        # Python 3.11 has no public way to end a pool's workers (3.14's kill_workers), and
        # shutdown() forgets them: take them first. Killed, not asked: a run in a worker
        # takes SIGTERM as a stop request and first finishes its outputs.
        procs = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.kill()
        _fail_unfinished(
            (self.folder / name for name in self._futures),
            "the server was stopped before it finished",
        )
