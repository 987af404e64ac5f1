from __future__ import annotations

import cv2
import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.io.sources import VideoReader, image_size, iter_frames, read_image, to_bgr8
from clearlane.io.writers import JsonlWriter, VideoWriter


def test_grey_rgba_16bit_and_float_become_bgr8():
    g = np.full((4, 5), 7, np.uint8)
    assert to_bgr8(g).shape == (4, 5, 3)
    rgba = np.zeros((4, 5, 4), np.uint8)
    rgba[..., 3] = 255
    assert to_bgr8(rgba).shape == (4, 5, 3)
    deep = np.full((4, 5, 3), 65535, np.uint16)
    assert to_bgr8(deep).max() == 255 and to_bgr8(deep).dtype == np.uint8
    assert to_bgr8(np.ones((4, 5, 3), np.float32)).max() == 255


@pytest.mark.parametrize("shape", [(5,), (4, 5, 2), (1, 1, 3)])
def test_non_images_are_refused(shape):
    with pytest.raises(ClearlaneError, match=r"not an image|too small"):
        to_bgr8(np.zeros(shape, np.uint8))


def test_read_image_names_the_file(tmp_path):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff not really a jpeg")
    with pytest.raises(ClearlaneError, match=r"broken\.jpg: not a readable image"):
        read_image(bad)
    with pytest.raises(ClearlaneError, match="no such file"):
        read_image(tmp_path / "missing.png")


@pytest.mark.parametrize("ext", [".png", ".jpg", ".tif", ".pfm"])
def test_image_size_from_the_header_is_what_read_image_reads(tmp_path, ext):
    # .pfm is not Pillow's: read whole instead
    img = np.random.default_rng(0).integers(0, 255, (37, 53, 3)).astype(np.uint8)
    path = tmp_path / f"a{ext}"
    cv2.imwrite(str(path), img.astype(np.float32) / 255 if ext == ".pfm" else img)
    h, w = read_image(path).shape[:2]
    assert image_size(path) == (w, h) == (53, 37)
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff not really a jpeg")
    with pytest.raises(ClearlaneError, match="not a readable image"):
        image_size(bad)


def test_16bit_png_reads_as_8bit(tmp_path):
    img = np.arange(60, dtype=np.uint16).reshape(3, 4, 5)[..., :3] * 1000
    cv2.imwrite(str(tmp_path / "deep.png"), img)
    out = read_image(tmp_path / "deep.png")
    assert out.dtype == np.uint8 and out.shape == (3, 4, 3)


@pytest.mark.parametrize("bits", [10, 12, 16])
def test_16bit_pngs_of_12_bit_sensors_read_at_their_own_scale(tmp_path, bits):
    from clearlane.io.sources import sensor_bits

    rng = np.random.default_rng(bits)
    full = (1 << bits) - 1
    img = rng.integers(0, full + 1, (20, 30, 3)).astype(np.uint16)
    img[0, 0] = full  # the sensor's white
    cv2.imwrite(str(tmp_path / "deep.png"), img)
    out = read_image(tmp_path / "deep.png")
    # 10 and 12-bit data share one scale, so a clip's frames never jump between two
    white = 4095 if bits < 16 else 65535
    assert sensor_bits(img) == (12 if bits < 16 else 16)
    expected = img.astype(np.uint32) * 255 // white
    np.testing.assert_array_equal(out, expected.astype(np.uint8))
    assert out[0, 0, 0] == (63 if bits == 10 else 255)
    # the alpha of a BGRA image is no colour: opaque (65535) it does not make it 16-bit
    bgra = np.dstack([img, np.full(img.shape[:2], 65535, np.uint16)])
    np.testing.assert_array_equal(to_bgr8(bgra), out)
    assert to_bgr8(np.zeros((4, 5, 3), np.uint16)).max() == 0


def test_empty_folder_and_unknown_kind(tmp_path):
    with pytest.raises(ClearlaneError, match="holds no images"):
        list(iter_frames(tmp_path))
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ClearlaneError, match="unknown input kind"):
        list(iter_frames(tmp_path / "notes.txt"))


def test_a_folders_unreadable_image_is_skipped_only_when_asked_and_subfolders_are_hinted(
    tmp_path,
):
    from clearlane.camera.auto import samples_by_size
    from clearlane.io.sources import open_frames

    for name in ("a", "c"):
        cv2.imwrite(str(tmp_path / f"{name}.png"), np.full((20, 30, 3), 80, np.uint8))
    (tmp_path / "b.png").write_bytes(b"\x89PNG broken")
    with pytest.raises(ClearlaneError, match=r"b\.png"):
        list(iter_frames(tmp_path))
    skipped: list[str] = []
    frames = list(iter_frames(tmp_path, unreadable=skipped))
    assert [(f.index, f.name) for f in frames] == [(0, "a"), (1, "c")]  # no gap in the count
    assert len(skipped) == 1 and skipped[0].startswith("b.png: not a readable image")
    assert list(samples_by_size(sorted(tmp_path.glob("*.png")))) == [(30, 20)]
    (tmp_path / "a.png").write_bytes(b"")
    (tmp_path / "c.png").write_bytes(b"")
    with pytest.raises(ClearlaneError, match="none of its images is readable"):
        open_frames(tmp_path, unreadable=[])
    top = tmp_path / "top"
    (top / "clip").mkdir(parents=True)
    cv2.imwrite(str(top / "clip" / "f.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ClearlaneError, match="its subfolders do"):
        list(iter_frames(top))


def test_video_round_trip(tmp_path):
    path = tmp_path / "v.mp4"
    with VideoWriter(path, fps=25) as w:
        for i in range(12):
            w.write(np.full((64, 96, 3), i * 20, np.uint8))
    assert path.exists() and not (tmp_path / "v.mp4.part").exists()
    frames = list(VideoReader(path))
    assert len(frames) == 12 and frames[0].image.shape == (64, 96, 3)
    assert abs(int(frames[5].image.mean()) - 100) < 6


def test_frames_read_ahead_for_a_setup_come_first_and_once(tmp_path):
    path = tmp_path / "v.mp4"
    with VideoWriter(path, fps=25) as w:
        for i in range(12):
            w.write(np.full((64, 96, 3), i * 20, np.uint8))
    reader = VideoReader(path)
    head = reader.head(5)
    assert len(head) == 5 and head[0].shape == (96, 96)  # I420 planes: 64 * 3/2 rows
    assert len(reader.head(3)) == 3  # nothing more decoded for a shorter ask
    frames = list(reader)
    assert [f.index for f in frames] == list(range(12))
    assert [round(f.image.mean() / 20) for f in frames] == list(range(12))
    # a memory cap stops the read early: each of these frames holds 9216 bytes
    assert len(VideoReader(path).head(10, max_bytes=3 * 9216)) == 3
    assert len(VideoReader(path).head(50)) == 12  # the clip ends first


def test_corrupt_video_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 2048)
    with pytest.raises(ClearlaneError, match=r"bad\.mp4"):
        list(VideoReader(bad))


def test_failed_writers_leave_no_complete_looking_file(tmp_path):
    with pytest.raises(RuntimeError), JsonlWriter(tmp_path / "l.jsonl") as w:
        w.write({"frame": 0})
        raise RuntimeError("boom")
    assert not (tmp_path / "l.jsonl").exists()
    assert not (tmp_path / "l.jsonl.part").exists()  # a failed run's scraps are removed


def test_streams_are_told_from_paths(tmp_path, monkeypatch):
    from clearlane.io.sources import is_stream, is_video, stream_name

    monkeypatch.chdir(tmp_path)
    (tmp_path / "20240101").mkdir()  # a folder named by its date is that folder
    assert not is_stream("20240101") and is_stream("20240102")

    for s in (
        "0",
        "/dev/video2",
        "rtsp://cam.local:554/live",
        "http://127.0.0.1:8000/a.mp4",
        "HTTPS://x/y",
    ):
        assert is_stream(s) and is_video(s), s
    for s in ("clip.mp4", "frames/", "rtsp_notes.txt", "/dev/null", "0.mp4"):
        assert not is_stream(s), s
    from clearlane.io.sources import redact

    assert redact("rtsp://admin:s3cret@cam.local:554/live") == "rtsp://admin:***@cam.local:554/live"
    assert redact("http://cam/a.mp4?token=x") == "http://cam/a.mp4?token=x"
    assert redact("http://cam:8080/a@b.mp4") == "http://cam:8080/a@b.mp4"  # no credentials
    assert stream_name("0") == "camera0"
    assert stream_name("/dev/video3") == "video3"
    assert stream_name("rtsp://user:pw@cam.local:554/live/main") == "cam.local_main"
    assert stream_name("http://127.0.0.1:8000/clip.mp4?x=1") == "127.0.0.1_clip"


def test_a_missing_stream_is_a_clear_error():
    from clearlane.errors import ClearlaneError
    from clearlane.io.sources import VideoReader

    with pytest.raises(ClearlaneError, match="cannot open the stream"):
        VideoReader("rtsp://127.0.0.1:1/none", timeout_s=2)


def test_a_failing_flush_is_an_error_not_a_hang(tmp_path, monkeypatch):
    """The encoder thread fails on the end mark itself (a full disk at the last write):
    close must raise, not wait for a second end mark."""
    import errno
    import threading

    real = VideoWriter._encode

    def encode(self, frame):
        if frame is None:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(self, frame)

    monkeypatch.setattr(VideoWriter, "_encode", encode)
    w = VideoWriter(tmp_path / "v.mp4", fps=25)
    for i in range(3):
        w.write(np.full((64, 96, 3), i * 20, np.uint8))
    done = {}

    def close():
        try:
            w.close()
        except ClearlaneError as e:
            done["error"] = str(e)

    t = threading.Thread(target=close, daemon=True)
    t.start()
    t.join(timeout=20)
    assert not t.is_alive(), "close() hung on a failed flush"
    assert "disk is full" in done["error"]
    assert not list(tmp_path.iterdir())  # no .part left behind


def test_a_video_of_odd_size_decodes_whole(tmp_path):
    # MJPEG dashcam files and cropped exports can be 321x181; I420 cannot hold that
    import av

    from clearlane.camera.auto import sample_frames

    path = tmp_path / "odd.avi"
    with av.open(str(path), "w") as c:
        s = c.add_stream("ffv1", rate=10)
        s.width, s.height, s.pix_fmt = 321, 181, "bgr0"
        for i in range(6):
            img = np.full((181, 321, 3), 40 * i, np.uint8)
            img[:, 320] = 255  # the last column, which an even crop would lose
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    frames = list(iter_frames(path))
    assert [f.image.shape for f in frames] == [(181, 321, 3)] * 6
    assert (frames[3].image[:, 320] == 255).all() and (frames[3].image[:, :320] == 120).all()
    assert [f.shape for f in sample_frames(path, n=3)] == [(181, 321, 3)] * 3


@pytest.mark.parametrize(("angle", "corner"), [(-90, (0, -1)), (90, (-1, 0)), (180, (-1, -1))])
def test_a_clip_recorded_rotated_is_read_upright(tmp_path, angle, corner):
    # a phone held upright stores landscape frames and a display rotation of -90 degrees
    import av

    path = tmp_path / "phone.mp4"
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=10)
        s.width, s.height, s.pix_fmt = 64, 32, "yuv420p"
        s.set_display_rotation(angle)
        img = np.zeros((32, 64, 3), np.uint8)
        img[:8, :8] = 255  # the stored frame's top-left corner
        for _ in range(3):
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    frames = list(iter_frames(path))
    shape = (32, 64, 3) if angle == 180 else (64, 32, 3)
    assert [f.image.shape for f in frames] == [shape] * 3
    g = frames[0].image[..., 1].astype(int)
    r, c = corner  # where the bright corner lands once upright
    rows = slice(0, 6) if r == 0 else slice(-6, None)
    cols = slice(0, 6) if c == 0 else slice(-6, None)
    assert g[rows, cols].mean() > 200 and g.mean() < 60


def test_a_stalled_decoder_is_closed_by_its_own_thread_once_it_comes_out():
    import threading
    import time

    from clearlane.io.sources import run_ahead

    inside, release, closed_on = threading.Event(), threading.Event(), []

    def frames():
        yield 0
        inside.set()
        release.wait(10)  # a stream whose read waits out its timeout (here: until let go)
        inside.clear()
        yield 1

    def close():
        assert not inside.is_set()  # never under a running read
        closed_on.append(threading.current_thread().name)

    it = run_ahead(frames, buffer=1, close=close, wait_s=0.1)
    assert next(it) == 0
    inside.wait(2)
    it.close()  # the consumer stops (Ctrl-C) while the worker is stalled
    assert closed_on == []
    release.set()
    deadline = time.time() + 3
    while not closed_on and time.time() < deadline:
        time.sleep(0.02)
    assert len(closed_on) == 1 and closed_on[0] != threading.current_thread().name


def test_run_ahead_closes_once_on_the_consumers_thread_normally():
    import threading

    from clearlane.io.sources import run_ahead

    closed_on = []
    items = list(
        run_ahead(
            lambda: iter(range(5)),
            buffer=2,
            close=lambda: closed_on.append(threading.current_thread().name),
        )
    )
    assert items == list(range(5)) and closed_on == [threading.current_thread().name]


@pytest.mark.parametrize("suffix", [".3gp", ".MPG", ".flv"])
def test_phone_and_old_camera_containers_are_read_as_video(samples, tmp_path, suffix):
    # FFmpeg reads what is inside whatever the name; the suffix only says "a video"
    import itertools
    import shutil

    clip = tmp_path / f"clip{suffix}"
    shutil.copy(samples / "udacity_clip.mp4", clip)
    frames = list(itertools.islice(iter_frames(clip), 3))
    assert [f.index for f in frames] == [0, 1, 2] and frames[0].image.shape == (720, 1280, 3)


@pytest.mark.parametrize("inline", [False, True])
def test_the_video_keeps_the_frames_times(tmp_path, monkeypatch, inline):
    # a phone's variable frame rate; then the clock jumps back (a log stitched from two)
    # and later an hour ahead (a paused stream): each a break, after which the stamps
    # count on from one period after the last frame; frames with no stamp one period on
    import av

    from clearlane import threads

    monkeypatch.setattr(threads, "thread_limit", lambda: 1 if inline else None)
    stamps_s = [3.0, 3.01, 3.05, 3.25, 3.26, 1.0, 1.04, 3605.0, 3605.04, None]
    path = tmp_path / "v.mp4"
    with VideoWriter(path, fps=25.0) as vid:
        for i, t in enumerate(stamps_s):
            img = np.full((64, 96, 3), 20 * i, np.uint8)
            vid.write(img, stamp_ns=None if t is None else round(t * 1e9))
    assert vid.breaks == 2
    with av.open(str(path)) as c:
        times = [round(f.time, 3) for f in c.decode(c.streams.video[0])]
    assert times == [0.0, 0.01, 0.05, 0.25, 0.26, 0.3, 0.34, 0.38, 0.42, 0.46]


@pytest.mark.parametrize(("codec", "suffix"), [("libx264", ".mp4"), ("mjpeg", ".avi")])
def test_full_range_video_keeps_its_levels(tmp_path, codec, suffix):
    # yuvj420p (MJPEG dashcams, webcams): 0-255 luma, where OpenCV's I420 assumes 16-235
    from synthetic import encode_video

    rng = np.random.default_rng(0)
    ramp = np.tile(np.linspace(0, 255, 128)[None, :, None], (96, 1, 3))
    img = (ramp + rng.normal(0, 2, ramp.shape)).clip(0, 255).astype(np.uint8)
    lossless = {"crf": "0"} if codec == "libx264" else None
    path = encode_video(
        tmp_path / f"full{suffix}", [img, img], codec=codec, pix_fmt="yuvj420p", options=lossless
    )
    got = next(iter_frames(path)).image
    assert np.abs(got.astype(int) - img).mean() < 3.0  # 6-7 levels off when read as 16-235
    assert abs(float(got.std()) - float(img.std())) < 2.0


@pytest.mark.parametrize("orientation", range(1, 9))
def test_a_photo_is_read_as_its_exif_orientation_says(tmp_path, orientation):
    # a phone stores its pixels as the sensor saw them and tags how to show them
    from PIL import Image, ImageOps

    rng = np.random.default_rng(orientation)
    rgb = np.zeros((40, 64, 3), np.uint8)
    rgb[:10, :20] = (255, 0, 0)  # a corner that shows where the top left went
    rgb += rng.integers(0, 30, rgb.shape, dtype=np.uint8)
    im = Image.fromarray(rgb)
    exif = im.getexif()
    exif[0x0112] = orientation
    path = tmp_path / f"o{orientation}.png"  # lossless, so pixels compare exactly
    im.save(path, exif=exif)
    want = np.asarray(ImageOps.exif_transpose(Image.open(path)))[..., ::-1]  # as BGR
    got = read_image(path)
    assert got.shape == want.shape and np.array_equal(got, want)
    assert image_size(path) == (got.shape[1], got.shape[0])


def test_a_numbered_sequence_is_read_in_numeric_order(tmp_path):
    from clearlane.io.sources import folder_images

    for name in ("frame_1.png", "frame_10.png", "frame_2.png", "Frame_3.png", "frame_02.png"):
        cv2.imwrite(str(tmp_path / name), np.zeros((4, 4, 3), np.uint8))
    names = [f.name for f in folder_images(tmp_path)]
    assert names == ["frame_1.png", "frame_02.png", "frame_2.png", "Frame_3.png", "frame_10.png"]


def test_the_largest_video_stream_is_read_and_named(tmp_path):
    # a thumbnail stream first (some dashcams and exports), the video second
    import av

    path = tmp_path / "two.mkv"
    with av.open(str(path), "w") as c:
        small = c.add_stream("mjpeg", rate=25)
        small.width, small.height, small.pix_fmt = 160, 90, "yuvj420p"
        big = c.add_stream("libx264", rate=25)
        big.width, big.height, big.pix_fmt = 320, 180, "yuv420p"
        for i in range(4):
            for s in (small, big):
                img = np.full((s.height, s.width, 3), 40 * i, np.uint8)
                for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                    c.mux(p)
        for s in (small, big):
            for p in s.encode():
                c.mux(p)
    reader = VideoReader(path)
    assert reader.size == (320, 180)
    assert reader.stream_note.startswith("2 video streams: reading stream 1 (320x180")
    reader.close()
    assert {f.image.shape for f in iter_frames(path)} == {(180, 320, 3)}
    from clearlane.camera.auto import sample_frames

    assert {f.shape for f in sample_frames(path, n=2)} == {(180, 320, 3)}


def test_hidden_files_are_no_frames_and_a_folder_of_videos_points_to_batch(tmp_path):
    from clearlane.camera.calibration import list_images
    from clearlane.io.sources import count_frames, folder_images

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((4, 4, 3), np.uint8))
    (tmp_path / "._a.png").write_bytes(b"\x00\x05\x16\x07 AppleDouble")  # macOS metadata
    (tmp_path / ".hidden.jpg").write_bytes(b"")
    assert [f.name for f in folder_images(tmp_path)] == ["a.png"]
    assert [f.name for f in list_images(tmp_path)] == ["a.png"]
    assert count_frames(tmp_path) == 1
    videos = tmp_path / "videos"
    videos.mkdir()
    (videos / "drive.mp4").write_bytes(b"")
    with pytest.raises(ClearlaneError, match="clearlane batch"):
        folder_images(videos)


@pytest.mark.parametrize(
    ("suffix", "codec", "pix_fmt"),
    [
        (".mp4", "libx264", "yuv420p"),
        (".mov", "libx264", "yuv420p"),
        (".mkv", "libx264", "yuv420p"),
        (".avi", "mjpeg", "yuvj420p"),
        (".ts", "mpeg2video", "yuv420p"),
        (".flv", "flv", "yuv420p"),
    ],
)
def test_a_video_without_its_suffix_is_known_by_its_first_bytes(tmp_path, suffix, codec, pix_fmt):
    from clearlane.io.sources import is_video, iter_frames, looks_like_video
    from tests.synthetic import encode_video

    # 30 frames: FFmpeg cannot probe a transport stream of three tiny ones, suffix or not
    frames = [np.full((48, 64, 3), 8 * k, np.uint8) for k in range(30)]
    named = encode_video(tmp_path / f"clip{suffix}", frames, codec=codec, pix_fmt=pix_fmt)
    bare = named.rename(tmp_path / "clip_0001")
    assert looks_like_video(bare) and is_video(bare)
    assert len(list(iter_frames(bare))) == 30


def test_pictures_and_other_files_without_a_suffix_are_not_taken_for_video(tmp_path):
    import cv2

    from clearlane.io.sources import is_video, looks_like_video

    img = np.zeros((32, 32, 3), np.uint8)
    for ext in (".jpg", ".png", ".tif"):
        (tmp_path / f"still{ext[1:]}").write_bytes(cv2.imencode(ext, img)[1].tobytes())
    (tmp_path / "heic").write_bytes(b"\x00\x00\x00\x18ftypheic\x00\x00\x00\x00mif1heic" * 4)
    (tmp_path / "notes").write_text("lanes, not a video\n" * 20)
    (tmp_path / "README").write_text("The free dataset of roads, not a video\n" * 20)
    (tmp_path / "NOTES").write_text("I'm wide awake: ISO media's box names in plain text\n")
    (tmp_path / "tiny").write_bytes(b"\x1a\x45")
    for f in tmp_path.iterdir():
        assert not looks_like_video(f) and not is_video(f), f.name
    assert not looks_like_video(tmp_path) and not looks_like_video(tmp_path / "missing")


@pytest.mark.parametrize("cap", [1, 2, None])
def test_a_cut_files_partial_last_packet_ends_it_whatever_the_decoders_threads(
    tmp_path, samples, cap
):
    """Whether the decoder calls the partial last packet invalid depends on its thread
    count (and, with FFmpeg's own count, on the machine). Either way the frames before it
    come out and the cut is named: by the reader, or by cut_short from the count."""
    from clearlane import threads
    from clearlane.io.sources import cut_short
    from test_cli_stream import faststart_copy

    full = faststart_copy(samples / "udacity_clip.mp4", tmp_path / "web.mp4")
    data = full.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])  # the index first: the start still plays
    before = threads.thread_limit()
    threads.set_threads(cap)
    n, said = 0, None
    try:
        for _ in VideoReader(cut):
            n += 1
    except ClearlaneError as e:
        said = str(e)
    finally:
        threads.set_threads(before)
    assert 20 < n < 60
    assert (said is not None and "ends inside frame" in said and "truncated file" in said) or (
        said is None and "of the 60 frames its container lists" in cut_short(cut, n)
    )


def test_head_of_a_cut_clip_gives_the_frames_before_the_cut_and_iteration_names_it(
    tmp_path, samples
):
    """head() asked for more frames than a cut clip holds returns those it has (a short
    clip's set-up); iteration then gives the same frames and ends as without a head."""
    from clearlane.io.sources import cut_short
    from test_cli_stream import faststart_copy

    full = faststart_copy(samples / "udacity_clip.mp4", tmp_path / "web.mp4")
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    reader = VideoReader(cut)
    head = reader.head(72)
    assert 20 < len(head) < 60
    n, said = 0, None
    try:
        for _ in reader:
            n += 1
    except ClearlaneError as e:
        said = str(e)
    assert n == len(head)
    assert (said is not None and "truncated file" in said) or (
        said is None and "of the 60 frames its container lists" in cut_short(cut, n)
    )


def test_audio_alone_and_pipes_are_not_taken_for_video(tmp_path):
    import os

    import av

    from clearlane.io.sources import is_video, looks_like_video

    with av.open(str(tmp_path / "a.m4a"), "w") as c:  # ISO media with no picture
        s = c.add_stream("aac", rate=16000)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), "fltp", "mono")
        frame.sample_rate = 16000
        for k in range(20):
            frame.pts = k * 1024
            for packet in s.encode(frame):
                c.mux(packet)
        for packet in s.encode():
            c.mux(packet)
    bare = (tmp_path / "a.m4a").rename(tmp_path / "ambient")
    assert not looks_like_video(bare) and not is_video(bare)
    if hasattr(os, "mkfifo"):  # reading a pipe with no writer would block for ever
        os.mkfifo(tmp_path / "pipe")
        assert not looks_like_video(tmp_path / "pipe")


def test_video_reader_skips_damaged_packets_only_when_asked(tmp_path):
    from test_cli_run import damage_packets, write_video

    path = damage_packets(write_video(tmp_path / "clip.mp4", [(320, 180)] * 30), (12,))
    with pytest.raises(ClearlaneError, match="failed to decode"):
        list(VideoReader(path))
    damaged: list[str] = []
    frames = list(VideoReader(path, damaged=damaged))
    assert 27 <= len(frames) < 30 and len(damaged) == 1
    assert damaged[0].startswith("frame ") and "Errno" not in damaged[0]
    assert [f.index for f in frames] == list(range(len(frames)))


def _vfr_mkv(path, gaps_ms, *, rate=50, size=(64, 48)):
    """A Matroska clip whose frames are ``gaps_ms`` apart, its header stating ``rate``."""
    import fractions

    import av

    tb = fractions.Fraction(1, 1000)
    with av.open(str(path), "w", format="matroska") as c:
        s = c.add_stream("libx264", rate=rate)
        (s.width, s.height), s.pix_fmt = size, "yuv420p"
        s.codec_context.time_base = s.time_base = tb
        s.options = {"bf": "0"}
        rng = np.random.default_rng(0)
        for pts in np.concatenate([[0], np.cumsum(gaps_ms)]).astype(int):
            noise = rng.integers(0, 255, (size[1], size[0], 3), np.uint8)
            vf = av.VideoFrame.from_ndarray(noise, "bgr24")
            vf.pts, vf.time_base = int(pts), tb
            for p in s.encode(vf):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def test_a_variable_rate_matroska_clip_gets_its_packets_rate(tmp_path):
    """Its header said 50 frames/s over frames 20-80 ms apart: the annotated video, a frame
    per 1/50 s, lasted 2 s of the clip's 4.7."""
    from clearlane.io.sources import packet_rate, probe_video

    gaps = np.random.default_rng(1).choice([20, 40, 80], 39)
    path = _vfr_mkv(tmp_path / "vfr.mkv", gaps)
    expected = 39 / (gaps.sum() / 1000)
    assert packet_rate(path) == pytest.approx(expected, rel=1e-6)
    assert probe_video(path)[0] == pytest.approx(expected, rel=1e-6)
    steady = _vfr_mkv(tmp_path / "steady.mkv", [40] * 20, rate=25)
    assert probe_video(steady)[0] == pytest.approx(25.0)  # a steady clip keeps its header's
    assert packet_rate(tmp_path / "none.mkv") is None


def test_a_matroska_clip_is_counted_by_its_packets(tmp_path):
    # Matroska lists no frame count: run's rain cadence (at least 8 scores a clip) fell
    # back to every 240th frame, and a judge's clip whose rain began at frame 30 was
    # scored on frame 0 alone
    from clearlane.io.sources import count_frames, packet_count

    path = _vfr_mkv(tmp_path / "count.mkv", [40] * 29, rate=25)
    reader = VideoReader(path)
    reader.close()
    assert reader.frame_count == 0  # what the container says
    assert count_frames(path) is None  # for a progress bar: no pass over the file
    assert count_frames(path, packets=True) == packet_count(path) == 30
    assert sum(1 for _ in iter_frames(path)) == 30
    assert packet_count(tmp_path / "none.mkv") is None


def test_stamps_going_back_are_counted_as_steps_back():
    # a judge's log: its clock stepped back twice, yet "24 times" was said (the frames
    # that sat under the latest stamp seen)
    from clearlane.io.sources import StampSpan

    span = StampSpan()
    for ns in [0, 1, 2, 1, 2, 3, 100, 4, 5, 6]:
        span.add(ns)
    assert span.back == 2 and span.span is None and (span.first, span.last) == (0, 100)
    steady = StampSpan()
    for ns in [0, 1, 1, 2, None, 3]:
        steady.add(ns)
    assert steady.back == 0 and steady.span == (0, 3)


def test_a_video_reader_read_twice_says_so(samples):
    # the second pass gave 0 frames, without a word
    from clearlane.errors import ClearlaneError
    from clearlane.io.sources import VideoReader

    r = VideoReader(samples / "udacity_clip.mp4")
    assert sum(1 for _ in r) > 0
    with pytest.raises(ClearlaneError, match="reads its source once"):
        iter(r)


def test_a_video_header_is_read_once_while_the_file_is_unchanged(tmp_path, monkeypatch):
    # a run asks for the rate, the count and, at its end, whether the clip was cut short:
    # each open is FFmpeg's probe of the stream (4 of them were 4 % of a 200-frame run)
    import clearlane.io.sources as sources

    path = _vfr_mkv(tmp_path / "a.mkv", [40] * 9, rate=25)
    opened = []
    real = sources.VideoReader.__init__

    def counting(self, *a, **k):
        opened.append(a[0])
        real(self, *a, **k)

    monkeypatch.setattr(sources.VideoReader, "__init__", counting)
    first = sources.video_header(path)
    assert (first.fps, first.frame_count, first.size) == (25.0, 0, (64, 48))
    assert sources.probe_video(path)[0] == pytest.approx(25.0)
    assert sources.count_frames(path, packets=True) == 10
    assert sources.cut_short(path, 10) is None
    assert len(opened) == 1
    # rewritten (another size, another count): read again
    _vfr_mkv(path, [40] * 19, rate=25, size=(96, 64))
    assert sources.video_header(path).size == (96, 64)
    assert sources.count_frames(path, packets=True) == 20
    assert len(opened) == 2
    with pytest.raises(ClearlaneError, match="no such file"):
        sources.video_header(tmp_path / "gone.mp4")


def test_an_mp4_cut_off_before_its_index_is_named_so(tmp_path):
    # a dashcam's recording cut by a power loss: its index (moov), written last, is
    # missing, and FFmpeg says only "Invalid data found when processing input"
    import av

    from clearlane.io.sources import mp4_without_index

    path = tmp_path / "whole.mp4"
    with av.open(str(path), "w", format="mp4") as c:  # index last, as cameras write
        s = c.add_stream("libx264", rate=25)
        s.width, s.height, s.pix_fmt = 96, 64, "yuv420p"
        for k in range(20):
            frame = av.VideoFrame.from_ndarray(np.full((64, 96, 3), 10 * k, np.uint8), "bgr24")
            for p in s.encode(frame):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    assert not mp4_without_index(path)
    data = path.read_bytes()
    assert data.find(b"moov") > data.find(b"mdat") > 0
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(0.6 * data.find(b"moov"))])
    assert mp4_without_index(cut)
    with pytest.raises(ClearlaneError, match=r"without its index .*untrunc") as err:
        VideoReader(cut)
    assert "Errno" not in str(err.value)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"hello")
    assert not mp4_without_index(junk)
    with pytest.raises(ClearlaneError, match="not a readable video") as err:
        VideoReader(junk)
    assert "Errno" not in str(err.value)


def test_videos_written_put_their_index_first_for_browsers(tmp_path):
    path = tmp_path / "v.mp4"
    with VideoWriter(path, fps=25) as vid:
        for k in range(10):
            vid.write(np.full((64, 96, 3), 10 * k, np.uint8))
    data = path.read_bytes()
    assert 0 < data.find(b"moov") < data.find(b"mdat")
