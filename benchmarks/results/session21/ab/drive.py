"""One run_clip of project_video_short.mp4 (200 frames), frames/s; ab.sh runs it from two
trees taking turns (the session's first commit, 17b85b4, against its last)."""

import sys
import tempfile
import time
from pathlib import Path

from clearlane.runner import RunOptions, run_clip

clip = Path("/work/shared/data/udacity/clips/project_video_short.mp4")
rows = {
    "video": RunOptions(camera="udacity", derain="none", compare=False, report=False),
    "fast": RunOptions(camera="udacity", derain="rrbc_fast"),
    "dry": RunOptions(camera="udacity"),
}
o = rows[sys.argv[1]]
with tempfile.TemporaryDirectory() as d:
    t0 = time.perf_counter()
    run_clip(clip, Path(d) / "o", o)
    print(200 / (time.perf_counter() - t0))
