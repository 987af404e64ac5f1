"""`clearlane synth` and `clearlane eval derain` end to end, and their bad inputs."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from test_cli import assert_one_line_error, run, run_here


def test_synth_folder_is_reproducible_and_records_parameters(samples, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        res = run(
            "synth",
            str(samples / "frames"),
            "-o",
            str(out),
            "--preset",
            "heavy",
            "--seed",
            "7",
            "--save-layers",
        )
        assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in a.glob("*.png"))
    assert "test2.png" in names and "test2_rain.png" in names and "test2_clean.png" in names
    assert (a / "test2.png").read_bytes() == (b / "test2.png").read_bytes()
    rec = json.loads((a / "rain_params.json").read_text())
    assert rec["preset"] == "heavy" and rec["seed"] == 7
    assert rec["params"]["density"] == 20000
    rainy = cv2.imread(str(a / "test2.png"))
    clean = cv2.imread(str(samples / "frames" / "test2.jpg"))
    assert rainy.shape == clean.shape and not np.array_equal(rainy, clean)


def test_synth_video(rainy_clip_dir):
    # the shared clip is `synth udacity_clip.mp4 --preset heavy --angle -15`
    import av

    with av.open(str(rainy_clip_dir / "rainy.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == 60
    rec = json.loads((rainy_clip_dir / "rain_params.json").read_text())
    assert rec["params"]["angle_deg"] == -15 and len(rec["frames"]) == 60
    assert rec["preset"] == "heavy"


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--density", "-3"], ["density -3", "0..200000"]),
        (["--param", "depth_m=[0.6, 1e999]"], ["depth_m must be finite"]),
        (["--fog", "1.5"], ["fog"]),
        (["--preset", "drizzle"], ["light, moderate, heavy, storm"]),
        # every preset gave the same images: the mix draws its own
        (["--look", "mix", "--preset", "heavy"], ["--preset heavy", "draws its own"]),
    ],
)
def test_synth_refuses_bad_parameters(samples, tmp_path, args, needles):
    res = run_here("synth", str(samples / "frames"), "-o", str(tmp_path / "o"), *args)
    assert_one_line_error(res, *needles)


def test_synth_unreadable_input(tmp_path):
    (tmp_path / "x.jpg").write_bytes(b"nope")
    assert_one_line_error(
        run_here("synth", str(tmp_path / "x.jpg"), "-o", str(tmp_path / "o")), "x.jpg"
    )


def test_synth_skips_and_names_a_folders_unreadable_images(samples, tmp_path):
    """As run and derain do: a broken file in a folder stopped synth with nothing written."""
    from clearlane.rain.synth_io import synthesize_path

    src = tmp_path / "in"
    (src / "sub").mkdir(parents=True)
    frame = cv2.imread(str(samples / "frames" / "test2.jpg"))[::4, ::4]
    cv2.imwrite(str(src / "a.png"), frame)
    cv2.imwrite(str(src / "sub" / "b.jpg"), frame)
    (src / "broken.jpg").write_bytes(b"")
    (src / "sub" / "junk.png").write_bytes(b"nope")
    res = run_here("synth", str(src), "-o", str(tmp_path / "flat"))
    assert res.returncode == 0, res.stderr
    assert "1 image skipped: broken.jpg (unreadable)" in res.stderr
    assert [p.name for p in (tmp_path / "flat").glob("*.png")] == ["a.png"]
    rec = json.loads((tmp_path / "flat" / "rain_params.json").read_text())
    assert [u.split(":")[0] for u in rec["unreadable"]] == ["broken.jpg"]
    info = synthesize_path(src, tmp_path / "tree", recursive=True)
    assert info["frames"] == 2 and sorted(u.split(":")[0] for u in info["unreadable"]) == [
        "broken.jpg",
        "junk.png",
    ]
    assert (tmp_path / "tree" / "sub" / "b.jpg").is_file()
    (src / "sub" / "b.jpg").unlink()
    (src / "a.png").unlink()
    with pytest.raises(ClearlaneError, match="none of its images is readable"):
        synthesize_path(src, tmp_path / "none", recursive=True)
    assert not (tmp_path / "none").exists()


@pytest.fixture
def pairs(tmp_path):
    rng = np.random.default_rng(0)
    pred, gt = tmp_path / "pred", tmp_path / "gt"
    pred.mkdir()
    gt.mkdir()
    for i in range(3):
        clean = rng.integers(0, 256, (40, 48, 3), dtype=np.uint8)
        noisy = np.clip(clean + rng.normal(0, 8, clean.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(gt / f"{i}.png"), clean)
        cv2.imwrite(str(pred / f"{i}.png"), noisy)
    cv2.imwrite(str(pred / "9.png"), np.zeros((40, 40, 3), np.uint8))
    cv2.imwrite(str(gt / "9.png"), np.zeros((30, 40, 3), np.uint8))
    return pred, gt


def test_eval_derain_writes_table_csv_json_and_plot(pairs, tmp_path):
    pred, gt = pairs
    res = run(
        "eval",
        "derain",
        "--pred",
        str(pred),
        "--gt",
        str(gt),
        "--csv",
        str(tmp_path / "r.csv"),
        "--json",
        str(tmp_path / "r.json"),
        "--plot",
        str(tmp_path / "r.png"),
    )
    assert res.returncode == 0, res.stderr
    assert "skipped: 9.png: size 40x40 differs" in res.stderr
    assert "mean" in res.stdout
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 4
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["channel"] == "Y" and len(data["rows"]) == 3
    assert 25 < data["mean"]["psnr"] < 40
    assert cv2.imread(str(tmp_path / "r.png")) is not None


def test_eval_derain_strict_refuses_size_mismatch(pairs):
    pred, gt = pairs
    assert_one_line_error(
        run_here("eval", "derain", "--pred", str(pred), "--gt", str(gt), "--strict"),
        "9.png",
        "differs",
    )


def test_eval_derain_strict_refuses_an_unpaired_image_and_scores_one_pair_of_files(pairs):
    pred, gt = pairs
    (pred / "9.png").rename(pred / "x9.png")  # a misnamed prediction: 9 in neither pair
    res = run("eval", "derain", "--pred", str(pred), "--gt", str(gt))
    assert res.returncode == 0 and "(3 pairs, 2 skipped)" in res.stdout
    assert "0 px cropped at each border" in res.stdout  # the protocol is stated
    assert_one_line_error(
        run_here("eval", "derain", "--pred", str(pred), "--gt", str(gt), "--strict"),
        "2 images without a partner",
    )
    one = run("eval", "derain", "--pred", str(pred / "0.png"), "--gt", str(gt / "0.png"))
    assert one.returncode == 0 and "(1 pair, 0 skipped)" in one.stdout


def test_eval_derain_crops_mse_as_psnr_and_notes_a_grey_prediction(tmp_path):
    from clearlane.evaluate import evaluate_derain

    rng = np.random.default_rng(1)
    (tmp_path / "p").mkdir()
    (tmp_path / "g").mkdir()
    clean = rng.integers(0, 256, (40, 48, 3), dtype=np.uint8)
    pred = clean.copy()
    pred[:4] = 0  # wrong at the border only
    cv2.imwrite(str(tmp_path / "g" / "a.png"), clean)
    cv2.imwrite(str(tmp_path / "p" / "a.png"), pred)
    cv2.imwrite(str(tmp_path / "g" / "b.png"), clean)
    cv2.imwrite(str(tmp_path / "p" / "b.png"), cv2.cvtColor(clean, cv2.COLOR_BGR2GRAY))
    whole = evaluate_derain(tmp_path / "p", tmp_path / "g")
    cropped = evaluate_derain(tmp_path / "p", tmp_path / "g", crop_border=4)
    assert whole.rows[0]["mse"] > 0 and cropped.rows[0]["mse"] == 0
    assert cropped.notes[0] == "b.png: a grey image scored against a colour one"
    assert cropped.notes[1].startswith("1 of 2 pairs are identical (a: PSNR infinite)")


def test_eval_derain_trims_a_pair_a_few_pixels_apart_to_its_common_region(tmp_path):
    # a network that needs a multiple of 8 px returns 40x32 for a 42x35 ground truth
    from clearlane.evaluate import evaluate_derain

    rng = np.random.default_rng(2)
    for d in ("p", "g"):
        (tmp_path / d).mkdir()
    clean = rng.integers(0, 256, (35, 42, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "g" / "a.png"), clean)
    cv2.imwrite(str(tmp_path / "p" / "a.png"), clean[:32, :40])
    assert_one_line_error(
        run_here("eval", "derain", "--pred", str(tmp_path / "p"), "--gt", str(tmp_path / "g")),
        "--trim 3 scores it",
    )
    res = evaluate_derain(tmp_path / "p", tmp_path / "g", trim_px=3)
    assert math.isinf(res.rows[0]["psnr"]) and res.rows[0]["mse"] == 0 and not res.skipped
    assert "scored on the common 40x32 at the top left" in res.notes[0]
    shifted = clean.copy()
    shifted[:32, :40] = clean[1:33, 1:41]  # the common region must be the top left one
    cv2.imwrite(str(tmp_path / "p" / "a.png"), shifted[:32, :40])
    assert evaluate_derain(tmp_path / "p", tmp_path / "g", trim_px=3).rows[0]["mse"] > 0
    with pytest.raises(ClearlaneError, match="--trim 3"):  # 3 px apart: not within 2
        evaluate_derain(tmp_path / "p", tmp_path / "g", trim_px=2)
    # a half-size prediction is no border's crop: no --trim is offered for it
    cv2.imwrite(str(tmp_path / "p" / "a.png"), clean[::2, ::2])
    with pytest.raises(ClearlaneError, match="a resized prediction") as e:
        evaluate_derain(tmp_path / "p", tmp_path / "g")
    assert "--trim" not in str(e.value)
    assert_one_line_error(
        run_here(
            "eval",
            "derain",
            "--pred",
            str(tmp_path / "p"),
            "--gt",
            str(tmp_path / "g"),
            "--trim",
            "-1",
        ),
        "--trim -1",
    )


def test_eval_derain_empty_folder(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert_one_line_error(
        run_here("eval", "derain", "--pred", str(tmp_path / "a"), "--gt", str(tmp_path / "b")),
        "holds no images",
    )


def test_eval_derain_says_how_pairs_failed_to_form(tmp_path):
    """A set's root (its images in subfolders), names that never match (Rain100H's
    rain-001 / norain-001), and one name twice (001.jpg and 001.png: which to score?)."""
    from clearlane.evaluate import pair_images

    img = np.zeros((32, 32, 3), np.uint8)
    for rel in ("set/rainy/rain-001.png", "set/clean/norain-001.png", "p/001.png", "p/001.jpg"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(tmp_path / rel), img)
    with pytest.raises(ClearlaneError, match=r"no images; its subfolders clean/, rainy/ do"):
        pair_images(tmp_path / "set", tmp_path / "set" / "clean")
    # names that never match pair by the number in them, and say so
    notes: list[str] = []
    pairs, _ = pair_images(tmp_path / "set" / "rainy", tmp_path / "set" / "clean", notes=notes)
    assert [(a.name, b.name) for a, b in pairs] == [("rain-001.png", "norain-001.png")]
    assert "paired by the number in them ('rain-001' with 'norain-001', 1 pair)" in notes[0]
    for rel in ("q/rain-1.png", "q/rain-01.png", "c/1.png"):  # one number twice: no guess
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(tmp_path / rel), img)
    with pytest.raises(ClearlaneError, match=r"first: 'rain-01' and '1'"):
        pair_images(tmp_path / "q", tmp_path / "c")
    with pytest.raises(ClearlaneError, match=r"two images named '001' \(001.jpg, 001.png\)"):
        pair_images(tmp_path / "p", tmp_path / "set" / "clean")
    res = run(
        "eval",
        "derain",
        "--pred",
        str(tmp_path / "set" / "clean"),
        "--gt",
        str(tmp_path / "set" / "clean"),
    )
    # one folder twice: every image against itself (a set of rain-N and norain-N in one
    # folder given as both) is refused, not scored infinite
    assert res.returncode == 2 and "same folder" in res.stderr
    one = str(tmp_path / "set" / "clean" / "norain-001.png")
    res = run("eval", "derain", "--pred", one, "--gt", one)
    assert res.returncode == 2 and "same file" in res.stderr


def test_eval_derain_on_rain12_reproduces_the_input_figure(shared_data, tmp_path):
    root = shared_data / "rain" / "rain12"
    res = run(
        "eval",
        "derain",
        "--pred",
        str(root / "rainy"),
        "--gt",
        str(root / "clean"),
        "--json",
        str(tmp_path / "r.json"),
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "r.json").read_text())["mean"]["psnr"] == pytest.approx(
        30.14, abs=0.01
    )


@pytest.mark.parametrize("look", ["texture", "veil", "drops", "spray", "low_light", "mix"])
def test_synth_draws_other_looks_and_records_them(samples, tmp_path, look):
    out = tmp_path / look
    res = run(
        "synth",
        str(samples / "frames" / "test2.jpg"),
        "-o",
        str(out),
        "--look",
        look,
        *(["--preset", "heavy"] if look != "mix" else []),  # the mix draws its own
        "--seed",
        "3",
    )
    assert res.returncode == 0, res.stderr
    rec = json.loads((out / "rain_params.json").read_text())
    assert rec["look"] == look
    if look == "mix":
        assert rec["frames"][0]["looks"]  # the draw is on record
    else:
        assert rec["params"]["look"] == look
    rainy = cv2.imread(str(out / "test2.png"))
    clean = cv2.imread(str(samples / "frames" / "test2.jpg"))
    assert rainy.shape == clean.shape and not np.array_equal(rainy, clean)


def test_synth_takes_a_density_and_angle_for_any_preset(samples, tmp_path):
    # the presets write whole numbers (density 30000, storm's angle 20): the fields are
    # still floats, and typer hands them over as floats
    res = run(
        "synth",
        str(samples / "frames" / "test2.jpg"),
        "-o",
        str(tmp_path / "o"),
        "--preset",
        "storm",
        "--density",
        "5000",
        "--angle",
        "15",
    )
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "o" / "rain_params.json").read_text())
    assert rec["params"]["density"] == 5000 and rec["params"]["angle_deg"] == 15


def test_synth_param_overrides_a_looks_field(samples, tmp_path):
    res = run(
        "synth",
        str(samples / "frames" / "test2.jpg"),
        "-o",
        str(tmp_path / "o"),
        "--look",
        "texture",
        "--param",
        "layers=5",
        "--param",
        "coverage=[0.1, 0.2]",
    )
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "o" / "rain_params.json").read_text())
    assert rec["params"]["layers"] == 5 and rec["params"]["coverage"] == [0.1, 0.2]


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--look", "hail"], ["unknown rain look", "texture"]),
        (["--look", "veil", "--preset", "storm"], ["light, moderate, heavy"]),
        (["--look", "texture", "--param", "layers=50"], ["layers 50"]),
        (["--look", "veil", "--param", "strength=x"], ["JSON"]),
        (["--look", "veil", "--param", "strength"], ["KEY=VALUE"]),
        (["--look", "veil", "--param", "depth=1"], ["no field 'depth'"]),
        (["--look", "veil", "--density", "100"], ["--param"]),
    ],
)
def test_synth_refuses_bad_looks(samples, tmp_path, args, needles):
    res = run_here("synth", str(samples / "frames"), "-o", str(tmp_path / "o"), *args)
    assert_one_line_error(res, *needles)


def test_models_lists_the_shipped_models_with_the_default_marked():
    res = run("models", "--json")
    assert res.returncode == 0, res.stderr
    cards = json.loads(res.stdout)
    assert cards and all("name" in c for c in cards)
    assert [c["name"] for c in cards if c["default"]] == ["rrbc_fast_s2"]
    assert [c["name"] for c in cards if c["derain_default"]] == ["rrbc_fast_s2"]
    for c in cards:
        assert c["parameters"] > 0 and c["ms_640x360"] > 0 and c["trained_steps"] > 0
    table = run("models")
    assert table.returncode == 0 and "*+ rrbc_fast_s2" in table.stdout
    assert "   rrbc_wide_s2" in table.stdout


def test_run_auto_leaves_a_dry_night_clip_alone(samples, tmp_path, rainy_clip_dir):
    """The bundled clip as a cheap camera films it at night (a tenth of the light, 8 levels
    of fresh noise in every frame, H.264): no frame is rainy, so none is derained. Before
    session 22 the flicker cue took the fresh noise for fresh rain and derained 59 of 60
    such frames; heavy rain in the same clip is still derained."""
    from clearlane.io.sources import iter_frames
    from clearlane.rain.looks import night_sensor
    from synthetic import encode_video

    rng = np.random.default_rng(0)

    def night(img):
        return night_sensor(img, rng, light=0.1, noise=8.0)

    frames = [f.image for f in iter_frames(samples / "udacity_clip.mp4")][:30]
    clip = encode_video(tmp_path / "night.mp4", [night(f) for f in frames])
    fast = ["--camera", "udacity", "--no-report", "--video-scale", "0.25"]
    res = run("run", str(clip), "-o", str(tmp_path / "o"), *fast)
    assert res.returncode == 0, res.stderr
    records = [json.loads(x) for x in (tmp_path / "o" / "lanes.jsonl").read_text().splitlines()]
    assert len(records) == 30 and not any(r["derained"] for r in records)
    wet = rainy_clip_dir / "rainy.mp4"  # the same clip in heavy streaks
    res = run("run", str(wet), "-o", str(tmp_path / "w"), *fast, "--max-frames", "30")
    assert res.returncode == 0, res.stderr
    records = [json.loads(x) for x in (tmp_path / "w" / "lanes.jsonl").read_text().splitlines()]
    assert len(records) == 30 and sum(r["derained"] for r in records) >= 25
