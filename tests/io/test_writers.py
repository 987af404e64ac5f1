import numpy as np
import pytest

from clearlane.errors import ClearlaneError


def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path):
    import os

    from clearlane.io.writers import check_writable

    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ClearlaneError, match="is a file, not a folder"):
        check_writable(blocker / "sub" / "scores.json")
    with pytest.raises(ClearlaneError, match="is a folder; give -o a file name"):
        check_writable(tmp_path)
    check_writable(tmp_path / "new" / "deeper" / "scores.json")  # made on the way
    check_writable(tmp_path / "out", folder=True)
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o555)
        with pytest.raises(ClearlaneError, match="no permission"):
            check_writable(locked / "s.json")


def test_an_earlier_runs_output_inside_an_input_folder_is_no_input(tmp_path):
    from clearlane.io.writers import check_not_input

    (tmp_path / "a.png").write_bytes(b"x")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "lanes.jsonl").write_text("{}")
    check_not_input(tmp_path / "out" / "lanes.jsonl", tmp_path)  # the folder reads its top
    with pytest.raises(ClearlaneError, match="would overwrite an input"):
        check_not_input(tmp_path / "a.png", tmp_path)


def test_a_float_image_is_written_scaled_not_black(tmp_path):
    import cv2
    import numpy as np

    from clearlane.io.writers import write_image

    img = np.full((4, 6, 3), 0.7, np.float32)
    png = cv2.imread(str(write_image(tmp_path / "a.png", img)), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and int(png.max()) == round(0.7 * 65535)
    tif = cv2.imread(str(write_image(tmp_path / "a.tif", img)), cv2.IMREAD_UNCHANGED)
    assert tif.dtype == np.float32 and np.allclose(tif, 0.7)
    jpg = cv2.imread(str(write_image(tmp_path / "a.jpg", img)))
    assert abs(int(jpg.mean()) - 178) <= 2


def test_a_constant_quantiser_replaces_crf_where_asked(tmp_path):
    import numpy as np

    from clearlane.io.writers import ANNOTATED_QP, VideoWriter

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (72, 128, 3), dtype=np.uint8) for _ in range(3)]
    for name, rate in (("crf.mp4", {}), ("qp.mp4", {"qp": ANNOTATED_QP})):
        with VideoWriter(tmp_path / name, fps=25, **rate) as w:
            for f in frames:
                w.write(f)
    # x264 writes its settings into the stream (an SEI message of the first frame)
    crf, qp = (tmp_path / "crf.mp4").read_bytes(), (tmp_path / "qp.mp4").read_bytes()
    assert b"rc=crf" in crf and b"crf=23.0" in crf and b"rc=cqp" not in crf
    assert b"rc=cqp" in qp and f"qp={ANNOTATED_QP}".encode() in qp


def test_a_video_writer_refuses_what_it_cannot_encode_when_it_is_given(tmp_path):
    # a grey frame failed at close() as an OpenCV error from the encoder's thread, fps 0
    # divided by zero at close(), and a frame written after close() started a new encoder;
    # a frame of another size is scaled to the first one's (a clip whose resolution
    # changes, derained), and the writer says where
    from clearlane.errors import ClearlaneError
    from clearlane.io.writers import VideoWriter

    with pytest.raises(ClearlaneError, match="frame rate 0"):
        VideoWriter(tmp_path / "a.mp4", fps=0)
    frame = np.zeros((72, 128, 3), np.uint8)
    w = VideoWriter(tmp_path / "b.mp4", fps=25)
    with pytest.raises(ClearlaneError, match=r"\(H, W, 3\) uint8 BGR.*float32 \(72, 128\)"):
        w.write(np.zeros((72, 128), np.float32))
    w.write(frame)
    w.write(np.ascontiguousarray(frame[:36, :64]))
    w.write(frame)
    w.close()
    with pytest.raises(ClearlaneError, match="after close"):
        w.write(frame)
    assert w.count == 3 and w.resized_at == 1
    import av

    with av.open(str(tmp_path / "b.mp4")) as c:
        assert [(f.width, f.height) for f in c.decode(video=0)] == [(128, 72)] * 3
    # the rates PyAV and numpy give
    from fractions import Fraction

    VideoWriter(tmp_path / "c.mp4", fps=Fraction(30000, 1001)).close()
    VideoWriter(tmp_path / "d.mp4", fps=np.int64(25)).close()
