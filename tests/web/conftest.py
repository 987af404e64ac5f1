"""Runs to serve: a video run with deraining (side-by-side panels, the bundled 60-frame
clip) and an image-folder run,
made by the real pipeline from the bundled samples; and a short clip to upload."""

from __future__ import annotations

from pathlib import Path

import pytest

import clearlane as cl
from clearlane.io.writers import VideoWriter
from clearlane.runner import RunOptions, run_clip


@pytest.fixture(scope="session")
def upload_clip(tmp_path_factory) -> Path:
    """A 12-frame mp4 of the bundled drive."""
    path = tmp_path_factory.mktemp("upload") / "short.mp4"
    with VideoWriter(path, fps=25) as w:
        for f in cl.iter_frames(cl.sample("udacity_clip.mp4")):
            if f.index >= 12:
                break
            w.write(f.image)
    return path


@pytest.fixture(scope="session")
def runs_root(tmp_path_factory, upload_clip) -> Path:
    root = tmp_path_factory.mktemp("runs")
    # derain every frame: the video is input | derained | lanes
    run_clip(
        cl.sample("udacity_clip.mp4"),
        root / "drive",
        RunOptions(derain="rrbc_fast", camera="udacity"),
    )
    run_clip(
        cl.sample("frames"),
        root / "photos",
        RunOptions(derain="none", camera="udacity", compare=False),
    )
    return root
