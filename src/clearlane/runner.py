"""Running the pipeline over an input path and writing every output a user opens."""

from __future__ import annotations

import itertools
import json
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from .camera.auto import ViewWatch, estimate_camera
from .camera.profile import CameraProfile
from .errors import ClearlaneError
from .io.sources import count_frames, is_stream, is_video, open_frames, stream_name, video_fps
from .io.writers import JsonlWriter, VideoWriter, check_not_input, write_image
from .pipeline import LanePipeline
from .types import LANE_WIDTH_M
from .viz.annotate import annotate, debug_mosaic, side_by_side
from .viz.report import write_report

_TIMELINE_KEYS = ("frame", "curvature_m", "offset_m", "confidence", "rain_score", "derained")


def output_folder(input: str | Path, output: str | Path | None) -> Path:
    """The output folder a run on ``input`` writes (default ``./clearlane-out/<stem>``),
    checked before any work: the input exists, the output is not a file or the input folder.

    Raises:
        ClearlaneError: with what to do.
    """
    if is_stream(input):
        out = Path(output) if output is not None else Path("clearlane-out") / stream_name(input)
        if out.exists() and not out.is_dir():
            raise ClearlaneError(f"{out}: exists and is not a folder; -o names an output folder")
        return out
    src = Path(input)
    if not src.exists():
        raise ClearlaneError(f"{src}: no such file or folder")
    out = Path(output) if output is not None else Path("clearlane-out") / src.stem
    if out.exists() and not out.is_dir():
        raise ClearlaneError(f"{out}: exists and is not a folder; -o names an output folder")
    if src.is_dir() and out.resolve() == src.resolve():
        raise ClearlaneError(f"{out}: is the input folder; choose another output folder")
    return out


def run_to_outputs(
    input: str | Path,
    output: str | Path | None = None,
    *,
    pipeline: LanePipeline | None = None,
    method: str = "progressive",
    camera: str | CameraProfile = "udacity",
    track: bool = True,
    derain: str | None = None,
    jsonl: str | Path | None = None,
    debug: bool = False,
    video: bool = True,
    compare: bool = False,
    report: bool = False,
    camera_estimate=None,
    progress: Callable | None = None,
) -> dict:
    """Run lanes (optionally deraining first) on an image, folder or video; write outputs.

    Outputs in ``output`` (default ``./clearlane-out/<input name>``): ``annotated.mp4`` for a
    video or ``<name>_lanes.jpg`` per image, ``lanes.jsonl`` (one record per frame),
    ``summary.json`` and, with ``report``, ``report/index.html`` with its plots.

    Args:
        pipeline: a configured :class:`LanePipeline`; otherwise one is built from
            ``camera``, ``method``, ``track`` and ``derain``.
        compare: write rainy | derained | lanes side by side instead of the lanes alone.
        debug: add the bird's-eye and binary panels.
        camera_estimate: the :class:`~clearlane.camera.auto.CameraEstimate` the profile
            came from, if ``--camera auto``: written to ``camera.json`` (a profile the next
            run can take with ``--camera``) and into the summary.

    Files are written under a temporary name and renamed when complete. Ctrl-C, or a frame
    that fails to decode, finalises what was written so far (valid JSON lines, a playable
    video, the summary says where it stopped); a decoding failure is then raised.

    Returns:
        The summary: frames, lanes found, frames/s, mean ms per stage, output paths.
    """
    live = is_stream(input)
    src = input if live else Path(input)
    out = output_folder(src, output)
    pipe = pipeline or LanePipeline(camera, method=method, track=track, derain=derain)
    video_in = is_video(src)
    if pipe.gate is not None and not video_in and not pipe.track:
        pipe.gate.every = 1  # unrelated images: each one gets its own rain decision
    jsonl_path = Path(jsonl) if jsonl else out / "lanes.jsonl"
    planned = [jsonl_path, out / "summary.json", out / "annotated.mp4", out / "camera.json"]
    if not live:
        for target in planned:
            check_not_input(target, src)
    fps = video_fps(src) if video_in else 25.0  # before the stream opens: one device, one user
    source = open_frames(src, out)
    first = next(source)
    # a profile that cannot serve this frame size is refused before anything is written
    pipe.detector_for((first.image.shape[1], first.image.shape[0]), source=str(src))
    frames = itertools.chain([first], source)
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    previous = _previous_outputs(out)
    if camera_estimate is not None:
        outputs_camera = camera_estimate.profile.save(out / "camera.json")
    writer = JsonlWriter(jsonl_path)
    vid = None
    if video_in and video:
        vid = VideoWriter(out / "annotated.mp4", fps=fps)
    bar = progress(count_frames(src), stream_name(src) if live else src.name) if progress else None
    n = found = derained_frames = derain_ran = 0
    stage: dict[str, float] = {}
    stage_n: dict[str, int] = {}
    proc_s = 0.0
    t_wall = time.perf_counter()
    outputs: dict[str, str] = {}
    timeline: list[dict] = []
    widths: list[float] = []
    warnings: list[str] = []
    watch = None
    if camera_estimate is not None and video_in:
        watch = ViewWatch(lane_width_m=camera_estimate.lane_width_m or LANE_WIDTH_M)
    if camera_estimate is not None:
        outputs["camera"] = str(outputs_camera)
        if camera_estimate.confidence < 0.4:
            warnings.append(
                f"camera auto is unsure (confidence {camera_estimate.confidence:.2f}): check "
                "the lanes, or give --camera, --focal-px or --hfov-deg"
            )
    video_size = None
    failure: ClearlaneError | None = None
    complete = False

    try:
        try:
            for frame in frames:
                t0 = time.perf_counter()
                lanes, derained = pipe.process_frame(
                    frame.image, frame.index, source=f"{src}: {frame.name}"
                )
                proc_s += time.perf_counter() - t0
                n += 1
                found += lanes.found
                if watch is not None and watch.update(frame.image, lanes):
                    camera_estimate = _reestimate(
                        pipe, camera_estimate, watch, frame, out, warnings
                    )
                if lanes.found and lanes.width_m is not None:
                    widths.append(lanes.width_m)
                derained_frames += lanes.derained
                derain_ran += lanes.derain_ran
                for k, v in lanes.timings_ms.items():
                    stage[k] = stage.get(k, 0.0) + v
                    stage_n[k] = stage_n.get(k, 0) + 1
                rec = lanes.to_record()
                rec["name"] = frame.name
                writer.write(rec)
                timeline.append({k: rec[k] for k in _TIMELINE_KEYS})
                if vid is None and video_in:
                    if bar is not None:
                        bar.update(1)
                    continue
                seen = derained if derained is not None else frame.image
                img = annotate(seen, lanes)
                if debug:
                    det = pipe.detector_for((seen.shape[1], seen.shape[0]))
                    if hasattr(det, "binary"):
                        img = debug_mosaic(img, det.warp(seen), det.binary(seen), lanes)
                if compare:
                    img = side_by_side(
                        [frame.image, seen, img],
                        ["input", "derained" if derained is not None else "not derained", "lanes"],
                        height_px=min(360, frame.image.shape[0]),
                    )
                if vid is not None:
                    if video_size is None:
                        video_size = (img.shape[1], img.shape[0])
                    elif (img.shape[1], img.shape[0]) != video_size:
                        # one H.264 stream has one size; later frames are scaled to the first
                        if not any("resolution" in w for w in warnings):
                            warnings.append(
                                f"resolution changed at frame {frame.index} "
                                f"({frame.image.shape[1]}x{frame.image.shape[0]}); the video "
                                "shows it scaled to the first frame's size"
                            )
                        img = cv2.resize(img, video_size, interpolation=cv2.INTER_AREA)
                    vid.write(img)
                else:
                    p = write_image(out / f"{frame.name}_lanes.jpg", img)
                    outputs.setdefault("images", str(p.parent))
                if bar is not None:
                    bar.update(1)
        except ClearlaneError as e:
            if n == 0:
                raise
            # keep what was processed: the outputs are valid up to the last good frame
            failure = ClearlaneError(f"{e}; outputs hold the {n} frames before it")
            warnings.append(f"stopped after frame {n - 1}: {e}")
        complete = True
        total = count_frames(src) if video_in and not live else None
        if failure is None and total and n < 0.95 * total - 2:
            # a file cut short (a web-layout mp4 keeps its index first): the container
            # still says how many frames it should hold. Some count a few frames the
            # decoder never gives (the Udacity shadow clip: 162 listed, 160 decoded).
            failure = ClearlaneError(
                f"{src}: ended after {n} of the {total} frames its container lists (a "
                f"truncated file?); outputs hold the {n} frames read"
            )
            warnings.append(f"truncated: {n} of {total} frames")
    except KeyboardInterrupt:
        complete = True  # keep what was done: valid up to the last frame written
        warnings.append(f"interrupted after {n} frames")
        raise
    finally:
        # stop the decoder thread first: a writer that fails below must not leave it
        # running into interpreter shutdown (that ended in SIGABRT)
        source.close()
        try:
            with _Shield():
                if bar is not None:
                    bar.close()
                writer.close(complete=complete)
                if vid is not None:
                    vid.close(complete=complete)
                if complete:
                    warnings += plausibility_warnings(
                        widths, pipe.camera.name, auto=camera_estimate is not None
                    )
                    summary = _summary(
                        src, pipe, n, found, derained_frames, proc_s, t_wall, stage, warnings
                    )
                    summary["derain_ran_frames"] = derain_ran
                    # each stage over the frames it ran on: the network's 50 ms on 40 of
                    # 1000 frames is 50 ms, not 2
                    summary["stage_ms"] = {k: v / stage_n[k] for k, v in stage.items()}
                    summary["stage_frames"] = dict(stage_n)
                    summary["median_width_m"] = float(np.median(widths)) if widths else None
                    if camera_estimate is not None:
                        summary["camera_auto"] = camera_estimate.to_dict()
                    outputs["jsonl"] = str(jsonl_path)
                    if vid is not None and vid.count:
                        outputs["video"] = str(vid.path)
                    outputs["summary"] = str(out / "summary.json")
                    if report:
                        outputs["report"] = str(out / "report" / "index.html")
                    summary["outputs"] = outputs
                    # the summary lists every output, so the next run here knows them
                    (out / "summary.json").write_text(json.dumps(summary, indent=2))
                    if report:
                        write_report(out / "report", summary, timeline)
                    _remove_stale(out, previous, outputs)
        finally:
            lock.close()
    if failure is not None:
        raise failure
    return summary


def _reestimate(pipe, old, watch, frame, out: Path, warnings: list[str]):
    """Set the view up again from recent frames; keep the old one if that fails or is less
    sure. Returns the estimate in force."""
    try:
        new = estimate_camera(
            watch.frames, focal_px=old.focal_px, lane_width_m=old.lane_width_m or LANE_WIDTH_M
        )
    except ClearlaneError:
        return old
    if new.confidence <= old.confidence * 0.8 or new.found_share < 0.5:
        return old
    pipe.set_camera(new.profile)
    new.profile.save(out / "camera.json")
    warnings.append(
        f"view set up again at frame {frame.index} (recent lanes unpaired or off width): "
        f"pitch {old.pitch_deg:.2f} -> {new.pitch_deg:.2f}, yaw {old.yaw_deg:.2f} -> "
        f"{new.yaw_deg:.2f} deg, confidence {new.confidence:.2f}"
    )
    return new


class _Shield:
    """Signals wait while outputs are finalised: a second Ctrl-C (or SIGTERM) during the
    renames must not leave a ``.part`` video behind a message that says all is valid."""

    SIGNALS = tuple(
        getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
    )

    def __enter__(self):
        self.saved = {}
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self.saved[sig] = signal.signal(sig, signal.SIG_IGN)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)


def _previous_outputs(out: Path) -> dict:
    """What the last run into ``out`` wrote, from its summary (empty if none or unreadable)."""
    try:
        d = json.loads((out / "summary.json").read_text())
        o = d.get("outputs", {}) if isinstance(d, dict) else {}
        return {k: v for k, v in o.items() if isinstance(v, str)} if isinstance(o, dict) else {}
    except (OSError, ValueError, RecursionError):
        return {}


def _remove_stale(out: Path, previous: dict, now: dict) -> None:
    """Remove what an earlier run here wrote and this one did not replace (``detect`` after
    ``run`` would otherwise leave ``run``'s report describing other results)."""
    import shutil

    root = out.resolve()
    for key, value in previous.items():
        p = Path(value)
        if key in now or key in ("images", "jsonl", "summary") or not p.exists():
            continue
        if not p.resolve().is_relative_to(root) or p.resolve() == root:
            continue  # only clearlane's own files inside this folder
        if p.name == "index.html" and p.parent.name == "report":
            shutil.rmtree(p.parent, ignore_errors=True)
        elif p.is_file() and p.name in ("annotated.mp4", "camera.json"):
            p.unlink()


def _lock(out: Path):
    """Hold ``out/.clearlane.lock`` for the run: two runs into one folder would mix their
    outputs (and their temporary names)."""
    import fcntl

    fh = open(out / ".clearlane.lock", "w")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise ClearlaneError(
            f"{out}: another clearlane run is writing there; wait for it or choose another -o"
        ) from None
    return fh


#: Lane widths a driving lane has; a median outside says the view does not fit the camera.
PLAUSIBLE_WIDTH_M = (2.7, 4.3)


def plausibility_warnings(widths: list[float], camera: str, *, auto: bool = False) -> list[str]:
    """A warning when the lanes a profile gives cannot be right (median width outside
    :data:`PLAUSIBLE_WIDTH_M`): the profile is for another camera or mounting."""
    if len(widths) < 5:
        return []
    med = float(np.median(widths))
    lo, hi = PLAUSIBLE_WIDTH_M
    if lo <= med <= hi:
        return []
    hint = (
        "the view set up from the footage does not fit it: give --focal-px or a profile"
        if auto
        else f"camera profile '{camera}' may be for another camera: try --camera auto"
    )
    return [
        f"implausible lanes: median lane width {med:.2f} m (real lanes are {lo}-{hi} m); {hint}"
    ]


def _summary(src, pipe, n, found, derained_frames, proc_s, t_wall, stage, warnings) -> dict:
    wall = time.perf_counter() - t_wall
    derain = None
    if pipe.derainer is not None:
        derain = ("auto: " if pipe.gate is not None else "") + pipe.derainer.path.stem
        derain += f" ({pipe.derain_region}, scale {pipe.derain_scale:g})"
    return {
        "input": str(src),
        "method": pipe.method,
        "camera": pipe.camera.name,
        "tracking": pipe.track,
        "derain": derain,
        "frames": n,
        "found": found,
        "found_rate": found / n if n else 0.0,
        "derained_frames": derained_frames,
        "fps_processing": n / proc_s if proc_s else 0.0,
        "fps_wall": n / wall if wall else 0.0,
        "stage_ms": {k: v / n for k, v in stage.items()} if n else {},
        "warnings": warnings,
    }
