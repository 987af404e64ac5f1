"""Per-stage wall-clock timing that costs ~1 µs a stage, cheap enough for every frame."""

from __future__ import annotations

import time
from contextlib import contextmanager


class StageTimer:
    """Accumulates milliseconds per named stage for one frame.

    >>> t = StageTimer()
    >>> with t("warp"):
    ...     pass
    >>> sorted(t.ms)
    ['warp']
    """

    __slots__ = ("ms",)

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def __call__(self, stage: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.ms[stage] = self.ms.get(stage, 0.0) + (time.perf_counter() - start) * 1e3
