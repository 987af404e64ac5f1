"""`clearlane derain`: the network over an image, a folder of images or a video, to files."""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..camera.calibration import IMAGE_SUFFIXES
from ..errors import ClearlaneError
from ..io.sources import (
    StampSpan,
    count_frames,
    cut_short,
    damage_note,
    frames_held,
    is_video,
    open_frames,
    read_raw,
    readable_images,
    unreadable_note,
    video_fps,
)
from ..io.writers import VideoWriter, check_not_input, check_writable, write_image, write_text
from .infer import (
    DERAIN_HEAVY_RAIN_LEVELS,
    QUALITY_MODEL,
    TRAINED_MAX_SIDE_PX,
    Derainer,
    auto_scale,
)
from .veil import veil_after_rain


def derain_path(
    input: str | Path,
    output: str | Path,
    *,
    model: str | Path | Derainer = QUALITY_MODEL,
    tile_px: int = 1280,
    device: str = "auto",
    heavy_pass: bool = True,
    flip_average: bool = True,
    scale: float | str = "auto",
    progress: Callable | None = None,
    max_frames: int | None = None,
    veil: bool = True,
) -> dict:
    """Derain every frame of ``input`` into ``output``.

    A video becomes ``derained.mp4`` (H.264), or the ``.mp4`` file ``output`` names;
    images keep their stems as PNG (lossless,
    16-bit capable; ``<stem>_<ext>`` where two share a stem), read raw so that grey, alpha
    and 16-bit inputs keep their format. One image with an ``output`` that names an image
    file is written there, in that file's format. A folder's unreadable images are
    skipped and named in the note.
    Files are written under temporary names; a failed run leaves no complete-looking one.

    Args:
        model: a bundled model name, a ``.onnx`` file, or a loaded :class:`Derainer`.
        tile_px: images larger than this run tile by tile (memory bounded by the tile).
        device: where the network runs (see :func:`clearlane.device.providers`).
        heavy_pass: in heavy rain, remove the half-size pass's rain layer first (see
            :meth:`Derainer.derain_float`; costs 1.25 passes). Ignored for a loaded
            :class:`Derainer`, which keeps its own setting.
        flip_average: average each pass with the mirrored image's (see
            :class:`Derainer`; twice the time). Ignored for a loaded
            :class:`Derainer`, as ``heavy_pass``.
        scale: the network runs on each image shrunk by this, its rain layer enlarged
            back (:meth:`Derainer.__call__`); ``auto``: images over
            :data:`~clearlane.derain.infer.TRAINED_MAX_SIDE_PX` on their long side are
            shrunk to it (:func:`~clearlane.derain.infer.auto_scale`), smaller ones run at
            their size. Rain is drawn to the frame's scale in training, so a 4K frame's
            streaks are three times larger in pixels than any the network saw: on our own
            held-out frames enlarged to 3840 px with our texture rain, 18.9 -> 25.8 dB
            (moderate) and 10.8 -> 20.4 (heavy), dry frames 40.7 -> 42.1, the chapter's
            heavy streaks 17.7 -> 16.7, in a seventh of the time
            (``benchmarks/derain_large.py``, docs/benchmarks.md, session 27).
        progress: ``progress(total, label)`` returning a bar with ``update`` and ``close``.
        max_frames: a video's first this many frames, a folder's first this many images
            (None: all); a longer input is not "truncated" for it.
        veil: then take out the veil of dense rain the network leaves (Eq. 7's light
            term, :func:`~clearlane.derain.veil.veil_after_rain`), where the network found
            rain and the frame shows more of a veil than any dry photograph of ours did.
            On our own frames: the chapter's heavy streaks 25.10 -> 25.67 dB; fog without
            rain, dry frames (the bright P1 photographs too), texture rain, drops and
            spray unchanged (``benchmarks/veil.py``).

    An output folder also gets ``derain_params.json``: the clearlane version, the model,
    its weights' SHA-256, the settings, the frames and the seconds they took, the note.

    Returns:
        ``{"frames": n, "model": model file name, "device": "cpu" or "cuda", "output":
        folder or file}``, with ``"images": True`` for images and a ``"note"`` when there
        is something to say.

    Raises:
        ClearlaneError: unreadable input, an output that would overwrite an input, or a
        write that failed.
    """
    from ..runner import check_max_frames

    check_max_frames(max_frames)
    src, out = Path(input), Path(output)
    if scale != "auto" and not (isinstance(scale, int | float) and 0.05 <= scale <= 1.0):
        raise ClearlaneError(f"--scale {scale}: use auto or a value in 0.05..1")
    # a video into a .mp4 named: that file (it made a folder of the name)
    named_video = is_video(src) and out.suffix.lower() == ".mp4"
    video_out = out if named_video else out / "derained.mp4"
    if named_video:
        out = out.parent
        check_writable(out, folder=True)
    else:
        check_writable(out, folder=out.suffix.lower() not in IMAGE_SUFFIXES)  # before loading
    shrunk: list[float] = []  # the scales under 1 that images ran at, for the note
    veiled: list[float] = []  # the veils taken out, for the note
    veiled_names: list[str] = []  # and the images they were taken from

    def derained(img: np.ndarray, name: str | None = None) -> np.ndarray:
        s = auto_scale(img.shape) if scale == "auto" else float(scale)
        if s < 1.0:
            shrunk.append(s)
        out = net(img, scale=s)
        if veil:
            out, share = veil_after_rain(img, out)
            if share > 0:
                veiled.append(share)
                if name is not None:
                    veiled_names.append(name)
        return out

    net = (
        model
        if isinstance(model, Derainer)
        else Derainer(
            model,
            tile_px=tile_px,
            device=device,
            heavy_rain_levels=DERAIN_HEAVY_RAIN_LEVELS if heavy_pass else None,
            flip_average=flip_average,
        )
    )
    n = 0
    stamps = StampSpan()  # for cut_short
    bar = None
    note = None
    t0 = time.perf_counter()
    images = False
    try:
        if is_video(src):
            check_not_input(video_out, src)
            damaged: list[str] = []  # packets that fail mid-file: skipped, said
            frames = open_frames(src, out, damaged=damaged)
            out.mkdir(parents=True, exist_ok=True)
            listed = count_frames(src)
            if max_frames is not None and listed is not None:
                listed = min(listed, max_frames)
            bar = progress(listed, src.name) if progress else None
            broke = None  # where the input broke off (a cut file) after some frames
            it = iter(frames)
            with VideoWriter(video_out, fps=video_fps(src)) as vid:
                while max_frames is None or n < max_frames:
                    try:
                        frame = next(it)
                    except StopIteration:
                        break
                    except ClearlaneError as e:
                        if n == 0:
                            raise
                        broke = e  # the frames before it are a valid video: kept, as run keeps
                        break
                    if n == 0:
                        h, w = frame.image.shape[:2]
                        if w % 2 or h % 2:  # H.264 in yuv420p holds whole 2x2 blocks only
                            note = f"video written at {w - w % 2}x{h - h % 2} (input {w}x{h})"
                    vid.write(derained(frame.image), stamp_ns=frame.stamp_ns)
                    stamps.add(frame.stamp_ns)
                    n += 1
                    if bar is not None:
                        bar.update(1)
            held = frames_held(n)
            if vid.resized_at is not None:  # as run says it
                note = _also(
                    note,
                    f"resolution changed at frame {vid.resized_at}; the video shows it scaled "
                    "to the first frame's size",
                )
            if broke is not None:
                raise ClearlaneError(f"{broke}; {video_out} holds {held} before it")
            if _has_audio(src):  # said, not silently lost
                note = _also(note, "the input's audio is not kept")
            if damaged:
                note = _also(note, damage_note(damaged))
            # stopped at max_frames: the file did not end early
            stopped = max_frames is not None and n == max_frames
            short = None if stopped else cut_short(src, n, stamps_ns=stamps.span)
            if short:  # as run and detect say it: the file, not the derainer, ended early
                raise ClearlaneError(
                    f"{src}: {short} (a truncated file?); {video_out} holds {held} read"
                )
        else:
            from ..camera.calibration import list_images

            if src.is_dir() and out.resolve() == src.resolve():
                raise ClearlaneError(f"{out}: is the input folder; choose another output folder")
            files = list_images(src)
            if not files:
                raise ClearlaneError(f"{src}: folder holds no images")
            images = True
            if src.is_file() and out.suffix.lower() in IMAGE_SUFFIXES:
                # one image to the file named; its format follows the name
                check_not_input(out, src)
                img = read_raw(src)
                out.parent.mkdir(parents=True, exist_ok=True)
                result = derained(img)
                deep = img.dtype != np.uint8 or (img.ndim == 3 and img.shape[2] == 4)
                if out.suffix.lower() in (".jpg", ".jpeg") and deep:
                    # JPEG holds 8-bit colour only: said, and converted here (OpenCV's own
                    # fallback printed a warning of its own)
                    from ..io.sources import to_bgr8

                    result = to_bgr8(result, source=str(src))
                    channels = img.shape[2] if img.ndim == 3 else 1
                    note = (
                        f"written as 8-bit JPEG ({img.dtype}, {channels} channels in): a .png "
                        "output keeps depth and alpha"
                    )
                write_image(out, result)
                n = 1
            else:
                n, note = _derain_images(derained, src, files, out, progress, max_frames)
    finally:
        if bar is not None:
            bar.close()
    if shrunk and scale == "auto":
        note = _also(
            note,
            f"{len(shrunk)} {'image' if images else 'frame'}{'s' * (len(shrunk) != 1)} over "
            f"{TRAINED_MAX_SIDE_PX} px derained at {_span(shrunk)} of their size, the rain "
            "layer enlarged back (--scale 1: at full size)",
        )
    if veiled:
        what = "image" if images else "frame"
        which = ""
        if veiled_names:  # which images, so that a user can look at what changed
            more = len(veiled_names) - 3
            which = ": " + ", ".join(veiled_names[:3]) + (f" and {more} more" if more > 0 else "")
        note = _also(
            note,
            f"a veil of rain taken out of {len(veiled)} {what}{'s' * (len(veiled) != 1)}"
            f"{which} ({_span(veiled)} of the light; --no-veil keeps it)",
        )
    written = str(video_out if named_video else out)
    result = {"frames": n, "model": net.path.name, "device": net.device_used, "output": written}
    result |= ({"images": True} if images else {}) | ({"note": note} if note else {})
    if out.is_dir() and not named_video:  # what a paper's record needs, beside the images
        from .. import __version__
        from .infer import file_sha256

        seconds = time.perf_counter() - t0
        record = {
            "clearlane_version": __version__,
            "input": str(src.resolve()),
            **result,
            "output": str(Path(written).resolve()),
            "model_file": str(net.path),
            "model_sha256": file_sha256(net.path),
            "settings": {
                "heavy_pass": net.heavy_rain_levels is not None,
                "flip_average": net.flip_average,
                "scale": scale,
                "veil": veil,
                "tile_px": net.tile_px,
            },
            "seconds": round(seconds, 3),
            "seconds_per_frame": round(seconds / n, 4) if n else None,
        }
        target = out / "derain_params.json"
        check_not_input(target, src)
        write_text(target, json.dumps(record, indent=2))
    return result


def _also(note: str | None, more: str | None) -> str | None:
    """A result's note with ``more`` after it (either may be missing)."""
    return "; ".join(filter(None, [note, more])) or None


def _span(values: list[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.2g}" if f"{lo:.2g}" == f"{hi:.2g}" else f"{lo:.2g}-{hi:.2g}"


def _derain_images(
    derained, src: Path, files: list[Path], out: Path, progress, max_frames: int | None = None
) -> tuple:
    """A folder's images (or one) into ``out`` as PNG, or as TIFF for float images (PNG
    holds no float): (written, a note or None). A folder's unreadable files are skipped
    and named; a single file's is an error. ``max_frames``: the first this many readable
    images (the first N files, unreadable ones among them, left none to derain)."""
    unreadable: list[str] | None = None if src.is_file() else []
    images = itertools.islice(readable_images(files, read_raw, unreadable), max_frames)
    first = next(images, None)  # a bad input fails before any output exists
    if first is None:
        raise ClearlaneError(f"{src}: none of its {len(files)} images is readable")
    out.mkdir(parents=True, exist_ok=True)  # and a bad output before the network runs
    bar = progress(min(len(files), max_frames or len(files)), src.name) if progress else None
    n, written = 0, set()
    try:
        for f, name, img in itertools.chain([first], images):
            target = out / f"{name}{'.tif' if img.dtype.kind == 'f' else '.png'}"
            check_not_input(target, f)
            write_image(target, derained(img, f.name))
            written.add(target.suffix)
            n += 1
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    notes = []
    if ".tif" in written:
        notes.append("float images written as float TIFF")
    if ".png" in written and any(f.suffix.lower() != ".png" for f in files):
        notes.append("written as PNG (lossless, the input's depth kept)")
    if unreadable:
        notes.append(unreadable_note(unreadable))
    return n, "; ".join(notes) or None


def _has_audio(src) -> bool:
    """Whether a video file (not a live stream or log) holds an audio stream."""
    import av

    from ..io.logs import is_log
    from ..io.sources import is_stream

    if is_stream(src) or is_log(src):
        return False
    try:
        with av.open(str(src)) as c:
            return bool(c.streams.audio)
    except (av.FFmpegError, OSError, ValueError):
        return False
