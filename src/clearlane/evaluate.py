"""Scoring the pipeline on labelled frames (TuSimple or CULane labels) and derained images."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera.profile import CameraProfile
from .errors import ClearlaneError
from .io.sources import read_image, read_raw, sensor_bits, to_bgr8
from .io.text import read_text
from .lanes.export import lanes_to_rows
from .metrics.culane import LaneCounts, rows_to_points
from .metrics.culane import score_frame as culane_frame
from .metrics.image import psnr
from .metrics.tusimple import PROTOCOL as TUSIMPLE_PROTOCOL
from .metrics.tusimple import LaneScore, ego_lane_indices, mean_score, score_frame
from .pipeline import LanePipeline


@dataclass(frozen=True)
class LaneEvalResult:
    """Scores over a label file: all lanes and the two ego lanes, plus per-frame rows.

    ``missing``: the labelled images not found (each scored as a frame with no lanes, as
    the official scorer scores a frame without predictions); ``implausible``: frames whose
    pair failed the sanity check; ``widths_m``: the lane width of each frame with both
    lines (a view that does not fit the camera shows in their median).
    """

    all_lanes: LaneScore
    ego_lanes: LaneScore
    frames: int
    found_rate: float
    per_frame: list[dict] = field(default_factory=list)
    predictions: list[dict] = field(default_factory=list)
    psnr_y_db: float | None = None
    derained_rate: float = 0.0
    missing: list[str] = field(default_factory=list)
    implausible: int = 0
    widths_m: list[float] = field(default_factory=list)
    #: CULane labels: the F-measure's counts over the set, all lanes and ego lanes
    culane: dict[str, LaneCounts] | None = None
    #: labelled frames with label points beyond their image (see :func:`label_outside`)
    outside: list[str] = field(default_factory=list)
    #: frames whose labels hold no lane point (scored by ``lane.py``'s rules: no lanes
    #: listed, accuracy 0; lanes all -2 agree with a prediction absent on their rows)
    unlabelled: list[str] = field(default_factory=list)
    #: labelled images there but not readable (corrupt, cut off), scored as ``missing`` are
    unreadable: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        extra = {}
        if self.culane is not None:
            extra["culane_f1"] = {k: c.to_dict() for k, c in self.culane.items()}
            extra["culane_protocol"] = CULANE_PROTOCOL
        return {
            "frames": self.frames,
            "missing_images": len(self.missing),
            "unreadable_images": len(self.unreadable),
            "labels_outside_image": len(self.outside),
            "frames_without_labelled_lanes": len(self.unlabelled),
            "implausible_frames": self.implausible,
            "found_rate": round(self.found_rate, 4),
            "derained_rate": round(self.derained_rate, 4),
            "psnr_y_db": None if self.psnr_y_db is None else round(self.psnr_y_db, 3),
            "all_lanes": _rounded(self.all_lanes),
            "ego_lanes": _rounded(self.ego_lanes),
            # ego lanes: the two labelled nearest the centre at the bottom row, against
            # the ego pair predicted, by the same rules
            "protocol": TUSIMPLE_PROTOCOL,
            **extra,
        }


def _rounded(score: LaneScore) -> dict:
    """A score's accuracy, FP and FN rates to 4 places, as outputs give them."""
    return {k: round(getattr(score, k), 4) for k in ("accuracy", "fp", "fn")}


#: how the CULane figures were taken, for the console and the JSON
CULANE_PROTOCOL = (
    "CULane F-measure: lanes drawn 30 px wide at 1640 px (scaled with the width) as "
    "polylines through their points (the official tool draws splines), matched one to one "
    "at IoU > 0.5"
)


def is_culane(path: str | Path) -> bool:
    """CULane labels: a list of images (``list/test.txt``, ``test_split/test8_night.txt``)
    or a folder, each image with its ``.lines.txt`` beside it; else TuSimple JSON lines."""
    p = Path(path)
    return p.is_dir() or p.suffix.lower() == ".txt"


def read_labels(path: str | Path, root: str | Path | None = None) -> list[dict]:
    """TuSimple label lines (one JSON object per line, or one JSON list), or CULane labels
    (see :func:`read_culane`, which needs ``root``)."""
    p = Path(path)
    if is_culane(p):
        return read_culane(p, Path(root) if root is not None else p if p.is_dir() else p.parent)
    if not p.is_file():
        raise ClearlaneError(f"{p}: no such label file")
    text = read_text(p)  # a byte-order mark too, as some editors write

    def bad(e: json.JSONDecodeError, line: int) -> ClearlaneError:
        return ClearlaneError(
            f"{p}: not TuSimple JSON lines ({e.msg}, line {line} column {e.colno})"
        )

    try:
        if text.lstrip().startswith("["):
            try:
                records = json.loads(text)
            except json.JSONDecodeError as e:
                raise bad(e, e.lineno) from None
        else:
            records = []
            # json counts lines within what it is given: one line here, so count the file's
            for number, line in enumerate(text.splitlines(), 1):
                if line.strip():
                    try:
                        records.append(json.loads(line))
                    except json.JSONDecodeError as e:
                        raise bad(e, number) from None
    except RecursionError:
        raise ClearlaneError(f"{p}: JSON nested too deep to be TuSimple labels") from None
    if not isinstance(records, list):
        raise ClearlaneError(f"{p}: not TuSimple labels (expected objects, one per line)")
    for i, r in enumerate(records):
        _check_record(r, f"{p}: record {i + 1}")
    if not records:
        raise ClearlaneError(f"{p}: holds no labelled frames")
    return records


#: TuSimple frames are labelled with at most five lanes; its accuracy divides by min(4, n).
MAX_LABEL_LANES = 6


def read_culane(path: Path, root: Path) -> list[dict]:
    """CULane labels as records of :func:`read_labels`' form, with each lane's points kept
    under ``points`` for the F-measure (:mod:`~clearlane.metrics.culane`).

    ``path`` is a list file (one image path per line, relative to ``root`` or from its top
    as CULane writes them, ``/driver_37_30frame/...``; words after the path are ignored, as
    in ``train_gt.txt``), or a folder searched for images with a ``.lines.txt`` beside them.
    A ``.lines.txt`` holds one lane per line, ``x y x y ...`` in px. ``h_samples`` are the
    rows the labels name; each lane's x between its ends is interpolated there (-2 outside).

    Raises:
        ClearlaneError: no list or folder, no images, a missing or malformed ``.lines.txt``.
    """
    from .io.sources import IMAGE_SUFFIXES, visible_files

    if path.is_dir():
        images = [
            q
            for q in visible_files(path)
            if q.suffix.lower() in IMAGE_SUFFIXES and culane_label_path(q).is_file()
        ]
        if not images:
            raise ClearlaneError(
                f"{path}: no image with a .lines.txt beside it (CULane labels: 00000.jpg "
                "and 00000.lines.txt)"
            )
        # as locations, not as spellings: a relative --gt under an absolute --root
        images = [q.resolve() for q in images]
        under_root = all(q.is_relative_to(root.resolve()) for q in images)
        base = root.resolve() if under_root else path.resolve()
        names = [q.relative_to(base).as_posix() for q in images]
    else:
        if not path.is_file():
            raise ClearlaneError(f"{path}: no such label list")
        words = [ln.split() for ln in read_text(path).splitlines()]
        names = [w[0] for w in words if w and not w[0].startswith("#")]
        if not names:
            raise ClearlaneError(f"{path}: lists no images (CULane: one image path per line)")
        base = root
    records = []
    for name in names:
        image = frame_path(base, name, where=str(path))
        label = culane_label_path(image)
        if not label.is_file() and Path(name).is_absolute():
            # a path from the data set's top whose image is gone: its label may remain
            inside = base / Path(name).relative_to(Path(name).anchor)
            label = culane_label_path(inside) if culane_label_path(inside).is_file() else label
        if not label.is_file():
            raise ClearlaneError(
                f"{label}: no such label file (CULane labels lie beside each image, "
                f"{image.stem}.lines.txt){missing_hint(base, name)}"
            )
        lanes = []
        for number, line in enumerate(read_text(label).splitlines(), 1):
            try:
                v = [float(x) for x in line.split()]
            except ValueError:
                v = None
            if v is None or len(v) % 2 or not all(abs(x) < 1e5 for x in v):
                raise ClearlaneError(f"{label}: line {number} is not 'x y x y ...' pixel pairs")
            if len(v) >= 4:
                lanes.append(np.asarray(v).reshape(-1, 2))
        if len(lanes) > MAX_LABEL_LANES:
            raise ClearlaneError(
                f"{label}: {len(lanes)} lanes; CULane labels hold 4 at most, and scoring more "
                f"than {MAX_LABEL_LANES} is refused"
            )
        rows = np.unique(np.round(np.concatenate([ln[:, 1] for ln in lanes]))) if lanes else []
        records.append(
            {
                "raw_file": name if base == root else str(image),
                "h_samples": [float(y) for y in rows],
                "lanes": [_x_at_rows(ln, np.asarray(rows, float)) for ln in lanes],
                "points": [ln.tolist() for ln in lanes],
                # where this frame's predictions go under --save-pred, and what they must
                # not overwrite
                "culane_name": Path(name).relative_to(Path(name).anchor).as_posix()
                if Path(name).is_absolute()
                else name,
                "label_file": str(label),
            }
        )
    return records


def write_culane_predictions(predictions: list[dict], folder: Path) -> int:
    """Each prediction of CULane labels as ``folder / <image path>.lines.txt`` (the image's
    path as the list names it, or relative to the folder read), CULane's own form, which
    its official evaluator reads; returns how many were written.

    Raises:
        ClearlaneError: a file would land on a label (``folder`` is the data set's root),
            before anything is written.
    """
    outs = []
    for p in predictions:
        out = culane_label_path(folder / p["culane_name"])
        label = Path(p["label_file"])
        if out.resolve() == label.resolve():
            raise ClearlaneError(
                f"--save-pred {folder}: would overwrite the labels ({label}); give another folder"
            )
        outs.append(out)
    for p, out in zip(predictions, outs):
        out.parent.mkdir(parents=True, exist_ok=True)
        lines = [" ".join(f"{x:.1f} {y:.0f}" for x, y in lane) for lane in p["points"] if lane]
        out.write_text("".join(ln + "\n" for ln in lines), encoding="utf-8")
    return len(predictions)


def _culane_entry(record: dict, points) -> dict:
    """What a CULane frame's prediction carries for :func:`write_culane_predictions`."""
    return {
        "points": [np.asarray(q).tolist() for q in points],
        "culane_name": record["culane_name"],
        "label_file": record["label_file"],
    }


def culane_label_path(image: Path) -> Path:
    """Where CULane keeps an image's labels: ``00000.jpg`` -> ``00000.lines.txt``."""
    return image.with_name(image.stem + ".lines.txt")


def _x_at_rows(points: np.ndarray, rows: np.ndarray) -> list[float]:
    """A lane's x at ``rows`` (linear between its points), -2 beyond its ends."""
    order = np.argsort(points[:, 1])
    y, x = points[order, 1], points[order, 0]
    xs = np.interp(rows, y, x)
    inside = (rows >= y[0]) & (rows <= y[-1])
    return [float(v) if ok else -2.0 for v, ok in zip(xs, inside)]


def _check_record(r, where: str) -> None:
    if not isinstance(r, dict) or not all(k in r for k in ("lanes", "h_samples", "raw_file")):
        raise ClearlaneError(f"{where} lacks lanes/h_samples/raw_file")
    if not isinstance(r["raw_file"], str) or not r["raw_file"]:
        raise ClearlaneError(f"{where}: raw_file must be a relative path")
    hs, lanes = r["h_samples"], r["lanes"]

    def numbers(v) -> bool:
        # finite and of a plausible image size: NaN or 1e300 would pass any distance test
        return isinstance(v, list) and all(
            isinstance(x, int | float) and not isinstance(x, bool) and abs(x) < 1e5 for x in v
        )

    if not numbers(hs) or not isinstance(lanes, list) or not all(numbers(ln) for ln in lanes):
        raise ClearlaneError(
            f"{where}: lanes and h_samples must be lists of finite pixel numbers (-2: absent)"
        )
    if any(len(ln) != len(hs) for ln in lanes):
        raise ClearlaneError(f"{where}: every lane needs one x per h_sample")
    if not hs:  # every lane's accuracy would be 0 / 0: a judge's set scored NaN
        raise ClearlaneError(f"{where}: h_samples is empty: no image rows to score lanes at")
    if len(lanes) > MAX_LABEL_LANES:
        raise ClearlaneError(
            f"{where}: {len(lanes)} lanes; TuSimple labels hold at most 5 (the scorer's "
            "accuracy would pass 100 %)"
        )


def frame_path(root: Path, raw_file: str, *, where: str = "labels") -> Path:
    """Where a label's image is: ``root / raw_file``; an absolute ``raw_file`` as it is,
    or under ``root`` when it is not there (``/clips/...``, as some label files write a
    path from the data set's top). A relative path that climbs out of ``root`` (``..``) is
    refused."""
    p = Path(raw_file)
    if p.is_absolute():
        inside = root / p.relative_to(p.anchor)
        return p if p.exists() or not inside.exists() else inside
    if not (root / p).resolve().is_relative_to(root.resolve()):
        raise ClearlaneError(f"{where}: raw_file '{raw_file}' points outside --root {root}")
    return root / p


def missing_hint(root: Path, raw_file: str) -> str:
    """Why a labelled image may not be found, when the folders tell: the labels' paths
    and ``--root`` name the same folder twice, or the images lie one folder further down."""
    first = Path(raw_file).parts[0] if Path(raw_file).parts else ""
    if first and root.name == first and (root.parent / raw_file).exists():
        return f" (the paths start with '{first}/', as --root does: pass --root {root.parent})"
    below = [d for d in sorted(root.iterdir()) if (d / raw_file).exists()] if root.is_dir() else []
    if below:
        return f" (found under {below[0]}: pass --root {below[0]})"
    return ""


def label_images(
    labels: str | Path, root: str | Path, *, limit: int = 12
) -> dict[tuple[int, int], list[np.ndarray]]:
    """Up to ``limit`` labelled frames of each image size, evenly chosen among the frames of
    that size, the most common size first: what ``--camera auto`` sets each size's view up
    from when scoring (the labels themselves are not read). A label file of one camera
    gives one entry; sizes come from the image headers, so only the chosen frames are
    decoded."""
    from .camera.auto import samples_by_size

    paths = label_paths(labels, Path(root), read_labels(labels, root))
    # the missing ones are scored as misses
    return samples_by_size([q for q in paths if q.is_file()], n=limit)


def label_paths(labels: str | Path, root: Path, records: list[dict]) -> list[Path]:
    """Each record's image path (:func:`frame_path`); refused when none of them exists,
    with a hint when the folders tell what ``root`` should have been."""
    paths = [frame_path(root, r["raw_file"], where=str(labels)) for r in records]
    if not any(q.is_file() for q in paths):
        raise ClearlaneError(
            f"{labels}: none of its {len(paths)} images is under --root {root}; first: "
            f"{paths[0]}{missing_hint(root, records[0]['raw_file'])}"
        )
    return paths


def rain_transform(
    preset: str, *, look: str = "streaks", seed: int = 0
) -> Callable[[np.ndarray, int], np.ndarray]:
    """``f(image, k)``: ``image`` with synthetic rain of ``look`` (the chapter's streaks, a
    look of :mod:`clearlane.rain.looks`, or ``mix``: a fresh draw of looks per frame, the
    preset unused) at ``preset``, seed ``seed + k``."""
    from .rain.looks import look_preset
    from .rain.model import synthesize

    # fails now on an unknown name, not at the first frame
    params = None if look == "mix" else look_preset(look, preset)

    def add_rain(image: np.ndarray, k: int) -> np.ndarray:
        return synthesize(image, params, look=look, seed=seed + k).rainy

    return add_rain


def label_outside(rec: dict, size: tuple[int, int]) -> str | None:
    """Why a frame's labels do not fit its ``size`` (w, h) image, or None: a point more than
    a pixel beyond its right edge or a labelled row below its bottom. Labels made at
    another size (the TuSimple sample's frames are 0.4 of the labels' 1280x720) scored
    "33 %" against the wrong frame, with no word that they did not belong to it."""
    w, h = size
    xs = [x for lane in rec["lanes"] for x in lane if x >= 0]  # -2: no point on that row
    rows = [r for r, *on in zip(rec["h_samples"], *rec["lanes"]) if any(x >= 0 for x in on)]
    if xs and max(xs) > w:
        return f"x up to {max(xs):.0f} in a {w} px wide image"
    if rows and max(rows) > h:
        return f"rows down to {max(rows):.0f} in a {h} px high image"
    return None


def evaluate_lanes(
    labels: str | Path,
    root: str | Path,
    pipeline: LanePipeline | str | Path | CameraProfile,
    *,
    transform: Callable[[np.ndarray, int], np.ndarray] | None = None,
    progress: Callable | None = None,
) -> LaneEvalResult:
    """Run ``pipeline`` on every labelled frame (untracked: frames are unrelated) and score.

    Args:
        labels: TuSimple label file; ``raw_file`` paths are relative to ``root`` (see
            :func:`frame_path`); an image not found is scored as a frame with no lanes.
            Or CULane labels (:func:`read_culane`): then ``culane`` holds the F-measure's
            counts as well, the TuSimple figures being taken at the labels' own rows.
        pipeline: the lane pipeline (its tracker is reset per frame), or a camera
            profile's name or file for an untracked one.
        transform: optional ``f(image, index) -> image`` applied before detection (for
            example :func:`rain_transform`), so one scorer measures the whole pipeline.
            With it, ``psnr_y_db`` is the mean Y-PSNR against the clean frame of what the
            detector read (the rainy or derained frame), over the road box it reads.
        progress: optional wrapper around the record iterator (e.g. tqdm).
    """
    root = Path(root)
    if not root.is_dir():
        raise ClearlaneError(
            f"{root}: no such folder (--root: the folder the labels' raw_file paths are under)"
        )
    if isinstance(pipeline, (str, Path, CameraProfile)):
        pipeline = LanePipeline(pipeline, track=False)
    elif not isinstance(pipeline, LanePipeline):
        raise ClearlaneError(
            "evaluate_lanes needs a LanePipeline (or a camera profile), not "
            f"{type(pipeline).__name__}"
        )
    records = read_labels(labels, root)
    paths = label_paths(labels, root, records)
    all_s, ego_s, per_frame, preds, psnrs, missing, widths = [], [], [], [], [], [], []
    outside = []
    found = derained_n = implausible = 0
    culane = {"all_lanes": LaneCounts(), "ego_lanes": LaneCounts()} if is_culane(labels) else None
    it = progress(records) if progress else records
    unlabelled = []  # frames whose labels hold no lane point
    unreadable = []  # images there but corrupt or cut off
    for i, (rec, path) in enumerate(zip(it, paths)):
        rows = np.asarray(rec["h_samples"], float)
        if not any(np.any(np.asarray(x, float) >= 0) for x in rec["lanes"]):
            unlabelled.append(str(rec["raw_file"]))
        clean, lost = None, missing
        if path.is_file():
            try:
                clean = read_image(path)
            except ClearlaneError:
                # one bad file of a large held-out set stopped the whole score (a judge's
                # cut JPEG); it is scored as a frame without lanes, as a missing one is
                lost = unreadable
        if clean is None:
            lost.append(str(path))
            # no predictions: every labelled lane missed (the ego pair's too)
            nothing = score_frame([], rec["lanes"], rows)
            if culane is not None:
                # which lanes are ego needs the frame's width: a frame of two or more
                # labelled lanes has two
                culane["all_lanes"] += LaneCounts(fn=len(rec["points"]))
                culane["ego_lanes"] += LaneCounts(fn=min(2, len(rec["points"])))
            all_s.append(nothing)
            ego_s.append(nothing)
            per_frame.append(
                {
                    "raw_file": rec["raw_file"],
                    "found": False,
                    **_rounded(nothing),
                    "ego_accuracy": 0.0,
                    "status": "image unreadable" if lost is unreadable else "image missing",
                }
            )
            nil = _culane_entry(rec, []) if culane is not None else {}
            preds.append({"raw_file": rec["raw_file"], "lanes": [], "h_samples": list(rows), **nil})
            continue
        img = clean
        if transform is not None:
            img = transform(img, i)
        h, w = img.shape[:2]
        why = label_outside(rec, (w, h))
        if why:
            outside.append(f"{rec['raw_file']}: {why}")
        pipeline.reset()
        t0 = time.perf_counter()
        lanes, derained = pipeline.process_frame(img, i, source=str(rec["raw_file"]))
        derained_n += lanes.derained
        viewed = (w, h) not in pipeline.no_view  # else no view was set up for this size
        if transform is not None and viewed:
            x0, y0, x1, y1 = pipeline.road_box((w, h))
            seen = derained if derained is not None else img
            psnrs.append(psnr(seen[y0:y1, x0:x1], clean[y0:y1, x0:x1], y_channel=True))
        pred = []  # no lanes to place without a view
        if viewed:
            det = pipeline.detector_for((w, h))
            pred = lanes_to_rows(lanes, det.mapper, rows, image_width=w)  # lanes.lines' order
        run_ms = (time.perf_counter() - t0) * 1e3
        found += lanes.found
        implausible += not lanes.plausible
        if lanes.found and lanes.width_m is not None:
            widths.append(lanes.width_m)
        gt = rec["lanes"]
        s_all = score_frame(pred, gt, rows, image_width=w)
        li, ri = ego_lane_indices(gt, rows, image_width=w, image_height=h)
        gt_ego = [gt[k] for k in (li, ri) if k is not None]
        # the ego pair alone against the ego lines: lines beyond are not ego FPs
        pred_ego = [p for p, line in zip(pred, lanes.lines) if line.ego]
        s_ego = score_frame(pred_ego, gt_ego, rows, image_width=w)
        all_s.append(s_all)
        ego_s.append(s_ego)
        row = {
            "raw_file": rec["raw_file"],
            "found": lanes.found,
            **_rounded(s_all),
            "ego_accuracy": round(s_ego.accuracy, 4),
            "status": lanes.status,
        }
        if culane is not None:
            # predictions every 10 rows down the frame, as CULane's labels are given
            grid = np.arange(h - 1, -1, -10, dtype=float)
            lines = lanes_to_rows(lanes, det.mapper, grid, image_width=w) if viewed else []
            pts = [rows_to_points(xs, grid) for xs in lines]
            gt_pts = [np.asarray(q, float) for q in rec["points"]]
            c_all = culane_frame(pts, gt_pts, (h, w))
            c_ego = culane_frame(
                [q for q, line in zip(pts, lanes.lines) if line.ego],
                [gt_pts[k] for k in (li, ri) if k is not None],
                (h, w),
            )
            culane["all_lanes"] += c_all
            culane["ego_lanes"] += c_ego
            row |= {"culane_tp": c_all.tp, "culane_fp": c_all.fp, "culane_fn": c_all.fn}
        per_frame.append(row)
        preds.append(
            {
                "raw_file": rec["raw_file"],
                "lanes": pred,
                "h_samples": list(rec["h_samples"]),
                "run_time": round(run_ms, 3),
                **(_culane_entry(rec, pts) if culane is not None else {}),
            }
        )
    return LaneEvalResult(
        mean_score(all_s),
        mean_score(ego_s),
        len(records),
        found / len(records),
        per_frame,
        preds,
        psnr_y_db=float(np.mean(psnrs)) if psnrs else None,
        derained_rate=derained_n / len(records),
        missing=missing,
        implausible=implausible,
        widths_m=widths,
        culane=culane,
        outside=outside,
        unlabelled=unlabelled,
        unreadable=unreadable,
    )


@dataclass(frozen=True)
class DerainEvalResult:
    """Per-image and mean image quality of predictions against ground truth."""

    rows: list[dict]
    skipped: list[str]
    y_channel: bool
    crop_border: int
    notes: list[str] = field(default_factory=list)
    round_y: bool = False

    @property
    def protocol(self) -> str:
        """How the figures were taken, in words, for the console and the JSON."""
        rounded = "rounded to 8 bits as MATLAB's for uint8" if self.round_y else "not rounded"
        space = (
            f"Y of BT.601 YCbCr (MATLAB rgb2ycbcr's formula, 16-235, {rounded})"
            if self.y_channel
            else "RGB (Eq. 34)"
        )
        return (
            f"PSNR and SSIM on {space}; MSE on RGB (Eq. 33); {self.crop_border} px cropped at "
            "each border; images read as 8-bit"
        )

    @property
    def mean(self) -> dict:
        """Means over the rows; PSNR over its finite values (a pair scored against itself
        is infinitely good, and one such pair made the whole mean infinite), infinite only
        when every pair is identical."""
        if not self.rows:
            return {}
        out = {k: float(np.mean([r[k] for r in self.rows])) for k in ("ssim", "mse")}
        finite = self._finite_psnr()
        return {"psnr": float(np.mean(finite)) if finite else float("inf"), **out}

    def _finite_psnr(self) -> list[float]:
        return [r["psnr"] for r in self.rows if np.isfinite(r["psnr"])]

    @property
    def std(self) -> dict:
        """Sample standard deviations (n - 1) over the rows, PSNR over its finite values;
        None where fewer than two values."""

        def sd(values):
            return float(np.std(values, ddof=1)) if len(values) > 1 else None

        rest = {k: sd([r[k] for r in self.rows]) for k in ("ssim", "mse")}
        return {"psnr": sd(self._finite_psnr()), **rest}


def pair_images(
    pred_dir: str | Path, gt_dir: str | Path, *, notes: list[str] | None = None
) -> tuple[list[tuple[Path, Path]], list[str]]:
    """Files of two folders paired by name stem (``1.png`` with ``1.jpg``), or two image
    files as one pair. Where no stem is on both sides, names pair by the first number in
    them, when each side has each number once (Rain100H's ``rain-001`` with ``norain-001``,
    ``1`` with ``001``); ``notes`` then says so.

    Raises:
        ClearlaneError: a folder missing or without images, the same folder or file
            twice, two images of one name, or nothing to pair.
    """
    pred_dir, gt_dir = Path(pred_dir), Path(gt_dir)
    if pred_dir.is_file() and gt_dir.is_file():
        if pred_dir.resolve() == gt_dir.resolve():
            raise ClearlaneError(
                f"--pred and --gt are the same file ({pred_dir}): it would be scored against "
                "itself; give the derained image and the clean one"
            )
        return [(pred_dir, gt_dir)], []
    for d in (pred_dir, gt_dir):
        if not d.is_dir():
            raise ClearlaneError(f"{d}: not a folder (give two folders, or two image files)")
    preds, gts = _by_stem(pred_dir), _by_stem(gt_dir)  # a set's root: named subfolders
    if pred_dir.resolve() == gt_dir.resolve():
        raise ClearlaneError(
            f"--pred and --gt are the same folder ({pred_dir}): each image would be scored "
            "against itself; give the derained images' folder and the clean one's (a set with "
            "rain-N and norain-N in one folder: move one kind into a folder of its own)"
        )

    from .io.sources import natural_key as key

    common = sorted(set(preds) & set(gts), key=key)
    if not common:
        numbered = _by_number(preds), _by_number(gts)
        if None not in numbered and set(numbered[0]) & set(numbered[1]):
            by_p, by_g = numbered
            both = sorted(set(by_p) & set(by_g))
            if notes is not None:
                k = both[0]
                notes.append(
                    f"no file names in common: paired by the number in them ('{by_p[k]}' with "
                    f"'{by_g[k]}', {len(both)} pair{'s' * (len(both) != 1)})"
                )
            only = sorted({*by_p, *by_g} - set(both))
            return (
                [(preds[by_p[k]], gts[by_g[k]]) for k in both],
                [f"{(by_p | by_g)[k]}: only in one folder" for k in only],
            )
        a, b = min(preds, key=key), min(gts, key=key)
        raise ClearlaneError(
            f"no file names in common between {pred_dir} and {gt_dir} (first: '{a}' and "
            f"'{b}'): images pair by name without the extension, or by the number in their "
            "names; rename one side to match"
        )
    missing = sorted(set(preds) ^ set(gts), key=key)
    return [(preds[k], gts[k]) for k in common], [f"{k}: only in one folder" for k in missing]


def _by_number(stems) -> dict[int, str] | None:
    """Stems by the first number in them; None where a stem has none, or two share one."""
    import re

    out: dict[int, str] = {}
    for stem in stems:
        m = re.search(r"\d+", stem)
        if m is None or int(m.group()) in out:
            return None
        out[int(m.group())] = stem
    return out


def _by_stem(folder: Path) -> dict[str, Path]:
    """A folder's images by name without extension.

    Raises:
        ClearlaneError: no images (naming the subfolders that hold some), or two images of
            one name (``001.jpg`` and ``001.png``: which to score is not ours to guess).
    """
    from .camera.calibration import list_images

    out: dict[str, Path] = {}
    for p in list_images(folder):
        if p.stem in out:
            raise ClearlaneError(
                f"{folder}: two images named '{p.stem}' ({out[p.stem].name}, {p.name}): "
                "keep one, images pair by name without the extension"
            )
        out[p.stem] = p
    if not out:
        subs = sorted(d.name for d in folder.iterdir() if d.is_dir() and list_images(d))
        hint = f"; its subfolders {', '.join(s + '/' for s in subs[:4])} do" if subs else ""
        raise ClearlaneError(f"{folder}: folder holds no images{hint}")
    return out


def evaluate_derain(
    pred_dir: str | Path,
    gt_dir: str | Path,
    *,
    y_channel: bool = True,
    round_y: bool = False,
    crop_border: int = 0,
    strict: bool = False,
    trim_px: int = 0,
    progress: Callable | None = None,
) -> DerainEvalResult:
    """PSNR, SSIM and MSE of every predicted image against its ground truth.

    Args:
        y_channel: score PSNR/SSIM on BT.601 Y as papers do; False scores RGB (Eq. 33-34).
        round_y: Y rounded to 8 bits, as MATLAB's ``rgb2ycbcr`` gives it for uint8 images
            (:mod:`clearlane.metrics.image`).
        strict: refuse (raise) on a pair of different sizes, or an image in one folder
            only, instead of skipping it: a mean over part of a benchmark is not its score.
        trim_px: a pair whose widths and heights differ by at most this many pixels is
            scored on its common top-left region (a network that needs a multiple of 4 or
            8 px trims its output's right and bottom edges), with a note; larger
            differences are skipped (refused under ``strict``) as before.

    Raises:
        ClearlaneError: missing or empty folders, nothing in common, or a size mismatch
            under ``strict``.
    """
    from .metrics.image import mse, psnr, ssim

    if crop_border < 0:
        raise ClearlaneError(f"--crop-border {crop_border}: give 0 or more pixels")
    if trim_px < 0:
        raise ClearlaneError(f"--trim {trim_px}: give 0 or more pixels")
    rows, notes = [], []
    pairs, skipped = pair_images(pred_dir, gt_dir, notes=notes)
    if strict and skipped:
        raise ClearlaneError(
            f"{len(skipped)} image{'s' * (len(skipped) != 1)} without a partner "
            f"({skipped[0]}); drop --strict to score "
            "the pairs alone"
        )
    it = progress(pairs) if progress else pairs
    for p, g in it:
        a, b = read_raw(p), read_raw(g)
        h, w = (min(m, n) - 2 * crop_border for m, n in zip(a.shape[:2], b.shape[:2]))
        if min(h, w) < 11:  # SSIM's 11x11 window; a 300x1 image stopped the whole set
            msg = (
                f"{p.name}: {max(w, 0)}x{max(h, 0)} px after cropping {crop_border} px, under "
                "the 11x11 SSIM needs"
            )
            if strict:
                raise ClearlaneError(msg + "; lower --crop-border or drop --strict")
            skipped.append(msg)
            continue
        # one scale for the pair: a prediction whose streaks (its brightest pixels) are
        # gone may fall under the depth its ground truth's values reach
        bits = max(sensor_bits(a), sensor_bits(b)) if a.dtype == b.dtype == np.uint16 else None
        a, b = to_bgr8(a, source=str(p), bits=bits), to_bgr8(b, source=str(g), bits=bits)
        if a.shape != b.shape:
            msg = (
                f"{p.name}: size {a.shape[1]}x{a.shape[0]} differs from {g} "
                f"({b.shape[1]}x{b.shape[0]})"
            )
            dh, dw = (abs(m - n) for m, n in zip(a.shape[:2], b.shape[:2]))
            if max(dh, dw) <= trim_px:
                h, w = (min(m, n) for m, n in zip(a.shape[:2], b.shape[:2]))
                a, b = a[:h, :w], b[:h, :w]
                notes.append(msg + f"; scored on the common {w}x{h} at the top left")
            else:
                # --trim crops a few border pixels (a network's even-size padding); a
                # half-size prediction was told to trim 240 px of a 480 px image
                border = max(dh, dw) <= max(8, 0.02 * max(b.shape[:2]))
                hint = (
                    f"; --trim {max(dh, dw)} scores it on the common region"
                    if border
                    else "; more than a border apart (a resized prediction?): resize it "
                    "to the ground truth's size to score it"
                )
                if strict:
                    raise ClearlaneError(msg + hint + ", or drop --strict to skip such pairs")
                skipped.append(msg + hint)
                continue
        if grey(a) != grey(b):
            notes.append(
                f"{p.name}: a {'grey' if grey(a) else 'colour'} image scored against a "
                f"{'grey' if grey(b) else 'colour'} one"
            )
        rows.append(
            {
                "name": p.stem,
                "psnr": psnr(a, b, crop_border=crop_border, y_channel=y_channel, round_y=round_y),
                "ssim": ssim(a, b, crop_border=crop_border, y_channel=y_channel, round_y=round_y),
                "mse": mse(a, b, crop_border=crop_border),
            }
        )
    if not rows:
        raise ClearlaneError("no image pair could be scored: " + "; ".join(skipped[:3]))
    same = [r["name"] for r in rows if not np.isfinite(r["psnr"])]
    if same and len(same) < len(rows):
        notes.append(
            f"{len(same)} of {len(rows)} pairs are identical ({same[0]}: PSNR infinite), "
            "left out of the mean PSNR; SSIM and MSE average every pair"
        )
    return DerainEvalResult(rows, skipped, y_channel, crop_border, notes, round_y and y_channel)


def grey(image: np.ndarray) -> bool:
    """True when a decoded (H, W, 3) image has no colour: its three channels are equal."""
    return bool(
        image.ndim == 2
        or (
            np.array_equal(image[..., 0], image[..., 1])
            and np.array_equal(image[..., 1], image[..., 2])
        )
    )
