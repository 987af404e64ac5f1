"""Running the lane pipeline over an input path and writing every output a user opens."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from .errors import ClearlaneError
from .io.sources import count_frames, is_video, open_frames, video_fps
from .io.writers import JsonlWriter, VideoWriter, write_image
from .pipeline import LanePipeline
from .viz.annotate import annotate, debug_mosaic


def detect_to_outputs(
    input: str | Path,
    output: str | Path | None = None,
    *,
    method: str = "progressive",
    camera: str = "udacity",
    track: bool = True,
    jsonl: str | Path | None = None,
    debug: bool = False,
    video: bool = True,
    progress: Callable | None = None,
) -> dict:
    """Detect lanes in an image, folder or video and write the outputs.

    Outputs in ``output`` (default ``./clearlane-out/<input name>``): ``annotated.mp4`` for a
    video or ``<name>_lanes.jpg`` per image, ``lanes.jsonl`` (one record per frame) and
    ``summary.json``. Files are written under a temporary name and renamed when complete;
    Ctrl-C finalises what was written so far (valid JSON lines, a playable video).

    Returns:
        The summary: frames, lanes found, frames/s, mean ms per stage, output paths.
    """
    src = Path(input)
    if not src.exists():
        raise ClearlaneError(f"{src}: no such file or folder")
    out = Path(output) if output is not None else Path("clearlane-out") / src.stem
    if out.exists() and not out.is_dir():
        raise ClearlaneError(f"{out}: exists and is not a folder; -o names an output folder")
    pipe = LanePipeline(camera, method=method, track=track)
    frames = open_frames(src, out)
    out.mkdir(parents=True, exist_ok=True)
    jsonl_path = Path(jsonl) if jsonl else out / "lanes.jsonl"
    writer = JsonlWriter(jsonl_path)
    vid = None
    if is_video(src) and video:
        vid = VideoWriter(out / "annotated.mp4", fps=video_fps(src))
    bar = progress(count_frames(src), src.name) if progress else None
    n = found = 0
    stage: dict[str, float] = {}
    proc_s = 0.0
    t_wall = time.perf_counter()
    outputs: dict[str, str] = {}
    complete = False

    try:
        for frame in frames:
            t0 = time.perf_counter()
            lanes = pipe.process(frame.image, frame.index, source=f"{src}: {frame.name}")
            proc_s += time.perf_counter() - t0
            n += 1
            found += lanes.found
            for k, v in lanes.timings_ms.items():
                stage[k] = stage.get(k, 0.0) + v
            rec = lanes.to_record()
            rec["name"] = frame.name
            writer.write(rec)
            if vid is not None or not is_video(src):
                img = annotate(frame.image, lanes)
                if debug:
                    det = pipe.detector_for((frame.image.shape[1], frame.image.shape[0]))
                    if hasattr(det, "binary"):
                        img = debug_mosaic(
                            img, det.warp(frame.image), det.binary(frame.image), lanes
                        )
                if vid is not None:
                    vid.write(img)
                else:
                    p = write_image(out / f"{frame.name}_lanes.jpg", img)
                    outputs.setdefault("images", str(p.parent))
            if bar is not None:
                bar.update(1)
        complete = True
    except KeyboardInterrupt:
        complete = True  # keep what was done: valid up to the last frame written
        raise
    finally:
        if bar is not None:
            bar.close()
        writer.close(complete=complete)
        if vid is not None:
            vid.close(complete=complete)
    wall = time.perf_counter() - t_wall
    outputs["jsonl"] = str(jsonl_path)
    if vid is not None:
        outputs["video"] = str(vid.path)
    summary = {
        "input": str(src),
        "method": method,
        "camera": pipe.camera.name,
        "tracking": track,
        "frames": n,
        "found": found,
        "found_rate": found / n if n else 0.0,
        "fps_processing": n / proc_s if proc_s else 0.0,
        "fps_wall": n / wall if wall else 0.0,
        "stage_ms": {k: v / n for k, v in stage.items()},
        "outputs": outputs,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    outputs["summary"] = str(out / "summary.json")
    return summary
