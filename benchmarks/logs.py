"""Reading robot logs against reading the same frames from mp4 (issue 17).

    python benchmarks/logs.py [--data ../shared/data] [--repeats 5]

The 200 frames of udacity/clips/project_video_short.mp4 (1280x720) are written as JPEG
``sensor_msgs/CompressedImage`` (quality 90) into a ROS 2 bag with mcap storage, one with
sqlite3 storage, a bare .mcap and a ROS 1 bag. Each source is read to the end with
``iter_frames`` (decoded BGR frames, as the pipeline gets them), alternating, ``--repeats``
times; the mp4 is the original H.264 file. Goal: a log costs at most 10 % over the mp4.
Writes results/logs.json.
"""

from __future__ import annotations

import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from clearlane.io.sources import iter_frames
from common import HERE, parse_args, short_clip

sys.path.insert(0, str(HERE.parent / "tests"))
from logs import write_log  # the tests' log writer (rosbags)


def main() -> None:
    args = parse_args(__doc__, repeats=5)
    clip = short_clip(args)
    frames = [f.image for f in iter_frames(clip)]
    tmp = Path(tempfile.mkdtemp(prefix="clearlane-logs-bench-"))
    try:
        sources = {"mp4": clip}
        sources["ros2_mcap"] = write_log(tmp / "mcap", frames, fmt="mcap")
        sources["ros2_sqlite3"] = write_log(tmp / "sqlite", frames, fmt="sqlite3")
        sources["ros1_bag"] = write_log(tmp / "drive.bag", frames, fmt="ros1")
        bare = tmp / "drive.mcap"
        shutil.copy(next(sources["ros2_mcap"].glob("*.mcap")), bare)
        sources["bare_mcap"] = bare
        times: dict[str, list[float]] = {k: [] for k in sources}
        for _ in range(args.repeats):
            for name, src in sources.items():
                t0 = time.perf_counter()
                n = sum(1 for _ in iter_frames(src))
                times[name].append(time.perf_counter() - t0)
                assert n == len(frames), (name, n)
        med = {k: statistics.median(v) for k, v in times.items()}
        res = {
            "frames": len(frames),
            "size": f"{frames[0].shape[1]}x{frames[0].shape[0]}",
            "fps": {k: round(len(frames) / v, 1) for k, v in med.items()},
            "over_mp4": {k: round(v / med["mp4"] - 1, 3) for k, v in med.items() if k != "mp4"},
            "seconds_runs": {k: [round(x, 3) for x in v] for k, v in times.items()},
            "goal_over_mp4": "<= 0.10",
        }
        print(json.dumps(res, indent=2))
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "logs.json").write_text(json.dumps(res, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
