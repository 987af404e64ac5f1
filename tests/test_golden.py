"""A stored result for the bundled frames: a change to the detector that moves a line shows
here first. Regenerate deliberately, saying why in the commit, with
``python tests/test_golden.py``; never to make a failing test pass."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import clearlane as cl

PATH = Path(__file__).parent / "golden_frames.json"
GOLDEN = json.loads(PATH.read_text()) if PATH.exists() else {}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_bundled_frames_give_the_stored_lanes(name):
    want = GOLDEN[name]
    lanes = cl.LanePipeline("udacity", track=False).process(
        cl.read_image(cl.sample("frames") / name)
    )
    assert lanes.found == want["found"]
    ys = np.linspace(0, 479, 9)
    for side in ("left", "right"):
        got = np.polyval(getattr(lanes, side).coeffs, ys)
        # within a bird's-eye pixel (2.3 cm) everywhere along the view
        assert np.abs(got - np.polyval(want[side], ys)).max() < 1.0, side
    assert lanes.width_m == pytest.approx(want["width_m"], abs=0.02)
    assert lanes.offset_m == pytest.approx(want["offset_m"], abs=0.02)


if __name__ == "__main__":
    pipe = cl.LanePipeline("udacity", track=False)
    record = {}
    for p in sorted(cl.sample("frames").glob("*.jpg")):
        ln = pipe.process(cl.read_image(p))
        record[p.name] = {
            "found": ln.found,
            "left": [float(v) for v in ln.left.coeffs],
            "right": [float(v) for v in ln.right.coeffs],
            "width_m": ln.width_m,
            "offset_m": ln.offset_m,
        }
    PATH.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {PATH}")
