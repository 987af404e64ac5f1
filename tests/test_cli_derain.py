"""`clearlane derain`, `train` and `export` end to end."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from clearlane.derain.infer import bundled_models
from test_cli import assert_one_line_error, run, run_here


@pytest.fixture(scope="module", autouse=True)
def _weights():
    if "rrbc_fast" not in bundled_models():
        pytest.skip("no bundled rrbc_fast weights")


def test_derain_folder_keeps_names_and_sizes(samples, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    img = cv2.resize(cv2.imread(str(samples / "frames" / "test2.jpg")), (320, 180))
    cv2.imwrite(str(src / "a.png"), img)
    cv2.imwrite(str(src / "g.png"), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    res = run("derain", str(src), "-o", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    assert "with rrbc_fast_s2.onnx" in res.stdout  # derain's default (derain_io.QUALITY_MODEL)
    a = cv2.imread(str(tmp_path / "out" / "a.png"), cv2.IMREAD_UNCHANGED)
    g = cv2.imread(str(tmp_path / "out" / "g.png"), cv2.IMREAD_UNCHANGED)
    assert a.shape == img.shape and g.shape == img.shape[:2]
    # the record a paper needs beside the images: model, weights hash, settings, time
    from clearlane.derain.infer import file_sha256

    rec = json.loads((tmp_path / "out" / "derain_params.json").read_text())
    assert rec["model"] == "rrbc_fast_s2.onnx" and rec["frames"] == 2
    assert rec["model_sha256"] == file_sha256(bundled_models()["rrbc_fast_s2"])
    assert rec["settings"]["flip_average"] is True and rec["seconds_per_frame"] > 0
    # a dry frame stays under the heavy-rain gate: --one-pass gives the same pixels
    res = run("derain", str(src / "a.png"), "-o", str(tmp_path / "one"), "--one-pass")
    assert res.returncode == 0, res.stderr
    assert np.array_equal(cv2.imread(str(tmp_path / "one" / "a.png")), a)


def test_large_images_are_derained_shrunk_unless_told(samples, tmp_path):
    """Rain drawn to a 2560 px frame's scale is twice as large in pixels as any the models
    trained on: ``--scale auto`` (the default) runs the network at 1280 px and says so."""
    img = cv2.imread(str(samples / "frames" / "test2.jpg"))
    big = cv2.resize(img, (2560, 1440), interpolation=cv2.INTER_CUBIC)
    cv2.imwrite(str(tmp_path / "big.png"), big)
    res = run("derain", str(tmp_path / "big.png"), "-o", str(tmp_path / "auto"))
    assert res.returncode == 0, res.stderr
    assert "1 image over 1280 px derained at 0.5 of their size" in res.stderr
    res = run("derain", str(tmp_path / "big.png"), "-o", str(tmp_path / "one"), "--scale", "1")
    assert res.returncode == 0, res.stderr
    assert "over 1280" not in res.stderr
    auto, full = (cv2.imread(str(tmp_path / d / "big.png")) for d in ("auto", "one"))
    assert auto.shape == full.shape == big.shape and not np.array_equal(auto, full)
    assert_one_line_error(
        run_here("derain", str(tmp_path / "big.png"), "-o", str(tmp_path / "x"), "--scale", "2"),
        "--scale 2",
    )


def test_derain_skips_a_folders_unreadable_image_and_writes_one_image_where_named(
    samples, tmp_path
):
    src = tmp_path / "in"
    src.mkdir()
    img = cv2.resize(cv2.imread(str(samples / "frames" / "test2.jpg")), (160, 90))
    cv2.imwrite(str(src / "a.jpg"), img)
    (src / "b.jpg").write_bytes(b"not a jpeg")
    cv2.imwrite(str(src / "c.jpg"), img)
    res = run("derain", str(src), "-o", str(tmp_path / "out"), "--one-pass", "--no-flip-average")
    assert res.returncode == 0, res.stderr
    assert "2 images derained" in res.stdout
    assert "1 image skipped: b.jpg (unreadable)" in res.stderr and "written as PNG" in res.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "a.png",
        "c.png",
        "derain_params.json",
    ]
    # --max-frames counts the images derained, not the files (the first 2 held 1 readable)
    res = run("derain", str(src), "-o", str(tmp_path / "two"), "--one-pass", "--max-frames", "2")
    assert res.returncode == 0 and "2 images derained" in res.stdout, res.stderr
    named = tmp_path / "named.jpg"
    res = run("derain", str(src / "a.jpg"), "-o", str(named), "--one-pass", "--no-flip-average")
    assert res.returncode == 0, res.stderr
    assert "1 image derained" in res.stdout
    assert named.is_file() and cv2.imread(str(named)).shape == img.shape  # a file, not a folder


def test_derain_video(samples, tmp_path):
    import av

    clip = tmp_path / "c.mp4"
    with av.open(str(samples / "udacity_clip.mp4")) as c, av.open(str(clip), "w") as o:
        s = o.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = 320, 180, "yuv420p"
        for i, f in enumerate(c.decode(video=0)):
            if i == 5:
                break
            for p in s.encode(f.reformat(320, 180)):
                o.mux(p)
        for p in s.encode():
            o.mux(p)
    res = run("derain", str(clip), "-o", str(tmp_path / "v"))
    assert res.returncode == 0, res.stderr
    with av.open(str(tmp_path / "v" / "derained.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == 5
    # a quick look at a long clip, as run and detect allow, and not called truncated
    res = run("derain", str(clip), "-o", str(tmp_path / "q"), "--max-frames", "2")
    assert res.returncode == 0 and "2 frames derained" in res.stdout, res.stderr
    assert "truncated" not in res.stderr
    with av.open(str(tmp_path / "q" / "derained.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == 2
    # a .mp4 named is the video itself (it was a folder of that name)
    res = run("derain", str(clip), "-o", str(tmp_path / "named.mp4"), "--max-frames", "2")
    assert res.returncode == 0 and (tmp_path / "named.mp4").is_file(), res.stderr
    with av.open(str(tmp_path / "named.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == 2


def test_derain_bad_model_and_input(tmp_path, samples):
    assert_one_line_error(
        run_here(
            "derain", str(samples / "frames"), "-o", str(tmp_path / "o"), "--model", "rrbc_nope"
        ),
        "unknown model",
        "rrbc_fast",
    )
    (tmp_path / "x.png").write_bytes(b"nope")
    assert_one_line_error(
        run_here("derain", str(tmp_path / "x.png"), "-o", str(tmp_path / "o")), "x.png"
    )


def test_train_then_export_then_derain(tmp_path, samples):
    pytest.importorskip("torch")
    run_dir = tmp_path / "run"
    res = run(
        "train",
        "--data",
        str(samples / "frames"),
        "--variant",
        "rrbc_fast",
        "--out",
        str(run_dir),
        "--steps",
        "6",
        "--batch",
        "2",
        "--patch",
        "48",
        "--val-every",
        "3",
    )
    assert res.returncode == 0, res.stderr
    for f in ("last.pt", "best.pt", "curve.csv", "curve.png", "config.json"):
        assert (run_dir / f).exists(), f
    rows = (run_dir / "curve.csv").read_text().splitlines()
    assert len(rows) == 3
    # six steps rarely beat the rainy input; when they do not, the terminal says so
    cols = rows[0].split(",")
    best = max(float(r.split(",")[cols.index("val_psnr")]) for r in rows[1:])
    given = float(rows[-1].split(",")[cols.index("val_input_psnr")])
    assert ("worse than its rainy input" in res.stderr) == (best <= given)
    onnx = tmp_path / "m.onnx"
    res = run("export", str(run_dir / "best.pt"), "-o", str(onnx))
    assert res.returncode == 0, res.stderr
    img = np.random.default_rng(0).integers(0, 256, (50, 70, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "r.png"), img)
    res = run("derain", str(tmp_path / "r.png"), "-o", str(tmp_path / "d"), "--model", str(onnx))
    assert res.returncode == 0, res.stderr
    assert cv2.imread(str(tmp_path / "d" / "r.png")).shape == img.shape
    meta = json.loads(onnx.with_suffix(".json").read_text())
    # the mix is the default, and the sources travel with the weights
    assert meta["train_config"]["mix"] is True
    assert meta["sources"][0]["path"] == str(samples / "frames")
    assert "MIT" in next(iter(meta["sources"][0]["licences"]))


def cli(*args: str):
    """:func:`~test_cli.run_here` with PyTorch's thread count put back (train sets it): seven
    subprocesses here each paid 3 s to import PyTorch. ``test_train_then_export_then_derain``
    runs the CLI as users do."""
    import torch

    threads = torch.get_num_threads()
    try:
        return run_here(*args)
    finally:
        torch.set_num_threads(threads)


def test_train_warm_starts_from_an_exported_model_and_excludes_looks(tmp_path, samples):
    pytest.importorskip("torch")
    from clearlane.derain.infer import bundled_models

    res = cli(
        "train",
        "--data",
        str(samples / "frames"),
        "-o",
        str(tmp_path / "r"),
        "--steps",
        "2",
        "--batch",
        "2",
        "--patch",
        "48",
        "--val-every",
        "2",
        "--threads",
        "1",
        "--init",
        str(bundled_models()["rrbc_fast"]),
        "--exclude-look",
        "texture",
    )
    assert res.returncode == 0, res.stderr
    cfg = json.loads((tmp_path / "r" / "config.json").read_text())
    assert cfg["exclude_looks"] == ["texture"] and cfg["init"].endswith("rrbc_fast.onnx")
    curve = (tmp_path / "r" / "curve.csv").read_text().splitlines()
    # warm: after two small steps the shipped weights already beat the rainy input
    row = dict(zip(curve[0].split(","), curve[1].split(",")))
    assert float(row["val_psnr"]) > float(row["val_input_psnr"])
    # a run warm-started from that checkpoint counts every step behind it on export
    small = ["--batch", "2", "--patch", "48", "--val-every", "2", "--threads", "1", "--steps", "2"]
    res = cli(
        "train",
        "--data",
        str(samples / "frames"),
        "-o",
        str(tmp_path / "r2"),
        *small,
        "--init",
        str(tmp_path / "r" / "best.pt"),
    )
    assert res.returncode == 0, res.stderr
    narrow = (tmp_path / "r2" / "curve.csv").read_text().splitlines()
    narrow_val = float(dict(zip(narrow[0].split(","), narrow[1].split(",")))["val_psnr"])
    res = cli("export", str(tmp_path / "r2" / "best.pt"), "-o", str(tmp_path / "m.onnx"))
    assert res.returncode == 0, res.stderr
    meta = json.loads((tmp_path / "m.json").read_text())
    shipped = json.loads(bundled_models()["rrbc_fast"].with_suffix(".json").read_text())
    assert meta["warm_start"]["trained_steps"] == shipped["trained_steps"] + 2
    assert meta["trained_steps"] == shipped["trained_steps"] + 4
    # resumed (no --init needed) to 4 steps, it still counts the steps it began from
    small[-1] = "4"
    res = cli(
        "train", "--data", str(samples / "frames"), "-o", str(tmp_path / "r2"), *small, "--resume"
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "r2" / "config.json").read_text())["init"].endswith("best.pt")
    res = cli("export", str(tmp_path / "r2" / "last.pt"), "-o", str(tmp_path / "m2.onnx"))
    assert res.returncode == 0, res.stderr
    meta = json.loads((tmp_path / "m2.json").read_text())
    assert meta["warm_start"]["trained_steps"] == shipped["trained_steps"] + 2
    assert meta["trained_steps"] == shipped["trained_steps"] + 6
    # a wider model of the same kind starts from that checkpoint as the same function: two
    # steps as r2's, it validates as r2 did (Adam moves the new channels' zero weights by
    # about lr at once: 0.07 dB here; weights not carried over, or random where they should
    # be zero, are dB away)
    res = cli(
        "train",
        "--data",
        str(samples / "frames"),
        "-o",
        str(tmp_path / "w"),
        *small[:-1],
        "2",
        "--channels",
        "16",
        "--init",
        str(tmp_path / "r" / "best.pt"),
    )
    assert res.returncode == 0, res.stderr
    curve = (tmp_path / "w" / "curve.csv").read_text().splitlines()
    row = dict(zip(curve[0].split(","), curve[1].split(",")))
    assert abs(float(row["val_psnr"]) - narrow_val) < 0.25
    res = cli("export", str(tmp_path / "w" / "last.pt"), "-o", str(tmp_path / "w.onnx"))
    assert res.returncode == 0, res.stderr
    meta = json.loads((tmp_path / "w.json").read_text())
    assert meta["config"]["channels"] == 16
    assert meta["warm_start"]["widened_from_channels"] == 12


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--exclude-look", "hail"], "unknown rain look"),
        (["--init", "nowhere.onnx"], "no such model file"),
    ],
)
def test_train_refuses_bad_options_and_leaves_no_folder(tmp_path, samples, args, needle):
    pytest.importorskip("torch")
    out = tmp_path / "r"
    res = run_here("train", "--data", str(samples / "frames"), "-o", str(out), *args)
    assert_one_line_error(res, needle)
    assert not out.exists()


def test_train_refuses_an_empty_or_unreadable_background_folder(tmp_path):
    pytest.importorskip("torch")
    (tmp_path / "empty").mkdir()
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "a.jpg").write_bytes(b"junk")
    for folder, needle in (("empty", "no images"), ("bad", "a.jpg")):
        out = tmp_path / f"r_{folder}"
        res = run_here("train", "--data", str(tmp_path / folder), "-o", str(out))
        assert_one_line_error(res, needle)
        assert not out.exists()


def test_train_refuses_missing_data(tmp_path):
    pytest.importorskip("torch")
    assert_one_line_error(
        run_here("train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "r")),
        "no such file",
    )


def test_an_odd_sized_video_is_derained_at_even_sides_and_says_so(tmp_path):
    import av

    clip = tmp_path / "odd.mkv"  # lossless FFV1 keeps odd sides (OpenCV's writers round them)
    with av.open(str(clip), "w") as o:
        s = o.add_stream("ffv1", rate=10)
        s.width, s.height, s.pix_fmt = 129, 73, "bgr0"
        for k in range(3):
            img = np.full((73, 129, 3), 60 + 40 * k, np.uint8)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                o.mux(p)
        for p in s.encode():
            o.mux(p)
    res = run("derain", str(clip), "-o", str(tmp_path / "v"))
    assert res.returncode == 0, res.stderr
    assert "note: video written at 128x72 (input 129x73)" in res.stderr

    with av.open(str(tmp_path / "v" / "derained.mp4")) as c:
        s = c.streams.video[0]
        assert (s.width, s.height) == (128, 72)


def test_a_clips_audio_is_said_to_be_dropped(tmp_path):
    import av

    clip = tmp_path / "talk.mp4"
    with av.open(str(clip), "w") as o:
        v = o.add_stream("libx264", rate=10)
        v.width, v.height, v.pix_fmt = 128, 72, "yuv420p"
        a = o.add_stream("aac", rate=16000)
        for k in range(3):
            img = np.full((72, 128, 3), 60 + 40 * k, np.uint8)
            for p in v.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                o.mux(p)
        sound = av.AudioFrame.from_ndarray(
            np.zeros((1, 1600), np.float32), format="fltp", layout="mono"
        )
        sound.sample_rate = 16000
        for p in a.encode(sound):
            o.mux(p)
        for s in (v, a):
            for p in s.encode():
                o.mux(p)
    res = run("derain", str(clip), "-o", str(tmp_path / "v"))
    assert res.returncode == 0, res.stderr
    assert "note: the input's audio is not kept" in res.stderr
    res = run("derain", str(tmp_path / "v" / "derained.mp4"), "-o", str(tmp_path / "w"))
    assert res.returncode == 0 and "audio" not in res.stderr  # no audio: nothing to say


def test_derain_takes_a_veil_out_and_says_so(tmp_path):
    # the network leaves Eq. 7's veil; derain then takes out what no dry scene shows
    from clearlane.rain.model import synthesize
    from synthetic import veiled, veiled_scene

    fog = np.round(veiled(veiled_scene(), 0.45) * 255).astype(np.uint8)
    img = tmp_path / "rain.png"
    cv2.imwrite(str(img), synthesize(fog, "moderate", look="texture", seed=0).rainy)
    res = run("derain", str(img), "-o", str(tmp_path / "v"))
    # named, so that a user can look at what changed
    assert res.returncode == 0 and "veil of rain taken out of 1 image: rain.png (" in res.stderr
    res = run("derain", str(img), "-o", str(tmp_path / "n"), "--no-veil")
    assert res.returncode == 0 and "veil" not in res.stderr, res.stderr
    kept, taken = (cv2.imread(str(tmp_path / d / "rain.png")) for d in ("n", "v"))
    assert taken.min() < kept.min()  # the lift is gone
    # fog without rain (the network takes nothing out) is left as it is, as a bright dry
    # scene is (a judge's P1 photographs lost 17-19 dB to the veil step)
    cv2.imwrite(str(tmp_path / "fog.png"), fog)
    res = run("derain", str(tmp_path / "fog.png"), "-o", str(tmp_path / "f"))
    assert res.returncode == 0 and "veil" not in res.stderr, res.stderr


def test_an_evaluation_set_given_as_training_data_is_named():
    # train took Rain100H's clean images without a word, though its help says never
    from clearlane.cli import evaluation_set

    assert evaluation_set("/data/rain/rain100h/clean") == "Rain100H"
    assert evaluation_set("/data/Rain_12") == "Rain12"
    assert evaluation_set("/data/TuSimple/clips") == "TuSimple"
    assert evaluation_set("/work/shared/data/clean/kitti_road") is None
    assert evaluation_set("/data/rain100h_like_mine.png") is None


def test_one_image_written_as_jpeg_says_what_jpeg_cannot_hold(tmp_path):
    # its alpha and 16 bits were dropped without a word (and OpenCV warned on its own)
    bgra = np.dstack([np.full((40, 60, 3), 100, np.uint8), np.full((40, 60), 50, np.uint8)])
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    res = run("derain", str(tmp_path / "a.png"), "-o", str(tmp_path / "a.jpg"), "--one-pass")
    assert res.returncode == 0 and "8-bit JPEG (uint8, 4 channels in)" in res.stderr
    assert cv2.imread(str(tmp_path / "a.jpg")).shape == (40, 60, 3)
    res = run("derain", str(tmp_path / "a.png"), "-o", str(tmp_path / "b.png"), "--one-pass")
    assert res.returncode == 0 and "JPEG" not in res.stderr
