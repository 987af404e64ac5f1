"""`clearlane synth`: rain over an image, a folder or a video, with a record of the parameters."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..io.sources import count_frames, is_video, open_frames, video_fps
from ..io.writers import VideoWriter, write_image
from .model import RainVideo, synthesize
from .model import preset as rain_preset


def synthesize_path(
    input: str | Path,
    output: str | Path,
    *,
    preset: str = "moderate",
    seed: int = 0,
    overrides: dict | None = None,
    save_layers: bool = False,
    progress: Callable | None = None,
) -> dict:
    """Write rainy versions of every frame under ``output`` and ``rain_params.json``.

    Images keep their names (PNG, lossless); a video becomes ``rainy.mp4`` (H.264). Image
    ``k`` of a folder uses seed ``seed + k``; a video uses one :class:`RainVideo` (steady
    wind, fresh streaks each frame).

    Raises:
        ClearlaneError: unreadable input, bad parameters, or an output inside the input.
    """
    params = rain_preset(preset, **(overrides or {}))
    src, out = Path(input), Path(output)
    frames = open_frames(src, out)
    out.mkdir(parents=True, exist_ok=True)
    bar = progress(count_frames(src), src.name) if progress else None
    record = {
        "input": str(src),
        "preset": preset,
        "seed": seed,
        "params": params.to_dict(),
        "frames": [],
    }
    n = 0

    if is_video(src):
        rain = RainVideo(params, seed=seed)
        with VideoWriter(out / "rainy.mp4", fps=video_fps(src)) as vid:
            for frame in frames:
                s = rain(frame.image)
                vid.write(s.rainy)
                record["frames"].append(
                    {"index": frame.index, "angle_deg": round(s.params.angle_deg, 3)}
                )
                n += 1
                if bar is not None:
                    bar.update(1)
    else:
        for k, frame in enumerate(frames):
            s = synthesize(frame.image, params, seed=seed + k)
            write_image(out / f"{frame.name}.png", s.rainy)
            if save_layers:
                write_image(out / f"{frame.name}_clean.png", s.clean)
                layer = np.clip(np.abs(s.rain) * 255 * 2, 0, 255).astype(np.uint8)
                write_image(out / f"{frame.name}_rain.png", layer)
            record["frames"].append({"name": frame.name, "seed": seed + k})
            n += 1
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    (out / "rain_params.json").write_text(json.dumps(record, indent=2))
    return {"frames": n, "params": params}
