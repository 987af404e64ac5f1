"""What every benchmark script shares: its arguments."""

from __future__ import annotations

import argparse
from pathlib import Path

HERE = Path(__file__).resolve().parent


def parse_args(doc: str, *, repeats: int) -> argparse.Namespace:
    """``--data`` (the shared data set), ``--repeats`` and ``--out`` (results folder)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument(
        "--data",
        type=Path,
        default=HERE.parents[1] / "shared" / "data",
        help="the shared data folder (default ../shared/data)",
    )
    ap.add_argument("--repeats", type=int, default=repeats, help="timing repeats (median)")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="results folder")
    return ap.parse_args()
