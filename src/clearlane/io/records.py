"""Reading clearlane's own ``lanes.jsonl`` fast: the scalar fields of every frame without
parsing its polylines, for the viewer's timelines and the fleet table of ``batch``."""

from __future__ import annotations

import json
from pathlib import Path


def parse_record(raw: bytes) -> dict | None:
    try:
        r = json.loads(raw)
    except (ValueError, RecursionError):
        return None  # a torn last line of a run still writing
    return r if isinstance(r, dict) else None


def _split(raw: bytes) -> tuple[bytes, bytes] | None:
    """The head (``frame`` .. ``width_m``) and tail (``timings_ms`` .. the end) of one
    clearlane record as JSON objects, or None for another shape: :meth:`Lanes.to_record`
    puts the scalars there and the polylines between."""
    cut, tail = raw.find(b'"left":'), raw.find(b'"timings_ms":')
    if not 0 < cut < tail:
        return None
    return raw[:cut].rstrip().rstrip(b",") + b"}", b"{" + raw[tail:].rstrip()


def read_scalars(jsonl: Path) -> tuple[list[dict], list[int]]:
    """(scalar fields of each record, byte offset of its line). The heads and tails of
    all lines are parsed as two JSON arrays, in one call each (per line calls cost twice
    as much on 15,000 lines); a line of another shape, or a batch that does not parse (a
    torn last line), falls back to line by line."""
    heads, tails, offsets, pos = [], [], [], 0
    odd: dict[int, bytes] = {}
    with open(jsonl, "rb") as fh:
        for raw in fh:
            if raw.strip():
                parts = _split(raw)
                if parts is None:
                    odd[len(offsets)] = raw
                    parts = (b"{}", b"{}")
                heads.append(parts[0])
                tails.append(parts[1])
                offsets.append(pos)
            pos += len(raw)
    try:
        head_list = json.loads(b"[" + b",".join(heads) + b"]")
        tail_list = json.loads(b"[" + b",".join(tails) + b"]")
    except (ValueError, RecursionError):
        head_list = tail_list = None
    recs, kept = [], []
    for i, off in enumerate(offsets):
        if head_list is not None and i not in odd:
            r = {**head_list[i], **tail_list[i]}
        else:
            full = parse_record(odd.get(i) or _line_at(jsonl, off))
            if full is None:
                continue
            r = {
                k: v for k, v in full.items() if not isinstance(v, list | dict) or k == "timings_ms"
            }
        recs.append(r)
        kept.append(off)
    return recs, kept


def _scalar(key: str, value) -> bool:
    return not isinstance(value, list | dict) or key == "timings_ms"


def _line_at(path: Path, offset: int) -> bytes:
    with open(path, "rb") as fh:
        fh.seek(offset)
        return fh.readline()
