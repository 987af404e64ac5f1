import numpy as np

from clearlane.derain.config import TrainConfig
from clearlane.derain.train import split_frames, training_pairs, validation_pairs


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (140, 180, 3), dtype=np.uint8) for _ in range(n)]


def test_the_held_out_frames_depend_on_the_seed_only_and_never_train():
    frames = _frames(20)
    ids = {id(f): k for k, f in enumerate(frames)}
    train, val = split_frames(TrainConfig(seed=1, val_fraction=0.2), frames)
    assert len(val) == 4 and len(train) == 16
    assert not {id(f) for f in train} & {id(f) for f in val}
    again = split_frames(TrainConfig(seed=1, val_fraction=0.2, patch_px=128, steps=9), frames)[1]
    assert [ids[id(f)] for f in again] == [ids[id(f)] for f in val]
    other = split_frames(TrainConfig(seed=2, val_fraction=0.2), frames)[1]
    assert [ids[id(f)] for f in other] != [ids[id(f)] for f in val]


def test_validation_crops_are_fixed_and_can_be_drawn_larger():
    cfg = TrainConfig(seed=1, val_items=3, patch_px=64)
    val = _frames(3)
    a, b = validation_pairs(cfg, val), validation_pairs(cfg, val)
    assert len(a) == 3
    for k in range(3):
        assert a[k]["rainy"].shape == (64, 64, 3)
        assert np.array_equal(a[k]["rainy"], b[k]["rainy"])  # the same set every time
    big = validation_pairs(cfg, val, patch_px=128)
    assert big[0]["rainy"].shape == (128, 128, 3)


def test_the_validation_draws_the_runs_downpours_and_a_share_is_checked():
    import pytest

    from clearlane.errors import ClearlaneError

    val = _frames(3)
    base = dict(seed=1, val_items=6, patch_px=64, mix=True, looks=("texture",))
    plain = validation_pairs(TrainConfig(**base), val)
    again = validation_pairs(TrainConfig(**base, downpour=0.0), val)
    heavy = validation_pairs(TrainConfig(**base, downpour=1.0), val)

    def lift(pairs, k):
        return float(
            pairs[k]["rainy"].astype(float).mean() - pairs[k]["clean"].astype(float).mean()
        )

    assert all(np.array_equal(plain[k]["rainy"], again[k]["rainy"]) for k in range(6))
    assert np.mean([lift(heavy, k) for k in range(6)]) > np.mean([lift(plain, k) for k in range(6)])
    with pytest.raises(ClearlaneError, match=r"--downpour 1\.5"):
        TrainConfig(downpour=1.5)


def test_a_draw_seed_gives_fresh_rain_over_the_same_held_out_frames():
    import pytest

    from clearlane.errors import ClearlaneError

    frames = _frames(10)
    base = dict(seed=1, val_fraction=0.2, steps=2, batch=2, patch_px=48)
    plain, fresh = TrainConfig(**base), TrainConfig(**base, draw_seed=7)
    assert [id(f) for f in split_frames(plain, frames)[1]] == [
        id(f) for f in split_frames(fresh, frames)[1]
    ]
    train = split_frames(plain, frames)[0]
    (a, order_a), (b, order_b) = training_pairs(plain, train), training_pairs(fresh, train)
    same, _ = training_pairs(TrainConfig(**base, draw_seed=1), train)
    assert sorted(order_a) == sorted(order_b) == list(range(4))
    assert all(np.array_equal(a[k]["rainy"], same[k]["rainy"]) for k in range(4))
    assert not any(np.array_equal(a[k]["rainy"], b[k]["rainy"]) for k in range(4))
    for bad in (-1, True):
        with pytest.raises(ClearlaneError, match=f"--draw-seed {bad}"):
            TrainConfig(draw_seed=bad)
