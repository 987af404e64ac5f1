"""Robot logs in: every storage format through the CLI, stamps, encodings, topics, and
logs that are broken or out of order; lanes.mcap out."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("mcap")

import clearlane as cl
from clearlane.errors import ClearlaneError
from clearlane.io.logs import LogReader, image_topics, to_bgr
from logs import write_log

N = 16


@pytest.fixture(scope="module")
def frames():
    return [f.image for f in cl.iter_frames(cl.sample("udacity_clip.mp4"))][:N]


def cli(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "clearlane", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def read_mcap(path):
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        r = make_reader(fh)
        out: dict = {}
        for schema, channel, msg in r.iter_messages():
            out.setdefault(channel.topic, []).append((schema.name, msg.log_time, msg.data))
    return out


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3", "ros1", "bare_mcap"])
def test_every_log_format_runs_through_the_cli(tmp_path, frames, fmt):
    if fmt == "bare_mcap":
        bag = write_log(tmp_path / "bag", frames, fmt="mcap")
        log = tmp_path / "drive.mcap"
        shutil.copy(next(bag.glob("*.mcap")), log)
    else:
        log = write_log(tmp_path / ("drive.bag" if fmt == "ros1" else "drive"), frames, fmt=fmt)
    out = tmp_path / "out"
    r = cli("detect", log, "-o", out, "--camera", "udacity")
    assert r.returncode == 0, r.stderr
    recs = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    assert len(recs) == N and sum(r["found"] for r in recs) >= N - 1
    assert [r["stamp_ns"] for r in recs] == [10**9 + i * 40_000_000 for i in range(N)]
    assert (out / "annotated.mp4").is_file()
    m = read_mcap(out / "lanes.mcap")
    assert {t: v[0][0] for t, v in m.items()} == {
        "/clearlane/annotations": "foxglove.ImageAnnotations",
        "/clearlane/image": "foxglove.CompressedImage",
        "/clearlane/lanes": "clearlane.Lanes",
    }
    assert all(len(v) == N for v in m.values())
    assert [t for _, t, _ in m["/clearlane/annotations"]] == [r["stamp_ns"] for r in recs]
    ann = json.loads(m["/clearlane/annotations"][3][2])
    left = [[p["x"], p["y"]] for p in ann["points"][0]["points"]]
    assert left == recs[3]["left_image_px"] and ann["points"][0]["type"] == 3  # LINE_STRIP
    img = json.loads(m["/clearlane/image"][0][2])
    import base64

    pic = cv2.imdecode(np.frombuffer(base64.b64decode(img["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert pic.shape == frames[0].shape and img["format"] == "jpeg"


def test_a_ros2_bag_folder_sets_its_view_up_with_camera_auto(tmp_path, frames):
    """A bag is a folder: it must not be taken for a folder of images (which a view per
    image size reads)."""
    bag = write_log(tmp_path / "drive", frames, fmt="mcap")
    out = tmp_path / "out"
    r = cli("detect", bag, "-o", out, "--no-video")
    assert r.returncode == 0, r.stderr
    assert "camera auto: vanishing point" in r.stderr
    assert len((out / "lanes.jsonl").read_text().splitlines()) == N


def test_raw_encodings_come_back_as_bgr(frames):
    from rosbags.typesys import Stores, get_typestore

    Image = get_typestore(Stores.ROS2_HUMBLE).types["sensor_msgs/msg/Image"]
    bgr = cv2.resize(frames[0], (64, 48))

    def msg(data, enc, big=0):
        data = np.ascontiguousarray(data)
        step = data.shape[1] * (1 if data.ndim == 2 else data.shape[2]) * data.itemsize
        return Image(
            header=None,
            height=data.shape[0],
            width=data.shape[1],
            encoding=enc,
            is_bigendian=big,
            step=step,
            data=data.reshape(-1).view(np.uint8),
        )

    t = "sensor_msgs/msg/Image"
    assert np.array_equal(to_bgr(msg(bgr, "bgr8"), t), bgr)
    assert np.array_equal(to_bgr(msg(bgr[..., ::-1], "rgb8"), t), bgr)
    assert np.array_equal(to_bgr(msg(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA), "rgba8"), t), bgr)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    assert np.array_equal(to_bgr(msg(grey, "mono8"), t)[..., 1], grey)
    sixteen = grey.astype(np.uint16) << 8
    assert np.array_equal(to_bgr(msg(sixteen, "mono16"), t)[..., 0], grey)
    assert np.array_equal(to_bgr(msg(sixteen.byteswap(), "mono16", big=1), t)[..., 0], grey)
    twelve = np.maximum(grey.astype(np.uint16) << 4, 2048)  # a 12-bit camera's mono16
    assert np.array_equal(to_bgr(msg(twelve, "mono16"), t)[..., 0], twelve >> 4)
    # Bayer: a flat colour mosaicked in each ROS pattern comes back as that colour (a
    # pattern mapped wrongly swaps red and blue)
    flat = np.zeros((16, 16, 3), np.uint8)
    flat[:] = (40, 120, 220)  # B, G, R
    for pattern in ("rggb", "bggr", "gbrg", "grbg"):
        where = {c: [(i // 2, i % 2) for i, ch in enumerate(pattern) if ch == c] for c in "rgb"}
        mosaic = np.zeros((16, 16), np.uint8)
        for c, value in zip("bgr", flat[0, 0]):
            for dy, dx in where[c]:
                mosaic[dy::2, dx::2] = value
        back = to_bgr(msg(mosaic, f"bayer_{pattern}8"), t)
        assert np.abs(back[4:-4, 4:-4].astype(int) - flat[4:-4, 4:-4]).max() <= 2, pattern
    with pytest.raises(ClearlaneError, match="encoding '32FC1' is not one"):
        to_bgr(msg(grey, "32FC1"), t)
    with pytest.raises(ClearlaneError, match="bytes"):
        to_bgr(
            Image(
                header=None,
                height=48,
                width=64,
                encoding="bgr8",
                is_bigendian=0,
                step=192,
                data=np.zeros(10, np.uint8),
            ),
            t,
        )


def test_topics_are_listed_when_the_choice_is_unclear(tmp_path, frames):
    log = write_log(tmp_path / "two", frames[:3], extra_topics=("/camera2/image",))
    assert [t.name for t in image_topics(log)] == ["/camera/image", "/camera2/image"]
    r = cli("detect", log, "-o", tmp_path / "o")
    assert r.returncode == 2 and "several image topics" in r.stderr
    assert "/camera2/image (CompressedImage, 3)" in r.stderr and "Traceback" not in r.stderr
    r = cli("detect", log, "-o", tmp_path / "o", "--topic", "/nope")
    assert r.returncode == 2 and "no image topic '/nope'" in r.stderr
    r = cli("detect", log, "-o", tmp_path / "o", "--topic", "/camera2/image", "--camera", "udacity")
    assert r.returncode == 0, r.stderr


def test_a_log_without_images_and_a_raw_encoding_we_cannot_convert(tmp_path, frames):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    String = ts.types["std_msgs/msg/String"]
    with Writer(tmp_path / "chatter", version=8) as w:
        c = w.add_connection("/chatter", String.__msgtype__, typestore=ts)
        w.write(c, 1, ts.serialize_cdr(String(data="hi"), String.__msgtype__))
    r = cli("detect", tmp_path / "chatter", "-o", tmp_path / "o")
    assert r.returncode == 2 and "holds no image topic" in r.stderr
    depth = [np.zeros((48, 64), np.uint16)] * 2
    log = write_log(tmp_path / "depth", depth, kind="raw", encoding="16SC1")
    r = cli("detect", log, "-o", tmp_path / "o2", "--camera", "udacity")
    assert r.returncode == 2 and "encoding '16SC1' is not one" in r.stderr


def test_truncated_logs_give_one_line(tmp_path, frames):
    bag = write_log(tmp_path / "d.bag", frames, fmt="ros1")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    r = cli("detect", cut, "-o", tmp_path / "o", "--camera", "udacity")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "rosbag reindex" in r.stderr


@pytest.mark.parametrize("bare", [True, False])
def test_an_mcap_cut_short_keeps_the_messages_before_the_cut(tmp_path, frames, bare):
    # long enough that whole chunks precede the cut: a chunk cut in two is lost
    bag = write_log(tmp_path / "d", frames * 3, fmt="mcap")
    storage = next(bag.glob("*.mcap"))
    data = storage.read_bytes()
    if bare:
        log = tmp_path / "cut.mcap"
    else:  # a ROS 2 bag folder whose recorder died
        log = bag
        storage.unlink()
        storage = bag / "d_0.mcap"
    target = log if bare else storage
    target.write_bytes(data[: len(data) * 6 // 10])
    out = tmp_path / "o"
    r = cli("detect", log, "-o", out, "--camera", "udacity")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "cut short" in r.stderr and "messages read before the cut" in r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert 3 <= s["frames"] < 3 * N and any("truncated log" in w for w in s["warnings"])
    assert len((out / "lanes.jsonl").read_text().splitlines()) == s["frames"]


def test_stamps_drive_tracking_and_disorder_is_reported(tmp_path, frames):
    # message 8 dropped, the header stamp of 12 is zero (log time used), 5 and 6 swapped
    stamps = [10**9 + i * 40_000_000 for i in range(N + 1)]
    del stamps[8]
    stamps[4], stamps[5] = stamps[5], stamps[4]
    stamps[12] = 0
    log = write_log(tmp_path / "d", frames, stamps=stamps)
    reader = LogReader(log)
    got = [f.stamp_ns for f in reader]
    assert got[12] == 10**9 + 12 * 40_000_000  # the log time of message 12
    assert got[:12] + got[13:] == stamps[:12] + stamps[13:N]
    pipe = cl.LanePipeline("udacity")
    steps = [pipe.steps(s) for s in got]
    # stamps (in intervals): 0 1 2 3 5 4 6 7 9 10 11 12 12 14 15 16. Two intervals where
    # one is missing (3 -> 5, 7 -> 9, 12 -> 14); a stamp that goes back (5 -> 4) or repeats
    # counts as one
    want = [1.0] * N
    want[4] = want[8] = want[13] = 2.0
    assert steps == pytest.approx(want)
    r = cli("detect", log, "-o", tmp_path / "o", "--camera", "udacity")
    assert r.returncode == 0 and "stamps go back 1 time(s), first at frame 5" in r.stdout
    assert "stamps repeat 1 time(s)" in r.stdout
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["frames"] == N


def test_a_damaged_message_is_skipped_and_said(tmp_path, frames):
    # one JPEG message that does not decode ended a judge's run at its 20th frame of 60,
    # where a video damaged inside is decoded past its bad packet
    log = write_log(tmp_path / "d", frames[:12], damaged=(4,))
    with pytest.raises(ClearlaneError, match="#4: CompressedImage"):
        list(LogReader(log))  # without a list to keep them in, damage ends the reading
    damaged: list[str] = []
    got = list(LogReader(log, damaged=damaged))
    assert [f.index for f in got] == list(range(11)) and len(damaged) == 1
    assert got[4].stamp_ns == 10**9 + 5 * 40_000_000  # message 5's frame
    # the set-up's sample takes the next message in its place
    sampled = LogReader(log).sample(12)
    assert len(sampled) == 11 and np.array_equal(sampled[4], got[4].image)
    r = cli("detect", log, "-o", tmp_path / "o", "--camera", "udacity", "--no-video")
    assert r.returncode == 0 and "1 damaged image message skipped" in r.stdout
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["frames"] == 11
    everything = write_log(tmp_path / "e", frames[:3], damaged=(0, 1, 2))
    r = cli("detect", everything, "-o", tmp_path / "o2", "--camera", "udacity")
    assert r.returncode == 2 and "none of its frames decodes (message #0" in r.stderr


def test_a_gap_widens_the_prediction():
    from clearlane.lanes.kalman import LineKalman
    from clearlane.types import LaneFit

    k = LineKalman((0.0, 240.0, 479.0))
    k.update(LaneFit(np.array([0.0, 0.0, 100.0]), (0.0, 479.0), 500, 1.0))
    before = k.cov.copy()
    k.predict(2.0)
    assert np.allclose(k.cov - before, 2 * k._q)
    assert cl.LaneTracker.MAX_PRIOR_STEPS < 3


def test_batch_takes_logs(tmp_path, frames):
    from clearlane.batch import expand_inputs

    write_log(tmp_path / "fleet" / "car1", frames[:2])
    write_log(tmp_path / "fleet" / "car2.bag", frames[:2], fmt="ros1")
    got = expand_inputs([str(tmp_path / "fleet")])
    assert got == [
        str((tmp_path / "fleet" / "car2.bag").resolve()),
        str((tmp_path / "fleet" / "car1").resolve()),
    ]
