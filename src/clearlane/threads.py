"""One thread budget for the libraries a run drives: OpenCV, onnxruntime, the decoder and
the x264 encoder.

Each of them sizes its own pool to the machine by default. That is right for one run, and
wrong for several side by side: two ``batch`` workers on two cores, each with OpenCV, the
decoder, x264 and onnxruntime all taking both cores, spend their time switching.
"""

from __future__ import annotations

_LIMIT: int | None = None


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
