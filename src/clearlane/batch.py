"""Many clips at once: ``clearlane batch`` on Dask (``dask.distributed``).

Every clip is one task that runs :func:`~clearlane.runner.run_clip`, the same function as
``clearlane run``, in a worker process pinned to one thread per library. Without a
scheduler address a :class:`~distributed.LocalCluster` starts on 127.0.0.1; with one, the
clips go to that cluster, whose workers must see the output folder (a shared file system)
and the inputs (shared paths or ``fsspec`` URLs, fetched by the worker).

Per clip the worker writes what ``run`` writes under ``OUT/<clip>/``, then ``frames.parquet``
(its rows of the fleet table) and, last, ``batch.json`` with the key of its input and
settings. A clip whose ``batch.json`` holds the same key, with its outputs in place, is
complete: running the same command again skips it. The driver then gathers the rows into
``OUT/fleet.parquet`` and writes ``fleet_summary.json`` and ``fleet.html``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ClearlaneError, CutShort
from .io.logs import LOG_SUFFIXES, is_log
from .io.sources import IMAGE_SUFFIXES, VIDEO_SUFFIXES, is_video, visible
from .io.text import decode_text
from .io.writers import write_text
from .runner import RunOptions, check_options, folder_lock, run_clip

#: The fleet table: a row per frame, these columns with their pyarrow types.
FLEET_TYPES = {
    "video": "string",
    "clip": "string",
    "frame": "int64",
    "time_s": "float64",
    "found": "bool_",
    "status": "string",
    "offset_m": "float64",
    "curvature_m": "float64",
    "width_m": "float64",
    "confidence": "float64",
    "rain_score": "float64",
    "derain_ran": "bool_",
    "derained": "bool_",
}
FLEET_COLUMNS = tuple(FLEET_TYPES)
MANIFEST_SUFFIXES = (".txt", ".csv", ".lst")
CLIP_SUFFIXES = VIDEO_SUFFIXES + LOG_SUFFIXES
PROGRESS_TOPIC = "clearlane-progress"
_DONE_FILE = "batch.json"
#: a clip whose input ended early: finished, its rows kept (see :class:`ClipResult`)
CUT_SHORT = "cut short"
_ROWS_FILE = "frames.parquet"


@dataclass(frozen=True)
class ClipJob:
    """One clip of a batch.

    Attributes:
        source: a local path (absolute) or an ``fsspec`` URL: a video, or a folder of
            images from one drive.
        name: its output folder under ``OUT`` (the file's stem; made unique).
        key: a hash of the input's identity (path, size, modification time), the run
            options and the clearlane version; what resume compares.
        size: the input's bytes (the longest clips are sent first).
    """

    source: str
    name: str
    key: str
    size: int = 0


@dataclass(frozen=True)
class ClipResult:
    """How one clip went: ``status`` is ``done``, ``skipped`` (complete from an earlier run),
    ``cut short`` (the input ended early: its outputs and rows hold what was read, and
    ``error`` says where) or ``failed`` (with ``error``, one line)."""

    source: str
    name: str
    status: str
    seconds: float = 0.0
    summary: dict | None = None
    error: str | None = None


@dataclass
class BatchResult:
    """The clips of a batch and where its fleet outputs are."""

    clips: list[ClipResult] = field(default_factory=list)
    outputs: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def failed(self) -> list[ClipResult]:
        return [c for c in self.clips if c.status == "failed"]


def _fs(url: str):
    """(filesystem, path) of an input; plain paths are local.

    Raises:
        ClearlaneError: a URL scheme whose fsspec filesystem needs packages not installed
            (http(s) needs aiohttp and requests, s3 s3fs, ...), named in one line.
    """
    import fsspec

    try:
        return fsspec.core.url_to_fs(url)
    except ImportError as e:
        # fsspec's message names the packages ("HTTPFileSystem requires "requests" and
        # "aiohttp" to be installed"); one line of it, without the traceback
        why = " ".join(str(e).split()) or type(e).__name__
        raise ClearlaneError(f"{url}: cannot read this kind of URL here ({why})") from None
    except ValueError as e:  # an unknown protocol
        raise ClearlaneError(f"{url}: {e}") from None


def _is_url(s: str) -> bool:
    return "://" in s and not s.startswith("file://")


def expand_inputs(inputs: Iterable[str], *, exclude: str | Path | None = None) -> list[str]:
    """The clips named by ``inputs``: videos, folders, globs, manifests (``.txt``/``.csv``/
    ``.lst``: one path or URL per line, or a CSV with a ``path`` column; relative entries
    are relative to the manifest), each possibly an ``fsspec`` URL.

    A folder gives every video and robot log below it (a ROS 2 bag folder is one clip), and
    every folder below it that holds images directly (one clip of consecutive frames).
    Files under ``exclude`` (the output folder) are left out, so a batch run again does not
    take its own videos as input.

    Raises:
        ClearlaneError: an input that does not exist, or names no clip. A local path a
            manifest lists that does not exist is kept, so that it fails alone.
    """
    skip = Path(exclude).resolve() if exclude is not None else None
    clips: list[str] = []
    for item in inputs:
        found = _expand_one(str(item))
        if not found:
            raise ClearlaneError(f"{item}: names no video or image folder")
        clips += found
    if skip is not None:
        clips = [c for c in clips if _is_url(c) or not Path(c).resolve().is_relative_to(skip)]
    seen: set[str] = set()
    unique = [c for c in clips if not (c in seen or seen.add(c))]
    if not unique:
        raise ClearlaneError("no clips to process (all inputs are inside the output folder?)")
    return unique


def _expand_one(item: str) -> list[str]:
    fs, path = _fs(item)
    url = _is_url(item)
    proto = item.split("://", 1)[0] + "://" if url else ""

    def name(p: str) -> str:
        return proto + p if url else str(Path(p).resolve())

    if any(ch in path for ch in "*?["):
        matches = sorted(fs.glob(path))
        if not matches:
            raise ClearlaneError(f"{item}: the pattern matches nothing")
        return [c for m in matches for c in _expand_one(name(m))]
    if not fs.exists(path):
        raise ClearlaneError(f"{item}: no such file or folder")
    if not url and is_log(path):  # a ROS 2 bag folder (or a .bag / .mcap file) is one clip
        return [name(path)]
    if fs.isdir(path):
        # not hidden files: macOS's '._clip.mp4' metadata beside each copied clip
        files = sorted(f for f in fs.find(path) if visible(Path(f).name))
        if not url:  # a bag folder below is one clip, not its storage files
            bags = sorted({str(Path(f).parent) for f in files if Path(f).name == "metadata.yaml"})
            files = [f for f in files if not any(f.startswith(b + "/") for b in bags)]
        else:
            bags = []
        videos = [name(f) for f in files if _is_clip(f, url=url)]
        videos += [name(b) for b in bags]
        image_dirs = sorted(
            {str(Path(f).parent) for f in files if Path(f).suffix.lower() in IMAGE_SUFFIXES}
        )
        return videos + [name(d) for d in image_dirs]
    suffix = Path(path).suffix.lower()
    if suffix in MANIFEST_SUFFIXES:
        base = item.rsplit("/", 1)[0] if url else str(Path(path).resolve().parent)
        out: list[str] = []
        gone: list[str] = []
        for entry in _manifest_entries(fs, path, csv=suffix == ".csv"):
            if not _is_url(entry) and not entry.startswith("/"):
                entry = f"{base}/{entry}" if url else str(Path(base) / entry)
            local = not url and not _is_url(entry)
            if local and not any(ch in entry for ch in "*?[") and not Path(entry).exists():
                # a fleet's list outlives some of its clips: that clip fails alone (its
                # error names it), the rest run, as a broken clip does
                out.append(str(Path(entry).resolve()))
                gone.append(entry)
                continue
            try:
                out += _expand_one(entry)
            except ClearlaneError as e:
                raise ClearlaneError(f"{e} (listed in {item})") from None
        if gone and len(gone) == len(out):  # none there: a list read from the wrong folder
            raise ClearlaneError(
                f"{gone[0]}: no such file or folder (listed in {item}, none of whose "
                f"{len(gone)} clip{'' if len(gone) == 1 else 's'} is there)"
            )
        return out
    if _is_clip(path, url=url):
        return [name(path)]
    raise ClearlaneError(
        f"{item}: not a video or log ({', '.join(CLIP_SUFFIXES)}), folder or manifest "
        f"({', '.join(MANIFEST_SUFFIXES)})"
    )


def _is_clip(path: str, *, url: bool) -> bool:
    """A video or log by its suffix; a local file also as ``run`` knows one (``is_video``:
    a camera's ``clip_0001`` by its first bytes)."""
    return Path(path).suffix.lower() in CLIP_SUFFIXES or (not url and is_video(path))


#: a CSV manifest's column of clips, by its header (the first found); none: the first column
PATH_COLUMNS = ("path", "file", "video", "clip", "source", "url")


def _manifest_entries(fs, path: str, *, csv: bool) -> list[str]:
    with fs.open(path, "rb") as fh:
        text = decode_text(fh.read(), source=path)
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if not csv:
        return lines
    import csv as csvmod

    rows = list(csvmod.reader(lines))
    if not rows:
        return []
    header = [h.strip().lower() for h in rows[0]]
    named = [h for h in PATH_COLUMNS if h in header]
    if named:
        col = header.index(named[0])
        rows = rows[1:]
    else:
        col = 0  # no header: the first column holds the paths
    return [r[col].strip() for r in rows if len(r) > col and r[col].strip()]


def _identity(source: str) -> dict:
    """What changes when the input changes: size and modification time (for a folder, of
    each file in it: the images of a sequence, or a ROS 2 bag's storage)."""
    fs, path = _fs(source)
    if not fs.exists(path):  # a manifest's entry gone missing: its run fails alone
        return {"size": 0, "missing": True}
    if fs.isdir(path):
        files = [f for f in fs.ls(path, detail=True) if f["type"] == "file"]
        return {
            "files": len(files),
            "size": sum(int(f.get("size") or 0) for f in files),
            "mtime": max((_mtime(f) for f in files), default=0.0),
        }
    info = fs.info(path)
    return {"size": int(info.get("size") or 0), "mtime": _mtime(info)}


def _mtime(info: dict) -> float | str:
    for k in ("mtime", "LastModified", "last_modified", "ETag", "etag", "created"):
        if info.get(k) is not None:
            v = info[k]
            return float(v) if isinstance(v, int | float) else str(v)
    return 0.0


def plan(inputs: Sequence[str], out: str | Path, options: RunOptions) -> list[ClipJob]:
    """The clips of ``inputs`` with their output names and resume keys.

    Names are file stems (a folder of images: the folder's name); stems that repeat get a
    short hash of the full source, so ``a/clip.mp4`` and ``b/clip.mp4`` keep both outputs.
    """
    from . import __version__

    out = Path(out)
    sources = expand_inputs(inputs, exclude=out)
    stems = [_stem(s) for s in sources]
    repeated = {k for k, n in Counter(stems).items() if n > 1}
    jobs = []
    settings = json.dumps(options.to_dict(), sort_keys=True)
    for src, stem in zip(sources, stems):
        name = stem
        if stem in repeated:
            name = f"{stem}-{hashlib.sha1(src.encode()).hexdigest()[:6]}"
        identity = _identity(src)
        ident = json.dumps({"source": src, **identity}, sort_keys=True)
        key = hashlib.sha256(f"{ident}|{settings}|{__version__}".encode()).hexdigest()[:20]
        jobs.append(ClipJob(src, name, key, identity["size"]))
    return jobs


def _stem(source: str) -> str:
    p = source.rstrip("/").rsplit("/", 1)[-1]
    stem = Path(p).stem if Path(p).suffix.lower() in CLIP_SUFFIXES else p
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in stem).strip(".")
    return safe or "clip"


def is_complete(job: ClipJob, out: str | Path) -> bool:
    """Whether ``OUT/<clip>/`` holds a finished run of this clip with these settings."""
    return earlier_result(job, out) is not None


def earlier_result(job: ClipJob, out: str | Path, *, status: str = "skipped") -> ClipResult | None:
    """The finished run of this clip with these settings that ``OUT/<clip>/`` holds, as
    ``status`` (a clip cut short stays ``cut short``, with where it ended: a resume listed
    it as complete and the cut went unsaid); None when there is none."""
    folder = Path(out) / job.name
    try:
        done = json.loads((folder / _DONE_FILE).read_text())
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(done, dict) or done.get("key") != job.key:
        return None
    if done.get("status") not in ("done", CUT_SHORT):
        return None
    outputs = summary.get("outputs", {}) if isinstance(summary, dict) else {}
    if not isinstance(outputs, dict):
        return None
    paths = [v for v in outputs.values() if isinstance(v, str)]
    if not (folder / _ROWS_FILE).is_file() or not all(Path(p).exists() for p in paths):
        return None
    if done["status"] == CUT_SHORT:
        error = done.get("error") if isinstance(done.get("error"), str) else "cut short"
        return ClipResult(job.source, job.name, CUT_SHORT, summary=summary, error=error)
    return ClipResult(job.source, job.name, status, summary=summary)


class _EventBar:
    """A progress bar for :func:`run_to_outputs` that reports frames to the driver as Dask
    events instead of drawing (a worker has no terminal)."""

    EVERY = 10

    def __init__(self, worker, clip: str, total: int | None) -> None:
        self.worker, self.clip, self.total, self.pending = worker, clip, total, 0
        self._send({"clip": clip, "start": True, "total": total, "frames": 0})

    def _send(self, msg: dict) -> None:
        try:
            self.worker.log_event(PROGRESS_TOPIC, msg)
        except Exception:  # progress is a nicety: a scheduler hiccup must not fail a clip
            pass

    def update(self, n: int = 1) -> None:
        self.pending += n
        if self.pending >= self.EVERY:
            self._send({"clip": self.clip, "frames": self.pending})
            self.pending = 0

    def close(self) -> None:
        if self.pending:
            self._send({"clip": self.clip, "frames": self.pending})
            self.pending = 0


def _tune_malloc() -> None:
    """Undo Dask's ``MALLOC_TRIM_THRESHOLD_=65536`` for this process. Its nanny sets it
    before starting a worker, and an explicit trim threshold turns off glibc's adaptive
    mmap threshold, so every frame-sized array is mapped fresh and page-faulted in: on a
    120-frame 720p clip processing fell from 108 to 73 frames/s and system time rose from
    0.7 to 3.4 s. Fixed thresholds keep such arrays on the reusable heap."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to undo
        return
    if mallopt is not None:
        m_trim_threshold, m_mmap_threshold = -1, -3  # from glibc's malloc.h
        mallopt(m_mmap_threshold, 64 << 20)
        mallopt(m_trim_threshold, 256 << 20)


def process_clip(job: ClipJob, out: str, options: RunOptions, *, threads: int = 1) -> ClipResult:
    """Run one clip (a Dask task; also callable directly): what ``clearlane run`` writes,
    then the clip's fleet rows and its completion record. Never raises for a bad clip: the
    failure comes back as a result, so the other clips go on.

    Args:
        threads: the thread budget of each library (:func:`~clearlane.threads.set_threads`);
            1, a worker per core, also decodes and encodes in line.
    """
    from .threads import set_threads

    _tune_malloc()
    set_threads(threads)
    folder = Path(out) / job.name
    t0 = time.perf_counter()
    fetched = None
    try:
        worker = None
        try:
            from distributed import get_worker

            worker = get_worker()
        except (ImportError, ValueError):
            pass
        local = job.source
        if _is_url(job.source):
            fetched = Path(tempfile.mkdtemp(prefix="clearlane-fetch-"))
            local = str(_fetch(job.source, fetched))
        (folder / _DONE_FILE).unlink(missing_ok=True)
        progress = None
        if worker is not None:

            def progress(total, desc, worker=worker):
                return _EventBar(worker, job.name, total)

        summary = run_clip(local, folder, options, progress=progress)
        write_rows(folder, job.source, job.name, summary)
        _write_done(folder, job, "done")
        return ClipResult(job.source, job.name, "done", time.perf_counter() - t0, summary)
    except KeyboardInterrupt:
        raise
    except CutShort as e:
        err = " ".join(str(e).split())
        if e.summary is not None:  # a truncated file runs the same again: kept as finished
            try:
                write_rows(folder, job.source, job.name, e.summary)
                _write_done(folder, job, CUT_SHORT, error=err)
                seconds = time.perf_counter() - t0
                return ClipResult(job.source, job.name, CUT_SHORT, seconds, e.summary, error=err)
            except Exception as rows:
                err = f"{err}; its rows: {type(rows).__name__}: {rows}"
    except ClearlaneError as e:
        err = str(e)
    except OSError as e:
        err = f"{e.filename + ': ' if getattr(e, 'filename', None) else ''}{e.strerror or e}"
    except Exception as e:  # a clip must not take the batch down; name what broke
        err = f"{type(e).__name__}: {e}"
    finally:
        if fetched is not None:
            shutil.rmtree(fetched, ignore_errors=True)
    err = " ".join(err.split())
    try:
        _write_done(folder, job, "failed", error=err)
    except OSError:
        pass
    return ClipResult(job.source, job.name, "failed", time.perf_counter() - t0, error=err)


def _fetch(url: str, into: Path) -> Path:
    fs, path = _fs(url)
    target = into / Path(path.rstrip("/")).name
    fs.get(path, str(target), recursive=fs.isdir(path))
    return target


def _write_done(folder: Path, job: ClipJob, status: str, *, error: str | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    record = {"source": job.source, "key": job.key, "status": status, "error": error}
    write_text(folder / _DONE_FILE, json.dumps(record, indent=2))


def _schema():
    import pyarrow as pa

    return pa.schema([(k, getattr(pa, t)()) for k, t in FLEET_TYPES.items()])


def write_rows(folder: Path, source: str, clip: str, summary: dict) -> Path:
    """``folder/frames.parquet``: the clip's rows of the fleet table, from its JSON lines."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .io.records import read_scalars

    fps = summary.get("fps_video")
    records, _ = read_scalars(Path(summary["outputs"]["jsonl"]))  # polylines not needed
    cols: dict[str, list] = {k: [r.get(k) for r in records] for k in FLEET_COLUMNS}
    cols["video"], cols["clip"] = [source] * len(records), [clip] * len(records)
    cols["time_s"] = [r["frame"] / fps if fps else None for r in records]
    table = pa.table(cols, schema=_schema())
    target = folder / _ROWS_FILE
    tmp = folder / (_ROWS_FILE + ".part")
    pq.write_table(table, tmp)
    tmp.replace(target)
    return target


@contextlib.contextmanager
def _ctrl_c_ignored():
    """SIGINT ignored while the local workers start, so that they inherit it ignored: a
    terminal's Ctrl-C goes to the whole process group, and each worker printed two
    tracebacks of its own before the driver, which cancels the clips and closes the
    cluster, said what happened. Only on the main thread, where signals are set."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def gather(out: str | Path, results: Sequence[ClipResult], *, command: str = "") -> dict:
    """Write ``fleet.parquet`` (the rows of every finished clip), ``fleet_summary.json``
    and ``fleet.html`` into ``out``; returns their paths."""
    import pyarrow.parquet as pq

    from .viz.fleet import write_fleet_report

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "table": str(out / "fleet.parquet"),
        "summary": str(out / "fleet_summary.json"),
        "report": str(out / "fleet.html"),
    }
    # one clip's rows in memory at a time: a fleet of 1,000 hours is 90 million rows
    tmp = out / "fleet.parquet.part"
    with pq.ParquetWriter(tmp, _schema()) as writer:
        for r in results:
            if r.status != "failed":
                writer.write_table(pq.read_table(out / r.name / _ROWS_FILE, schema=_schema()))
    tmp.replace(out / "fleet.parquet")
    clips = [clip_row(r) for r in results]
    done = [c for c in clips if c["status"] != "failed"]
    frames = sum(c["frames"] or 0 for c in done)
    summary = {
        "command": command,
        "clips": len(clips),
        "done": sum(c["status"] == "done" for c in clips),
        "skipped": sum(c["status"] == "skipped" for c in clips),
        "cut_short": sum(c["status"] == CUT_SHORT for c in clips),
        "failed": sum(c["status"] == "failed" for c in clips),
        "frames": frames,
        "found_rate": (sum(c["found"] or 0 for c in done) / frames) if frames else 0.0,
        "per_clip": clips,
        "outputs": paths,
    }
    write_text(out / "fleet_summary.json", json.dumps(summary, indent=2))
    write_fleet_report(out / "fleet.html", summary)
    return paths


def clip_row(r: ClipResult) -> dict:
    """One clip's line of the fleet summary."""
    s = r.summary or {}
    n = s.get("frames")
    outputs = s.get("outputs", {}) if isinstance(s.get("outputs"), dict) else {}
    return {
        "clip": r.name,
        "video": r.source,
        "status": r.status,
        "frames": n,
        "found": s.get("found"),
        "found_rate": s.get("found_rate"),
        "rain_share": (s.get("derain_ran_frames", 0) / n) if n else None,
        "fps": s.get("fps_wall"),
        "seconds": round(r.seconds, 3),
        "camera": s.get("camera"),
        "warnings": s.get("warnings", []),
        "error": r.error,
        "report": outputs.get("report"),
        "video_out": outputs.get("video"),
    }


def run_batch(
    inputs: Sequence[str],
    out: str | Path,
    options: RunOptions = RunOptions(),
    *,
    workers: int | None = None,
    threads: int = 1,
    scheduler: str | None = None,
    connect_timeout_s: float = 10.0,
    dashboard: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = print,
    command: str = "",
) -> BatchResult:
    """Run every clip of ``inputs`` on a Dask cluster; write per-clip outputs and the fleet
    table, summary and report into ``out``.

    Args:
        workers: local worker processes (default: the core count); ignored with
            ``scheduler``.
        threads: threads each worker's libraries use for its clip (OpenCV, onnxruntime,
            the decoder, x264). 1 (default), with a worker per core, uses every core
            without oversubscribing; raise it when there are fewer clips than cores.
        scheduler: a Dask scheduler address (``tcp://host:8786``) to use instead of a local
            cluster.
        connect_timeout_s: how long to try reaching ``scheduler``.
        dashboard: serve the local cluster's dashboard (its link goes to ``log``).
        progress: draw bars over clips and frames.

    Clips complete from an earlier run with the same settings are skipped. Ctrl-C cancels
    the clips in flight, writes the fleet outputs of those finished, and re-raises.

    Returns:
        Every clip's result (see :attr:`BatchResult.failed`) and the fleet outputs.
    """
    t0 = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ClearlaneError(f"{out}: exists and is not a folder; -o names an output folder")
    if workers is not None and workers < 1:
        raise ClearlaneError(f"--workers {workers}: need at least one")
    if threads < 1:
        raise ClearlaneError(f"--threads {threads}: need at least one")
    check_options(options)  # once, before a cluster starts: not a failure per clip
    jobs = plan(inputs, out, options)
    out.mkdir(parents=True, exist_ok=True)
    lock = folder_lock(out, name=".clearlane-batch.lock", what="clearlane batch")
    results: dict[str, ClipResult] = {}
    try:
        todo = []
        for job in jobs:
            earlier = earlier_result(job, out)
            if earlier is not None:
                results[job.name] = earlier
            else:
                todo.append(job)
        # the longest clips first: the last clips to finish are then short ones, and the
        # workers finish together
        todo.sort(key=lambda j: -j.size)
        if results:
            log(f"{len(results)} of {len(jobs)} clips complete from an earlier run: skipped")
        if todo:
            try:
                _run_on_dask(
                    todo,
                    out,
                    options,
                    results,
                    log,
                    workers=workers,
                    threads=threads,
                    scheduler=scheduler,
                    timeout_s=connect_timeout_s,
                    dashboard=dashboard,
                    progress=progress,
                )
            except KeyboardInterrupt:
                # a clip that finished on its worker while its result was still on the way
                # is complete on disk: keep it in the fleet outputs
                for job in todo:
                    earlier = (
                        None if job.name in results else earlier_result(job, out, status="done")
                    )
                    if earlier is not None:
                        results[job.name] = earlier
                _gather_ordered(out, jobs, results, command)
                raise
        outputs = _gather_ordered(out, jobs, results, command)
    finally:
        lock.close()
    ordered = [results[j.name] for j in jobs if j.name in results]
    return BatchResult(ordered, outputs, time.perf_counter() - t0)


def _gather_ordered(out: Path, jobs, results: dict, command: str) -> dict:
    return gather(out, [results[j.name] for j in jobs if j.name in results], command=command)


def _run_on_dask(
    todo,
    out,
    options,
    results,
    log,
    *,
    workers,
    threads,
    scheduler,
    timeout_s,
    dashboard,
    progress,
):
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ClearlaneError("clearlane batch needs Dask: pip install 'clearlane[batch]'") from None
    from tqdm import tqdm

    cluster = None
    if scheduler is None:
        # no more workers than clips: each costs a process start
        from .threads import usable_cores

        n = min(workers or usable_cores(), len(todo))
        with _ctrl_c_ignored():
            cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:8787" if dashboard else None,
                silence_logs=40,  # errors only: a clip's failure is reported by us, once
            )
        client = Client(cluster)
        where = f"local cluster, {n} worker process{'es' if n > 1 else ''}"
    else:
        try:
            client = Client(scheduler, timeout=f"{timeout_s}s")
        except (OSError, TimeoutError) as e:
            raise ClearlaneError(f"{scheduler}: cannot reach the Dask scheduler ({e})") from None
        where = f"cluster at {scheduler}, {len(client.scheduler_info()['workers'])} workers"
    log(f"{len(todo)} clips on a {where}")
    if client.dashboard_link and (scheduler is not None or dashboard):
        log(f"dashboard: {client.dashboard_link}")
    clips_bar = tqdm(
        total=len(todo),
        desc="clips",
        unit="clip",
        disable=not progress or None,
        position=0,
        dynamic_ncols=True,
    )
    frames_bar = tqdm(
        total=0,
        desc="frames",
        unit="frame",
        disable=not progress or None,
        position=1,
        dynamic_ncols=True,
    )

    def on_event(event) -> None:
        msg = event[1] if isinstance(event, tuple) else event
        if not isinstance(msg, dict):
            return
        if msg.get("start") and msg.get("total"):
            frames_bar.total = (frames_bar.total or 0) + int(msg["total"])
            frames_bar.refresh()
        frames_bar.update(int(msg.get("frames", 0)))

    futures = []
    try:
        client.subscribe_topic(PROGRESS_TOPIC, on_event)
        futures = client.map(
            process_clip,
            todo,
            out=str(out.resolve()),
            options=options,
            threads=threads,
            key=[f"clip-{j.name}-{j.key[:8]}" for j in todo],
            pure=False,
        )
        by_key = {f.key: j for f, j in zip(futures, todo)}
        for fut in as_completed(futures):
            job = by_key[fut.key]
            try:
                r = fut.result()
            except Exception as e:  # the worker died (killed, out of memory): this clip only
                r = ClipResult(
                    job.source,
                    job.name,
                    "failed",
                    error=" ".join(f"worker lost: {type(e).__name__}: {e}".split()),
                )
            results[job.name] = r
            if r.status in ("failed", CUT_SHORT):
                # most errors name their file themselves: once is enough
                named = str(r.error).startswith(str(job.source))
                said = r.error if named else f"{job.source}: {r.error}"
                clips_bar.write(f"{r.status}: {said}", file=sys.stderr)
            clips_bar.update(1)
    except KeyboardInterrupt:
        clips_bar.write("interrupted: cancelling the clips in flight")
        # the event loop's callbacks fail as the cluster goes down under them, and tornado
        # logs each with a traceback: we have said what happened, once
        for name in ("tornado.application", "tornado.general", "distributed", "asyncio"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        client.cancel(futures, force=True)
        raise
    finally:
        clips_bar.close()
        frames_bar.close()
        try:
            client.unsubscribe_topic(PROGRESS_TOPIC)
        except Exception:
            pass
        client.close()
        if cluster is not None:
            cluster.close()
