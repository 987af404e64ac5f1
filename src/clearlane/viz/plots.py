"""Plots as PNG files (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def bar_plot(
    path: str | Path,
    names: Sequence[str],
    values: Sequence[float],
    *,
    ylabel: str,
    title: str,
) -> Path:
    """A per-item bar chart with the mean drawn across, saved as PNG. Values that are not
    finite (an image scored against itself has an infinite PSNR) get no bar and stay out
    of the mean."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.12 * len(values) + 3), 3.6), dpi=120)
    finite = [v for v in values if math.isfinite(v)]
    ax.bar(range(len(values)), [v if math.isfinite(v) else 0.0 for v in values], color="#3b7dd8")
    if finite:
        m = sum(finite) / len(finite)
        ax.axhline(m, color="#d84b3b", lw=1.5, label=f"mean {m:.2f}")
        ax.legend(loc="lower right")
    # an item with no bar is marked, so that a missing bar does not read as a zero; with
    # no finite value at all the axes would be empty, so the plot says why
    for i, v in enumerate(values):
        if not math.isfinite(v):
            ax.text(
                i,
                0.0,  # at the zero line, whatever the values' sign
                "inf" if v == math.inf else "-inf" if v == -math.inf else "n/a",
                ha="center",
                va="bottom",
                rotation=90,
                fontsize=7,
                color="#555555",
            )
    if not finite:
        ax.set_ylim(0, 1)
        why = (
            "no images"
            if not values
            else "every value infinite (for PSNR: each image identical to its reference)"
            if all(v == math.inf for v in values)
            else "no finite value"
        )
        ax.text(0.5, 0.5, why, transform=ax.transAxes, ha="center", va="center", fontsize=10)
    step = max(1, len(names) // 25)
    ax.set_xticks(
        range(0, len(names), step),
        [names[i] for i in range(0, len(names), step)],
        rotation=90,
        fontsize=7,
    )
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
