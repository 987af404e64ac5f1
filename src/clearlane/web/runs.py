"""The runs a folder holds, read for the web viewer: what ``run``, ``detect`` and ``batch``
wrote, their per-frame records, timelines thinned for drawing, and safe file paths.

Nothing here needs the web framework; :mod:`clearlane.web.app` serves it.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.records import parse_record, read_scalars

#: The series a run page draws against the frame index.
TIMELINE_KEYS = ("offset_m", "curvature_m", "width_m", "confidence", "rain_score")
_SKIP_DIRS = {"report", ".git", "__pycache__", "node_modules"}


@dataclass(frozen=True)
class RunInfo:
    """One run found under the served folder.

    Attributes:
        id: its folder relative to the served root, with ``/`` (the id in URLs).
        folder: the folder.
        kind: ``video`` (an annotated video), ``images`` (one picture per input image),
            ``frames`` (JSON lines only) or ``batch`` (a fleet: ``fleet_summary.json``).
        summary: its ``summary.json`` (``fleet_summary.json`` for a batch).
    """

    id: str
    folder: Path
    kind: str
    summary: dict

    def headline(self) -> dict:
        """The figures the index shows."""
        s = self.summary
        if self.kind == "batch":
            return {
                "clips": s.get("clips"),
                "failed": s.get("failed"),
                "frames": s.get("frames"),
                "found_rate": s.get("found_rate"),
            }
        return {
            "input": Path(str(s.get("input", ""))).name,
            "frames": s.get("frames"),
            "found_rate": s.get("found_rate"),
            "fps": s.get("fps_wall"),
            "derain": s.get("derain"),
            "derain_ran_frames": s.get("derain_ran_frames"),
            "warnings": len(s.get("warnings") or []),
        }


def _read_json(path: Path) -> dict | None:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return d if isinstance(d, dict) else None


def run_at(root: Path, folder: Path, *, unreadable: list[Path] | None = None) -> RunInfo | None:
    """The run in ``folder`` (inside ``root``), or None if it holds none. ``unreadable``:
    where given, a summary file that is there but not a run's (cut short, edited) is
    added to it."""
    rel = folder.resolve().relative_to(root.resolve()).as_posix()
    rid = "" if rel == "." else rel
    fleet = _read_json(folder / "fleet_summary.json")
    if fleet is not None and isinstance(fleet.get("per_clip"), list):
        return RunInfo(rid, folder, "batch", fleet)
    s = _read_json(folder / "summary.json")
    if s is None or not isinstance(s.get("outputs"), dict):
        if unreadable is not None:
            unreadable.extend(
                f for f in (folder / "fleet_summary.json", folder / "summary.json") if f.is_file()
            )
        return None
    outputs = s["outputs"]
    kind = "video" if "video" in outputs else "images" if "images" in outputs else "frames"
    return RunInfo(rid, folder, kind, s)


def find_runs(
    root: str | Path,
    *,
    max_depth: int = 4,
    unreadable: list[Path] | None = None,
    hidden: list[Path] | None = None,
) -> list[RunInfo]:
    """Every run under ``root`` (``root`` itself included), newest first. Symlinked
    folders are not followed: what is served stays inside ``root``. ``unreadable``: as
    :func:`run_at`, for every folder looked in. ``hidden``: where given, the folders not
    looked in because their names hold ``~`` (which joins a run's folders in its URL id,
    see ``web.app.to_id``) are appended to it."""
    root = Path(root)
    found: list[RunInfo] = []

    def walk(folder: Path, depth: int) -> None:
        info = run_at(root, folder, unreadable=unreadable)
        if info is not None:
            found.append(info)
        if depth >= max_depth:
            return
        try:
            subs = sorted(p for p in folder.iterdir() if p.is_dir() and not p.is_symlink())
        except OSError:
            return
        for sub in subs:
            if sub.name in _SKIP_DIRS or sub.name.startswith("."):
                continue
            if "~" in sub.name:
                if hidden is not None:
                    hidden.append(sub)
                continue
            walk(sub, depth + 1)

    walk(root, 0)

    def mtime(r: RunInfo) -> float:
        name = "fleet_summary.json" if r.kind == "batch" else "summary.json"
        try:
            return (r.folder / name).stat().st_mtime
        except OSError:
            return 0.0

    return sorted(found, key=mtime, reverse=True)


def safe_path(root: str | Path, rel: str, *, folder: bool = False) -> Path | None:
    """``root/rel`` if it is a file (a folder, with ``folder``) inside ``root`` once every
    link is resolved, else None. ``rel`` "" is ``root`` itself (folders only).

    Refuses ``..`` and empty parts, absolute paths, backslashes and NUL before resolving;
    then refuses anything whose real path leaves ``root`` (a symlink out)."""
    base = Path(root).resolve()
    if rel == "" and folder:
        return base
    if not rel or "\0" in rel or "\\" in rel or rel.startswith("/") or ":" in rel[:3]:
        return None
    if any(p in ("..", ".", "") for p in rel.split("/")):
        return None
    try:
        p = (base / rel).resolve(strict=True)
    except (OSError, RuntimeError):
        return None
    if not p.is_relative_to(base) or not (p.is_dir() if folder else p.is_file()):
        return None
    return p


class FrameIndex:
    """A run's ``lanes.jsonl`` read for the viewer, kept while the file is unchanged (size
    and modification time): the scalar fields of every frame (what timelines need), the
    byte offset of every line (one frame's full record is one seek away), and, only when
    asked for, every full record.

    Full records are mostly polylines: parsing 15,000 of them (a 10-minute run, 35 MB) took
    2.2 s, the scalars alone a fraction of that, so a page shows without waiting for them.
    """

    def __init__(self) -> None:
        self._light: dict[Path, tuple[tuple, list[dict], list[int]]] = {}
        self._full: dict[Path, tuple[tuple, list[dict]]] = {}
        self._reading: dict[Path, threading.Lock] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _stamp(jsonl: Path) -> tuple:
        st = jsonl.stat()
        return (st.st_size, st.st_mtime_ns)

    def light(self, jsonl: Path) -> tuple[list[dict], list[int]]:
        """(scalar fields of each frame, byte offset of each frame's line). Requests for a
        file being read wait for that one read."""
        with self._lock:
            file_lock = self._reading.setdefault(jsonl, threading.Lock())
        with file_lock:
            return self._light_read(jsonl)

    def _light_read(self, jsonl: Path) -> tuple[list[dict], list[int]]:
        stamp = self._stamp(jsonl)
        with self._lock:
            hit = self._light.get(jsonl)
            if hit is not None and hit[0] == stamp:
                return hit[1], hit[2]
        recs, offsets = read_scalars(jsonl)
        with self._lock:
            if len(self._light) > 64:
                self._light.clear()
            self._light[jsonl] = (stamp, recs, offsets)
        return recs, offsets

    def record(self, jsonl: Path, n: int) -> dict | None:
        """Frame ``n``'s full record (None if there is no such frame)."""
        _recs, offsets = self.light(jsonl)
        if not 0 <= n < len(offsets):
            return None
        with open(jsonl, "rb") as fh:
            fh.seek(offsets[n])
            r = parse_record(fh.readline())
        return r

    def records(self, jsonl: Path) -> list[dict]:
        """Every full record."""
        stamp = self._stamp(jsonl)
        with self._lock:
            hit = self._full.get(jsonl)
            if hit is not None and hit[0] == stamp:
                return hit[1]
        with open(jsonl, "rb") as fh:
            out = [r for r in (parse_record(line) for line in fh) if r is not None]
        with self._lock:
            if len(self._full) > 8:
                self._full.clear()
            self._full[jsonl] = (stamp, out)
        return out


def jsonl_of(run: RunInfo) -> Path | None:
    p = run.summary.get("outputs", {}).get("jsonl")
    if not isinstance(p, str):
        return None
    # the path the run wrote may be absolute or relative to where it ran: try both, and
    # the usual name in the run's folder (the folder may have moved since)
    for cand in (Path(p), run.folder / Path(p).name, run.folder / "lanes.jsonl"):
        if cand.is_file() and cand.resolve().is_relative_to(run.folder.resolve()):
            return cand
    return None


def timeline(records: list[dict], *, points: int = 1500) -> dict:
    """Columns for drawing: ``frame`` and :data:`TIMELINE_KEYS` (None where missing) at no
    more than ``points`` frames (evenly strided), plus every lost and coasting stretch at
    full resolution, so thinning never hides one.

    Returns:
        ``{"frames": n, "frame": [...], "<key>": [...], "derained": [...],
        "lost": [[first, last], ...], "coasting": [[first, last], ...], "cuts": [frame,
        ...]}`` (``cuts``: the frames that start a new scene, every one).
    """
    n = len(records)
    idx = np.unique(np.linspace(0, n - 1, min(points, n)).round().astype(int)) if n else []
    cols: dict = {"frames": n, "frame": [records[i].get("frame", i) for i in idx]}
    for k in TIMELINE_KEYS:
        cols[k] = [_finite(records[i].get(k)) for i in idx]
    cols["derained"] = [bool(records[i].get("derained")) for i in idx]
    cols["derain_ran"] = [bool(records[i].get("derain_ran")) for i in idx]
    cols["lost"] = stretches(records, lambda r: not r.get("found"))
    cols["coasting"] = stretches(records, lambda r: r.get("origin") == "predicted")
    cols["cuts"] = [r.get("frame", i) for i, r in enumerate(records) if r.get("scene_cut")]
    return cols


def _finite(v):
    return v if isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) else None


def stretches(records: list[dict], test) -> list[list[int]]:
    """``[first, last]`` frame ranges where ``test(record)`` holds."""
    out: list[list[int]] = []
    for i, r in enumerate(records):
        f = r.get("frame", i)
        if test(r):
            if out and out[-1][1] == f - 1:
                out[-1][1] = f
            else:
                out.append([f, f])
    return out
