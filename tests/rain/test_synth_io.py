from __future__ import annotations

import json

import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.evaluate import rain_transform
from clearlane.io.sources import read_image
from clearlane.io.writers import write_image
from clearlane.rain.synth_io import synthesize_path


def road(seed):
    rng = np.random.default_rng(seed)
    return (rng.integers(60, 120, (48, 64, 3))).astype(np.uint8)


def test_a_tree_is_copied_with_rain_at_the_same_paths_and_formats(tmp_path):
    # the TuSimple layout: clips/<date>/<clip>/<n>.jpg, which a label file names
    src = tmp_path / "clips"
    names = ["0313-1/60/1.jpg", "0313-1/60/2.jpg", "0313-2/5/10.png", ".cache/x.jpg"]
    for k, name in enumerate(names):
        write_image(src / name, road(k))
    out = tmp_path / "rainy"
    info = synthesize_path(src, out, look="texture", preset="heavy", recursive=True, seed=3)
    assert info["frames"] == 3  # the hidden folder is no input
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.*"))
    assert written == ["0313-1/60/1.jpg", "0313-1/60/2.jpg", "0313-2/5/10.png", "rain_params.json"]
    record = json.loads((out / "rain_params.json").read_text())
    assert [f["name"] for f in record["frames"]] == names[:3]
    assert [f["seed"] for f in record["frames"]] == [3, 4, 5]
    for name in names[:3]:
        rainy, clean = read_image(out / name), read_image(src / name)
        assert rainy.shape == clean.shape and np.abs(rainy.astype(int) - clean).mean() > 1
    # with the layers, an image of each format under one stem keeps its own
    write_image(src / "0313-2" / "5" / "10.jpg", road(9))
    layers = tmp_path / "layers"
    synthesize_path(src, layers, recursive=True, save_layers=True)
    made = {p.name for p in (layers / "0313-2" / "5").iterdir()}
    assert {"10_rain.jpg", "10_rain.png", "10_clean.jpg", "10_clean.png"} <= made


def test_a_tree_refuses_an_output_inside_it_and_an_empty_tree(tmp_path):
    src = tmp_path / "clips"
    write_image(src / "a" / "1.png", road(0))
    with pytest.raises(ClearlaneError, match="inside the input tree"):
        synthesize_path(src, src / "rainy", recursive=True)
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(ClearlaneError, match="no images in it or under it"):
        synthesize_path(tmp_path / "empty", tmp_path / "o", recursive=True)


@pytest.mark.parametrize(
    "look, preset", [("streaks", "heavy"), ("texture", "downpour"), ("mix", "-")]
)
def test_scoring_rain_draws_the_look_asked_for(look, preset):
    image = road(1)
    add = rain_transform(preset, look=look, seed=2)
    a, b = add(image, 0), add(image, 1)
    assert a.shape == image.shape and a.dtype == np.uint8
    assert np.array_equal(a, rain_transform(preset, look=look, seed=2)(image, 0))  # seeded
    assert not np.array_equal(a, b)  # frame k draws seed + k
    assert not np.array_equal(a, image)


def test_scoring_rain_refuses_an_unknown_look_or_preset_at_once():
    with pytest.raises(ClearlaneError, match="unknown rain look 'hail'"):
        rain_transform("heavy", look="hail")
    with pytest.raises(ClearlaneError, match="unknown preset 'storm' for look 'texture'"):
        rain_transform("storm", look="texture")
