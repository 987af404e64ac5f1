"""One thread budget for the libraries a run drives: OpenCV, onnxruntime, the decoder and
the x264 encoder.

Each of them sizes its own pool to the machine by default. That is right for one run, and
wrong for several side by side: two ``batch`` workers on two cores, each with OpenCV, the
decoder, x264 and onnxruntime all taking both cores, spend their time switching.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import TypeVar

_LIMIT: int | None = None
_T = TypeVar("_T")
_R = TypeVar("_R")


def set_threads(n: int | None) -> None:
    """Cap each library at ``n`` threads from now on (None: each library's own default).

    OpenCV takes it at once; onnxruntime sessions, decoders and encoders made after the
    call take it when they are created.

    Raises:
        ValueError: ``n`` is not None or a positive whole number.
    """
    global _LIMIT
    if n is not None and (not isinstance(n, int) or isinstance(n, bool) or n < 1):
        raise ValueError(f"threads must be a positive whole number or None, not {n!r}")
    import cv2

    _LIMIT = n
    cv2.setNumThreads(n if n is not None else -1)  # -1: OpenCV's default again


def thread_limit() -> int | None:
    """The cap :func:`set_threads` set, or None."""
    return _LIMIT


def codec_threads() -> int | None:
    """Threads for one video decoder or encoder: the :func:`set_threads` cap; else one on
    a machine of two cores or fewer, where a run's decoder, detector and encoder already
    run side by side on threads of their own and a codec's own frame threads only add
    their hand-overs (single-threaded codecs took ``detect`` with video from 89 to 102
    frames/s there, docs/benchmarks.md, session 21); else None, the codec's own choice."""
    if _LIMIT is not None:
        return _LIMIT
    return 1 if usable_cores() <= 2 else None


def usable_cores() -> int:
    """The cores this process may run on (a taskset or container limit), not the machine's."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def thread_map(fn: Callable[[_T], _R], items: Iterable[_T]) -> list[_R]:
    """``[fn(x) for x in items]``, in order, on up to :func:`thread_limit` threads (all
    cores when unset): for work per frame that spends its time inside OpenCV and NumPy,
    which release the GIL. Plain calls on one thread, or for one item."""
    items = list(items)
    workers = min(thread_limit() or usable_cores(), len(items))
    if workers <= 1:
        return [fn(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(workers, thread_name_prefix="clearlane-map") as pool:
        return list(pool.map(fn, items))
