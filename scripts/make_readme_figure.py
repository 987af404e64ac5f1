"""The README's picture: one bundled frame with synthetic rain | derained | lanes.

    python scripts/make_readme_figure.py [-o docs/images/rainy_derained_lanes.jpg]

Rain: the chapter's heavy streaks, seed 0, on the bundled Udacity frame test5.jpg; the
pipeline is `clearlane run`'s default on it (the Udacity profile, rrbc_fast on the road box).
"""

from __future__ import annotations

import argparse
from importlib import resources
from pathlib import Path

import cv2

import clearlane as cl
from clearlane.viz.annotate import side_by_side


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "-o", "--output", type=Path, default=Path("docs/images/rainy_derained_lanes.jpg")
    )
    args = ap.parse_args()
    frame = cl.read_image(
        resources.files("clearlane") / "data" / "samples" / "frames" / "test5.jpg"
    )
    rainy = cl.synthesize(frame, "heavy", seed=0).rainy
    pipe = cl.LanePipeline("udacity", track=False, derain="rrbc_fast")
    lanes, derained = pipe.process_frame(rainy)
    seen = derained if derained is not None else rainy
    img = side_by_side(
        [rainy, seen, cl.annotate(seen, lanes)], ["rainy", "derained", "lanes"], height_px=300
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.output), img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    print(f"{args.output}: {img.shape[1]}x{img.shape[0]}")


if __name__ == "__main__":
    main()
