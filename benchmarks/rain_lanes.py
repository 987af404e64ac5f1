"""Lanes in rain, measured (issue 5; replaces the chapter's Google Vision test, Table 4).

    python benchmarks/rain_lanes.py [--data ../shared/data] [--models rrbc_fast ...] [--seeds 3]

1. Labelled frames get synthetic rain at every preset with fixed seeds, then lane accuracy
   (TuSimple rules, ego lanes), the lane-found rate and the Y-PSNR against the clean frame
   of what the detector read (over the road box it reads) for: clean, rainy, rainy ->
   derained with each model (the slow ones at the default x0.7 of the camera's resolution;
   rrbc_fast at x1, x0.7 and x0.5 on the road box and x1 on the full frame; one pass, as the
   pipeline runs a named model), and rainy -> auto (the default model, rrbc_fast_s2, road
   box, x0.7, with the heavy-rain pass; each frame scored; where it derains, the more
   confident of the raw and derained frames' lanes is kept). Data: the TuSimple sample (10
   labelled frames, 9 seeds 0, 100, ..., 800: with 3, the heavy row's win-back moved from
   0.06 to 0.60 between two seed sets), and Udacity frames (the 8 test images and every 15th
   frame of both clips) whose reference lanes are the progressive detector's own answer on
   the clean frame, so "clean" is 100 % there by construction and the rows measure what rain
   and deraining change.
2. Real rain without ground truth (real-rain/rainy_highway.mp4, tracked): lane-found rate,
   mean confidence and offset jitter, with and without deraining. That camera has no
   calibration: its profile is an ideal pinhole (focal 1000 px ASSUMED) with the view from
   four road points read off frame 40 (the user's-own-camera route of the README).
(The rain score behind ``--derain auto`` is measured by benchmarks/rain_score.py.)

``--look texture`` (or any look of clearlane.rain.looks) draws that look's light, moderate
and heavy presets instead of the chapter's streak presets: with a model trained without the
look (``--models runs/X/model.onnx --auto-model runs/X/model.onnx``) that is the
leave-one-look-out test of "rain we did not make". ``--quick`` keeps only the rainy, the
first model at x0.7 and the auto conditions, 3 TuSimple seeds, and skips the real clip.

``--night LIGHT,NOISE`` records every frame, clean and rainy, as a cheap camera does at
night (``LIGHT`` of its light, ``NOISE`` grey levels of sensor noise, then JPEG at quality
60), and adds a condition with the first model that hands the dark frame to the network
as it is (``lift_dark=False``), beside the default that brightens it first
(:func:`clearlane.derain.infer.exposure_gain`). The reference lanes stay the day's.

``--sets udacity`` scores our own frames alone: a validation for choosing between models
that never reads an evaluation set. ``--udacity-scale 0.4`` resizes those frames first, so
that small footage (the TuSimple sample is 0.4-scale) is judged on frames of ours too.
``--sets kitti`` does the same on another camera: KITTI road's marked frames from
``clean/`` (training backgrounds, not an evaluation set), the view set up from them.

Writes results/rain_lanes[_LOOK].json and results/rain_lanes[_LOOK].png (accuracy against
rain intensity, a line per condition).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from clearlane.camera.calibration import Calibration
from clearlane.camera.profile import profile_from_road_points
from clearlane.derain.infer import Derainer, bundled_models
from clearlane.evaluate import evaluate_lanes
from clearlane.io.sources import iter_frames, read_image
from clearlane.io.writers import write_image
from clearlane.lanes.export import lanes_to_rows
from clearlane.pipeline import LanePipeline
from clearlane.rain.looks import LOOKS, night_sensor
from clearlane.rain.model import PRESETS, synthesize
from common import parse_args

DEFAULT_SCALE = LanePipeline.__dataclass_fields__["derain_scale"].default
AUTO = f"auto (x{DEFAULT_SCALE})"
HIGHWAY_POINTS = [[430, 715], [607, 545], [734, 545], [1022, 715]]


def udacity_labels(data: Path, root: Path, scale: float = 1.0) -> Path:
    """Write the Udacity frames and TuSimple-format reference labels (the detector's answer
    on the clean frame) under ``root``; ``scale`` resizes the frames first (0.4: small
    footage, as the TuSimple sample is, but our own frames)."""
    u = data / "udacity"
    frames = [(f"test_{p.stem}", read_image(p)) for p in sorted((u / "test_images").glob("*.jpg"))]
    for clip in sorted((u / "clips").glob("*.mp4")):
        frames += [(f.name, f.image) for f in iter_frames(clip) if f.index % 15 == 0]
    if scale != 1.0:
        frames = [
            (n, cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
            for n, im in frames
        ]
    return reference_labels(frames, "udacity", root, "udacity")


def kitti_labels(data: Path, root: Path) -> tuple[Path, object]:
    """KITTI road's marked-road frames of ``clean/`` (um_, umm_ of the commonest size,
    1024x309: a camera no profile of ours is for; uu_ has no markings), with the view set up
    from the frames themselves (``--camera auto``) and reference labels as
    :func:`udacity_labels`.
    Returns (labels, camera)."""
    from clearlane.camera.auto import estimate_camera

    paths = sorted((data / "clean" / "kitti_road").glob("um*_*.jpg"))
    frames = [(p.stem, read_image(p)) for p in paths]
    # one camera, one view: a few frames are a row taller
    shapes = [im.shape for _, im in frames]
    frames = [
        f for f, sh in zip(frames, shapes, strict=True) if sh == max(shapes, key=shapes.count)
    ]
    est = estimate_camera([im for _, im in frames])
    print(f"kitti: camera auto, confidence {est.confidence:.2f}", file=sys.stderr)
    return reference_labels(frames, est.profile, root, "kitti"), est.profile


def reference_labels(frames: list, camera, root: Path, tag: str) -> Path:
    """Write ``(name, image)`` frames and TuSimple-format labels of the detector's answer on
    each clean frame (``camera``'s view) under ``root``; frames with no answer are left out."""
    pipe = LanePipeline(camera, track=False)
    lines = []
    for name, img in frames:
        h, w = img.shape[:2]
        lanes = pipe.process(img)
        if not lanes.found:
            continue
        rows = np.arange(round(0.64 * h / 10) * 10, h, 10, dtype=float)
        pred = lanes_to_rows(lanes, pipe.detector_for((w, h)).mapper, rows, image_width=w)
        write_image(root / f"{name}.png", img)
        lines.append(
            json.dumps({"raw_file": f"{name}.png", "lanes": pred, "h_samples": rows.tolist()})
        )
    path = root / "labels.json"
    path.write_text("\n".join(lines) + "\n")
    print(f"{tag}: {len(lines)} of {len(frames)} frames have a clean reference", file=sys.stderr)
    return path


def conditions(models: list[str], quick: bool = False, auto_model=None):
    """(name, LanePipeline options) of every deraining condition."""
    out = [("rainy", {})]
    auto = {"derain": "auto", **({"derain_model": str(auto_model)} if auto_model else {})}
    if quick:
        name = Path(models[0]).stem
        return [*out, (f"{name} x{DEFAULT_SCALE}", {"derain": models[0]}), (AUTO, auto)]
    for m in models:
        if m != "rrbc_fast":  # the slow models at the default scale only
            out.append((f"{m} x{DEFAULT_SCALE}", {"derain": m}))
            continue
        out.append((f"{m}", {"derain": m, "derain_scale": 1.0}))
        out.append((f"{m} x0.7", {"derain": m, "derain_scale": 0.7}))
        out.append((f"{m} x0.5", {"derain": m, "derain_scale": 0.5}))
        out.append((f"{m} full", {"derain": m, "derain_region": "full", "derain_scale": 1.0}))
    out.append((AUTO, auto))
    return out


def at_night(light: float, noise: float):
    """(image, index) -> the image as a cheap camera records it at night, seeded by index."""

    def record(img: np.ndarray, i: int) -> np.ndarray:
        dark = night_sensor(img, np.random.default_rng(7919 + i), light=light, noise=noise)
        _, buf = cv2.imencode(".jpg", dark, [cv2.IMWRITE_JPEG_QUALITY, 60])
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)

    return record


def score_set(
    labels, root, camera, presets, seeds, models, derainers, conds, look, record=None
) -> dict:
    records = [json.loads(line) for line in Path(labels).read_text().splitlines() if line]
    clean_imgs = [read_image(Path(root) / r["raw_file"]) for r in records]
    n = len(records)
    table: dict[str, dict] = {}

    def evaluate(opts: dict, transform) -> dict:
        opts = dict(opts)
        if opts.get("derain") in derainers:
            opts["derain"] = derainers[opts["derain"]]
        # unrelated frames: each gets its own rain decision
        pipe = LanePipeline(camera, track=False, **{"rain_every": 1, **opts})
        t0 = time.perf_counter()
        ev = evaluate_lanes(labels, root, pipe, transform=transform)
        s = ev.summary()
        return {
            "ego_accuracy": s["ego_lanes"]["accuracy"],
            "all_accuracy": s["all_lanes"]["accuracy"],
            "found_rate": s["found_rate"],
            "derained_rate": s["derained_rate"],
            "psnr_y_db": s["psnr_y_db"],
            "s_per_frame": (time.perf_counter() - t0) / ev.frames,
        }

    # every condition on the clean frames too: what deraining costs when it is dry
    table["clean"] = {"none": evaluate({}, record)}
    for name, opts in conds[1:]:
        table["clean"][name] = evaluate(opts, record)
    for preset in presets:
        row = {}
        for seed in seeds:
            cache = {
                i: synthesize(img, preset, look=look, seed=seed + i).rainy
                for i, img in enumerate(clean_imgs)
            }
            if record is not None:
                cache = {i: record(img, i) for i, img in cache.items()}

            def transform(img, i, cache=cache):
                return cache[i]

            for name, opts in conds:
                r = evaluate(opts, transform)
                row.setdefault(name, []).append(r)
        table[preset] = {
            name: {k: float(np.mean([r[k] for r in rs])) for k in rs[0]} for name, rs in row.items()
        }
        print(
            f"  {preset:<9} "
            + "  ".join(f"{k} {v['ego_accuracy']:.3f}" for k, v in table[preset].items()),
            file=sys.stderr,
        )
    return {"frames": n, "seeds": list(seeds), "table": table}


def camera_of(kind: str, profile: str, labels: Path, root: Path):
    """The bundled ``profile``, or with ``kind == "auto"`` the view estimated from up to 12
    of the labelled frames (never their labels), as ``clearlane eval lanes --camera auto``."""
    if kind != "auto":
        return profile
    from clearlane.camera.auto import estimate_camera
    from clearlane.evaluate import label_images

    est = estimate_camera(next(iter(label_images(labels, root, limit=12).values())))
    print(f"  camera auto: confidence {est.confidence:.2f}", file=sys.stderr)
    return est.profile


def highway_profile(data: Path):
    cal = Calibration.ideal((1436, 720), focal_px=1000.0)
    return profile_from_road_points(
        cal,
        np.array(HIGHWAY_POINTS, float),
        name="rainy_highway",
        notes={"source": "ideal pinhole, focal 1000 px ASSUMED; road points from frame 40"},
    )


def real_rain(data: Path, derainers: dict) -> dict:
    clip = data / "real-rain" / "rainy_highway.mp4"
    frames = list(iter_frames(clip))
    prof = highway_profile(data)
    out = {}
    for name, opts in [
        ("none", {}),
        # the slow models take ~1 s a frame here: the labelled sets only
        *[(m, {"derain": m}) for m in derainers if m == "rrbc_fast"],
        ("auto", {"derain": "auto"}),
    ]:
        if opts.get("derain") in derainers:
            opts = {**opts, "derain": derainers[opts["derain"]]}
        pipe = LanePipeline(prof, **opts)
        res = [r.lanes for r in pipe.run(frames)]
        found = [r.found for r in res]
        offs = np.array([r.offset_m if r.found else np.nan for r in res])
        d = np.abs(np.diff(offs))
        d = d[np.isfinite(d)] * 100
        out[name] = {
            "found_rate": float(np.mean(found)),
            "confidence": float(np.mean([r.confidence for r in res])),
            "jitter_cm_median": float(np.median(d)) if d.size else None,
            "jitter_cm_p95": float(np.percentile(d, 95)) if d.size else None,
            "derained_rate": float(np.mean([r.derained for r in res])),
        }
        print(f"  highway {name:<12} {out[name]}", file=sys.stderr)
    return {"frames": len(frames), "conditions": out}


def plot(path: Path, sets: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sets), figsize=(6 * len(sets), 4.2), dpi=110)
    axes = np.atleast_1d(axes)
    for ax, (name, res) in zip(axes, sets.items()):
        table = res["table"]
        levels = [k for k in table if k != "clean"]
        conds = list(table[levels[0]])
        for c in conds:
            dry = table["clean"].get(c, table["clean"]["none"])["ego_accuracy"]
            ys = [dry] + [table[lv][c]["ego_accuracy"] for lv in levels]
            ax.plot(range(len(ys)), ys, "o-", label=c, lw=1.5)
        ax.set_xticks(range(len(levels) + 1), ["clean", *levels])
        ax.set_ylabel("ego-lane accuracy")
        ax.set_title(f"{name} ({res['frames']} frames x {len(res['seeds'])} seeds)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    def extra(ap):
        ap.add_argument("--look", default="streaks", choices=["streaks", *LOOKS])
        ap.add_argument("--quick", action="store_true", help="3 conditions, 3 seeds, no clip")
        ap.add_argument("--auto-model", help="the model auto uses (default: the bundled one)")
        ap.add_argument(
            "--camera",
            choices=["profile", "auto"],
            default="profile",
            help="the hand-made profiles, or the view set up from each set's own frames "
            "(what a user without a profile gets)",
        )
        ap.add_argument(
            "--sets",
            nargs="+",
            choices=["tusimple", "udacity", "kitti"],
            default=["tusimple", "udacity"],
            help="udacity and kitti: frames of ours only, a validation that never reads an "
            "evaluation set (for choosing between models); kitti: KITTI road's marked "
            "frames of clean/ under a view set up from them (another camera, 1024x309)",
        )
        ap.add_argument(
            "--udacity-scale",
            type=float,
            default=1.0,
            help="resize the Udacity frames by this first (0.4: small footage)",
        )
        ap.add_argument(
            "--night",
            metavar="LIGHT,NOISE",
            help="record every frame at night: this share of its light, this many grey "
            "levels of noise, JPEG 60 (e.g. 0.15,4)",
        )

    args = parse_args(__doc__, repeats=1, models=True, extra=extra)
    data = args.data
    if not (data / "tusimple").is_dir():
        sys.exit(f"{data}: shared data not found (pass --data)")
    models = args.models or list(bundled_models())
    # as the pipeline builds a named model: one pass (the heavy-rain pass is auto's)
    derainers = {m: Derainer(m) for m in models}
    seeds = [100 * k for k in range(3 if args.quick else 9)]
    levels = list(PRESETS) if args.look == "streaks" else list(LOOKS[args.look].PRESETS)
    conds = conditions(models, args.quick, args.auto_model)
    record = None
    if args.night:
        light, noise = (float(v) for v in args.night.split(","))
        record = at_night(light, noise)
        first = models[0]
        derainers[f"{first}@unlifted"] = Derainer(first, lift_dark=False)
        conds.insert(
            2, (f"{Path(first).stem} x{DEFAULT_SCALE} unlifted", {"derain": f"{first}@unlifted"})
        )
    result: dict = {
        "models": models,
        "look": args.look,
        "auto_model": args.auto_model,
        "camera": args.camera,
        "night": args.night,
    }
    result["udacity_scale"] = args.udacity_scale
    tu_root = data / "tusimple" / "sample512"
    if "tusimple" in args.sets:
        print("tusimple", file=sys.stderr)
        result["tusimple"] = score_set(
            tu_root / "label_data.json",
            tu_root,
            camera_of(args.camera, "tusimple", tu_root / "label_data.json", tu_root),
            levels,
            seeds,
            models,
            derainers,
            conds,
            args.look,
            record,
        )

    def udacity_set(root: Path):
        labels = udacity_labels(data, root, args.udacity_scale)
        return labels, camera_of(args.camera, "udacity", labels, root)

    # our own frames: labels written under a scratch folder, one seed
    for name, labelled in (("udacity", udacity_set), ("kitti", lambda r: kitti_labels(data, r))):
        if name not in args.sets:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            labels, camera = labelled(Path(tmp))
            print(name, file=sys.stderr)
            result[name] = score_set(
                labels, tmp, camera, levels, seeds[:1], models, derainers, conds, args.look, record
            )
    if not args.quick:
        print("real rain", file=sys.stderr)
        result["real_rain"] = real_rain(data, derainers)

    sets = [k for k in ("tusimple", "udacity", "kitti") if k in result]
    goals = {}
    for name in sets:
        t = result[name]["table"]
        clean, rainy = t["clean"]["none"]["ego_accuracy"], t["heavy"]["rainy"]["ego_accuracy"]
        lost = clean - rainy
        for c in t["heavy"]:
            if c == "rainy":
                continue
            won = t["heavy"][c]["ego_accuracy"] - rainy
            goals[f"{name} heavy: {c} wins back (share of the loss)"] = (
                won / lost if lost > 1e-9 else None
            )
        goals[f"{name} clean: auto accuracy change"] = (
            t["clean"][AUTO]["ego_accuracy"] - t["clean"]["none"]["ego_accuracy"]
        )
    result["goals"] = goals
    args.out.mkdir(parents=True, exist_ok=True)
    stem = (
        "rain_lanes"
        if args.look == "streaks" and not args.quick
        else (f"rain_lanes_{args.look}" + ("_quick" if args.quick else ""))
    ) + ("_camera_auto" if args.camera == "auto" else "")
    stem += "" if args.udacity_scale == 1.0 else f"_udacity_x{args.udacity_scale:g}"
    stem += f"_night_{args.night.replace(',', '_')}" if args.night else ""
    stem += "" if sets == ["tusimple", "udacity"] else "_" + "_".join(sets) + "_only"
    (args.out / f"{stem}.json").write_text(json.dumps(result, indent=2))
    plot(args.out / f"{stem}.png", {k: result[k] for k in sets})

    for name in sets:
        t = result[name]["table"]
        print(f"\n## {name}: ego-lane accuracy / found rate / PSNR-Y (dB) of the detector's input")
        conds = list(t["heavy"])
        print(f"{'':<10}" + "".join(f"{c:>22}" for c in conds))
        for level in t:
            cells = []
            for c in conds:
                r = t[level].get(c) or (t[level].get("none") if c == "rainy" else None)
                if r is None:
                    cells.append(f"{'-':>22}")
                    continue
                p = "-" if r["psnr_y_db"] is None else f"{r['psnr_y_db']:.1f}"
                cells.append(f"{r['ego_accuracy']:.3f}/{r['found_rate']:.2f}/{p:>5}".rjust(22))
            print(f"{level:<10}" + "".join(cells))
    if "real_rain" in result:
        print("\n## real rain (rainy_highway.mp4, tracked)")
        for k, v in result["real_rain"]["conditions"].items():
            print(
                f"{k:<12} found {v['found_rate']:.3f}  conf {v['confidence']:.3f}  jitter "
                f"{v['jitter_cm_median']:.2f}/{v['jitter_cm_p95']:.2f} cm  "
                f"derained {v['derained_rate']:.2f}"
            )
    print("\n## goals")
    for k, v in goals.items():
        print(f"{k}: {'n/a' if v is None else f'{v:.3f}'}")
    print(f"\nresults: {args.out / (stem + '.json')}, plot {args.out / (stem + '.png')}")


if __name__ == "__main__":
    main()
