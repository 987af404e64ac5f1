"""`clearlane synth`: rain over an image, a folder or a video, with a record of the parameters."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import ClearlaneError
from ..io.sources import (
    IMAGE_SUFFIXES,
    Frame,
    count_frames,
    is_video,
    natural_key,
    open_frames,
    read_image,
    readable_images,
    video_fps,
    visible_files,
)
from ..io.writers import VideoWriter, check_not_input, check_writable, write_image, write_text
from .looks import LookMix, apply_looks, look_preset, look_to_dict
from .model import RainVideo, synthesize


def synthesize_path(
    input: str | Path,
    output: str | Path,
    *,
    preset: str = "moderate",
    look: str = "streaks",
    seed: int = 0,
    overrides: dict | None = None,
    save_layers: bool = False,
    recursive: bool = False,
    progress: Callable | None = None,
) -> dict:
    """Write rainy versions of every frame under ``output`` and ``rain_params.json``.

    Images keep their names (PNG, lossless); a video becomes ``rainy.mp4`` (H.264). Image
    ``k`` of a folder uses seed ``seed + k``; a video uses one :class:`RainVideo` (steady
    wind, fresh streaks each frame). ``recursive``: every image in the folder's tree, written
    to the same relative path and format under ``output`` (JPEG at OpenCV's quality 95),
    so the label file of a TuSimple or CULane tree scores the rainy copy with ``--root``.
    A folder's unreadable images are skipped, named in the result's ``unreadable`` and in
    ``rain_params.json``.

    Raises:
        ClearlaneError: unreadable input, bad parameters, or an output inside the input.
    """
    if look == "mix":
        if overrides:
            raise ClearlaneError("the mix draws its own parameters: drop the overrides")
        params = None
    else:
        params = look_preset(look, preset, **(overrides or {}))
    src, out = Path(input), Path(output)
    check_writable(out, folder=True)
    skipped: list[str] | None = [] if src.is_dir() else None
    if recursive:
        files = tree_images(src, out)
        readable = readable_images([src / f for f in files], read_image, skipped)
        frames = (
            Frame(k, image, f.relative_to(src).as_posix())
            for k, (f, _, image) in enumerate(readable)
        )
        total = len(files)
    else:
        frames = open_frames(src, out, unreadable=skipped)
        total = count_frames(src)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    bar = progress(total, src.name) if progress else None
    record = {
        "input": str(src),
        "look": look,
        "preset": preset if look != "mix" else None,
        "seed": seed,
        "params": look_to_dict(params) if params is not None else None,
        "frames": [],
    }
    n = 0

    check_not_input(out / "rainy.mp4", src)
    try:
        if is_video(src) and look != "streaks":
            rng = np.random.default_rng(seed)
            chosen = LookMix().draw(rng) if params is None else [params]
            record["looks"] = [look_to_dict(lk) for lk in chosen]
            with VideoWriter(out / "rainy.mp4", fps=video_fps(src)) as vid:
                for frame in frames:
                    f = frame.image.astype(np.float32) * np.float32(1 / 255)
                    rainy, _ = apply_looks(f, chosen, rng)
                    vid.write(np.round(rainy * 255).astype(np.uint8), stamp_ns=frame.stamp_ns)
                    record["frames"].append({"index": frame.index})
                    n += 1
                    if bar is not None:
                        bar.update(1)
        elif is_video(src):
            rain = RainVideo(params, seed=seed)
            with VideoWriter(out / "rainy.mp4", fps=video_fps(src)) as vid:
                for frame in frames:
                    s = rain(frame.image)
                    vid.write(s.rainy, stamp_ns=frame.stamp_ns)
                    record["frames"].append(
                        {"index": frame.index, "angle_deg": round(s.params.angle_deg, 3)}
                    )
                    n += 1
                    if bar is not None:
                        bar.update(1)
        else:
            for k, frame in enumerate(frames):
                # a tree keeps each file's relative path and format; a folder writes PNG
                name = Path(frame.name).with_suffix("") if recursive else Path(frame.name)
                ext = Path(frame.name).suffix if recursive else ".png"
                check_not_input(out / f"{name}{ext}", src)
                s = synthesize(frame.image, params, look=look, seed=seed + k)
                write_image(out / f"{name}{ext}", s.rainy)
                if save_layers:
                    write_image(out / f"{name}_clean{ext}", s.clean)
                    layer = np.clip(np.abs(s.rain) * 255 * 2, 0, 255).astype(np.uint8)
                    # in a tree, a.jpg's and a.png's layers keep apart by their formats
                    write_image(out / f"{name}_rain{ext if recursive else '.png'}", layer)
                entry = {"name": frame.name, "seed": seed + k}
                if look == "mix":
                    entry["looks"] = [look_to_dict(lk) for lk in s.params]
                record["frames"].append(entry)
                n += 1
                if bar is not None:
                    bar.update(1)
    except KeyboardInterrupt:
        # the video keeps the frames written; the record says how many
        record["interrupted_after_frames"] = n
        write_text(
            out / "rain_params.json", json.dumps({**record, "unreadable": skipped}, indent=2)
        )
        raise
    finally:
        if bar is not None:
            bar.close()
    if recursive and n == 0 and skipped:
        if made and not any(out.iterdir()):
            out.rmdir()  # a refused run leaves nothing behind
        raise ClearlaneError(f"{src}: none of its images is readable ({skipped[0]})")
    record["unreadable"] = skipped
    write_text(out / "rain_params.json", json.dumps(record, indent=2))
    return {"frames": n, "params": params, "unreadable": skipped or []}


def tree_images(folder: Path, output: Path) -> list[Path]:
    """Every image under ``folder`` (hidden files and folders left out), as paths relative
    to it in natural order.

    Raises:
        ClearlaneError: not a folder, no image in it, or ``output`` inside it (the rainy
            copies would be read as inputs the next time).
    """
    if not folder.is_dir():
        raise ClearlaneError(f"{folder}: --recursive needs a folder")
    if output.resolve().is_relative_to(folder.resolve()):
        raise ClearlaneError(f"{output}: is inside the input tree {folder}; write it elsewhere")
    files = sorted(
        (
            f.relative_to(folder)
            for f in visible_files(folder)
            if f.suffix.lower() in IMAGE_SUFFIXES
        ),
        key=lambda f: [natural_key(part) for part in f.parts],
    )
    if not files:
        raise ClearlaneError(f"{folder}: no images in it or under it ({', '.join(IMAGE_SUFFIXES)})")
    return files
