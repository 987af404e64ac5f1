"""Output writers: H.264 video (on a thread), JSON lines, images.

Every writer writes to ``<name>.part`` and renames to the real name only on a successful
``close()``, so a failed run never leaves a file that looks complete; a failed one removes
its ``.part`` (on a full disk it holds the space the user needs back). A write that fails
(a full disk, a read-only folder) is a :class:`ClearlaneError` naming the file.
"""

from __future__ import annotations

import contextlib
import json
import math
import numbers
import queue
import threading
from pathlib import Path

import cv2
import numpy as np

from ..errors import ClearlaneError, write_error


def _part(path: Path) -> Path:
    return path.with_name(path.name + ".part")


def _discard(path: Path) -> None:
    with contextlib.suppress(OSError):
        _part(path).unlink(missing_ok=True)


def check_not_input(out: str | Path, *inputs: str | Path) -> None:
    """Refuse to write over an input: a file given as input, or an existing file in a
    folder given as input (ground-truth images, chessboard photos, label files). Folder
    inputs are read at their top level only, so a file in a subfolder (an earlier run's
    ``-o frames/out``) is no input: refusing it made a command fail the second time.

    Raises:
        ClearlaneError: naming the output and what to do.
    """
    o = Path(out)
    if not o.exists():
        return
    target = o.resolve()
    for i in map(Path, inputs):
        if not i.exists():
            continue
        src = i.resolve()
        if target == src or (i.is_dir() and target.parent == src and o.is_file()):
            raise ClearlaneError(
                f"{out}: would overwrite an input ({i}); choose another output path"
            )


def check_writable(path: str | Path, *, folder: bool = False, option: str = "-o") -> None:
    """Refuse, before any work, an output that cannot be written: below a file, on a
    read-only file system, or where this user may not write (a long evaluation found out
    only when it saved its scores). ``folder``: ``path`` is a folder to create or fill,
    else a file to write; ``option``: the option that named it, for the hint.

    Raises:
        ClearlaneError: naming the output, the reason and the option to change.
    """
    import os

    p = Path(path).absolute()
    hint = f"; choose another path for {option}"
    if not folder and p.is_dir():
        raise ClearlaneError(f"{path}: is a folder; give {option} a file name")
    where = p if folder else p.parent
    while not where.exists():
        where = where.parent
    if not where.is_dir():
        raise ClearlaneError(f"{path}: cannot be written: {where} is a file, not a folder{hint}")
    if os.statvfs(where).f_flag & os.ST_RDONLY:
        raise ClearlaneError(
            f"{path}: cannot be written: {where} is on a read-only file system{hint}"
        )
    if not os.access(where, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ClearlaneError(f"{path}: cannot be written: no permission in {where}{hint}")


class JsonlWriter:
    """One JSON object per line, written buffered to ``<path>.part``: renamed to ``path`` by
    ``close()``, removed by ``close(complete=False)``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(_part(self.path), "w", encoding="utf-8")
        except OSError as e:
            raise write_error(self.path, e) from None
        self.count = 0

    def write(self, record: dict) -> None:
        try:
            self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        except OSError as e:
            raise write_error(self.path, e) from None
        self.count += 1

    def close(self, *, complete: bool = True) -> None:
        if self._fh.closed:
            return
        try:
            self._fh.close()
        except OSError as e:  # the last buffered lines did not fit
            if complete:
                _discard(self.path)
                raise write_error(self.path, e) from None
        if complete:
            _part(self.path).replace(self.path)
        else:
            _discard(self.path)

    def __enter__(self) -> JsonlWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(complete=exc_type is None)


#: x264's preset for annotated videos, chosen by measurement (benchmarks/video_path.py,
#: docs/benchmarks.md): speed against file size at one quality (crf).
X264_PRESET = "ultrafast"
#: The videos' clock, ticks per second (MPEG's 90 kHz): frame times to 11 us.
PTS_HZ = 90000
#: A step between frame stamps longer than this (or 30 frame periods) is a break in the
#: clock, not a pause to show.
MAX_GAP_S = 2.0
#: x264's constant quantiser for the annotated video (lanes drawn over the frames). At
#: ``ultrafast``, crf's rate control is a fifth of the encoder's time (its look at each
#: frame's complexity): qp 26 encoded a 1280x720 frame in 3.8 against 4.8 ms at crf 26,
#: with files of the same size (13.3 against 13.7 kB a frame) and the same Y-PSNR against
#: the drawn frames (40.9 against 41.1 dB; docs/benchmarks.md, session 21). Videos that
#: are results themselves (``derain``, ``synth``) keep crf 23.
ANNOTATED_QP = 26


class VideoWriter:
    """H.264 (libx264 inside PyAV) mp4 writer; encoding runs on a background thread (in
    line under a one-thread budget, :func:`clearlane.threads.set_threads`).

    Frames keep the times they are given (:meth:`write`'s ``stamp_ns``): a phone's clip
    of variable frame rate comes out in step with its input. Frames without one follow the
    last at ``1 / fps``.

    Args:
        path: output .mp4.
        fps: frame rate (the nominal one, and the step for frames without a time).
        crf: x264 quality (lower is better and bigger; 23 is x264's default).
        qp: a constant quantiser instead of ``crf`` (cheaper: no rate control), for
            videos of drawings over frames (:data:`ANNOTATED_QP`).
        preset: x264's speed preset (default :data:`X264_PRESET`).

    Frames of another size than the first are scaled to it (``resized_at`` says where
    the first was); an odd side loses its last row or column (H.264 in yuv420p holds
    whole 2x2 blocks).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        fps: float,
        crf: int = 23,
        qp: int | None = None,
        preset: str | None = None,
        buffer: int = 16,
    ) -> None:
        from ..threads import thread_limit

        if isinstance(fps, bool) or not (
            isinstance(fps, numbers.Real) and math.isfinite(fps) and fps > 0
        ):
            raise ClearlaneError(f"{path}: frame rate {fps!r}: give frames per second, > 0")
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise write_error(self.path, e) from None
        self.fps = fps
        self.crf, self.qp = crf, qp
        self.preset = preset or X264_PRESET
        self._q: queue.Queue = queue.Queue(maxsize=buffer)
        self._closing = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._inline = thread_limit() == 1
        self._container = self._stream = None
        self.count = 0
        self._first_ns: int | None = None  # the stamp at the video's 0 (moved by breaks)
        self._last_pts = -1
        self.breaks = 0  # stamps that jumped back or far ahead (see _pts)
        self._shape: tuple[int, ...] | None = None  # the first frame's: every frame's
        self._closed = False
        self.resized_at: int | None = None  # the first frame of another size, scaled

    def _open(self, first: np.ndarray) -> None:
        from fractions import Fraction

        import av

        from ..threads import codec_threads

        h, w = first.shape[:2]
        # the index first (faststart), so that a browser plays the video as it loads
        self._container = av.open(
            str(_part(self.path)), mode="w", format="mp4", options={"movflags": "+faststart"}
        )
        stream = self._container.add_stream(
            "libx264", rate=Fraction(self.fps).limit_denominator(1001)
        )
        stream.width, stream.height = w - w % 2, h - h % 2
        stream.pix_fmt = "yuv420p"
        # MPEG's 90 kHz clock: any frame time to 11 us, a constant rate included
        stream.codec_context.time_base = Fraction(1, PTS_HZ)
        rate = {"crf": str(self.crf)} if self.qp is None else {"qp": str(self.qp)}
        stream.options = {**rate, "preset": self.preset}
        threads = codec_threads()
        if threads:
            stream.options = {**stream.options, "threads": str(threads)}
        self._stream = stream

    def _pts(self, stamp_ns: int | None) -> int:
        """The frame's time in 90 kHz ticks, the first frame at 0: from its stamp, or one
        frame period after the last. A stamp at or before the last one, or more than
        :data:`MAX_GAP_S` (or 30 periods) after it, is a break in the clock (a reset, a
        paused stream, a log stitched from two): the frame goes one period after the last
        and later stamps count from there, so one break neither stacks the rest on one
        instant nor holds a frame for an hour. ``breaks`` counts them."""
        step = max(1, round(PTS_HZ / self.fps))
        nxt = 0 if self._last_pts < 0 else self._last_pts + step
        if stamp_ns is None:
            pts = nxt
        else:
            pts = (
                None
                if self._first_ns is None
                else round((stamp_ns - self._first_ns) * PTS_HZ / 1e9)
            )
            gap = max(MAX_GAP_S * PTS_HZ, 30 * step)
            if pts is not None and not 0 < pts - self._last_pts <= gap:
                self.breaks += 1
                pts = None
            if pts is None:  # the first stamp, or a break: it lands where a frame would
                self._first_ns = stamp_ns - round(nxt * 1e9 / PTS_HZ)
                pts = nxt
        self._last_pts = max(pts, self._last_pts + 1)
        return self._last_pts

    def _encode(self, item: tuple[np.ndarray, int | None] | None) -> None:
        from fractions import Fraction

        import av

        stream = self._stream
        if item is None:  # flush
            for packet in stream.encode():
                self._container.mux(packet)
            self._container.close()
            return
        frame, stamp_ns = item
        frame = np.ascontiguousarray(frame[: stream.height, : stream.width])
        # OpenCV's BT.601 conversion to the encoder's planes: 2.7x faster than PyAV's
        # swscale from bgr24 (1.4 vs 3.7 ms at 1280x720), within a level or two
        yuv = cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420)
        vf = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        vf.pts, vf.time_base = self._pts(stamp_ns), Fraction(1, PTS_HZ)
        for packet in stream.encode(vf):
            self._container.mux(packet)

    def _next(self) -> np.ndarray | None:
        """The next frame, or None at the end. Polls rather than waiting for a wake-up:
        a signal raised in the producer's thread inside the queue's own locking (Ctrl-C,
        SIGTERM as an interrupt) can lose one, and the end mark with it."""
        while True:
            try:
                return self._q.get(timeout=0.2)
            except queue.Empty:
                if self._closing.is_set() and self._q.empty():
                    return None

    def _run(self, first: tuple[np.ndarray, int | None]) -> None:
        frame = first
        try:
            self._open(first[0])
            while frame is not None:
                self._encode(frame)
                frame = self._next()
            self._encode(None)
        except BaseException as e:
            self._error = e
            # drain so the producer never blocks, up to the end mark (unless the flush
            # after it failed: then it was taken already)
            while frame is not None:
                frame = self._next()

    def _failure(self) -> ClearlaneError:
        e = self._error
        if isinstance(e, OSError) and e.errno is not None:  # PyAV's errors carry errno
            return write_error(self.path, e)
        return ClearlaneError(f"{self.path}: video encoding failed ({e})")

    def write(self, image: np.ndarray, *, stamp_ns: int | None = None) -> None:
        """Queue one (H, W, 3) uint8 BGR frame, shown at ``stamp_ns`` (ns, any origin: the
        first frame's stamp is the video's 0) or one period after the last frame."""
        if self._error is not None:
            raise self._failure()
        if self._closed:
            raise ClearlaneError(f"{self.path}: written to after close()")
        a = np.asarray(image)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or min(a.shape[:2]) < 2:
            # said here, not as an OpenCV error from the encoder's thread at close()
            raise ClearlaneError(
                f"{self.path}: a frame must be (H, W, 3) uint8 BGR of 2x2 px or more, not "
                f"{a.dtype} {a.shape} (clearlane.to_bgr8 converts grey, float and 16-bit)"
            )
        if self._shape is None:
            self._shape = a.shape
        elif a.shape != self._shape:
            # one H.264 stream holds one size: later frames are scaled to the first's
            # (a clip whose resolution changes part-way, derained or given rain)
            if self.resized_at is None:
                self.resized_at = self.count
            image = cv2.resize(a, self._shape[1::-1], interpolation=cv2.INTER_AREA)
        if self._inline:
            try:
                if self._container is None:
                    self._open(image)
                self._encode((image, stamp_ns))
            except Exception as e:
                self._error = e
                raise self._failure() from None
        elif self._thread is None:
            first = (image.copy(), stamp_ns)
            self._thread = threading.Thread(target=self._run, args=(first,), daemon=True)
            self._thread.start()
        else:
            self._q.put((image, stamp_ns))
        self.count += 1

    def close(self, *, complete: bool = True) -> None:
        self._closed = True
        if self._inline:
            if self._container is None:
                return
            if self._error is None:
                try:
                    self._encode(None)
                except Exception as e:
                    self._error = e
            else:
                try:
                    self._container.close()
                except Exception:  # the encoding error is the one to report
                    pass
            self._container = None
        else:
            if self._thread is None:
                return
            self._closing.set()
            try:
                self._q.put(None, timeout=1.0)
            except queue.Full:  # the encoder ends on the closing flag once it has drained
                pass
            self._thread.join()
            self._thread = None
        if self._error is not None:
            _discard(self.path)
            raise self._failure()
        if complete:
            _part(self.path).replace(self.path)
        else:
            _discard(self.path)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # Ctrl-C (and SIGTERM, raised as it) keeps the frames written: a playable video
        self.close(complete=exc_type is None or issubclass(exc_type, KeyboardInterrupt))


def _write_atomically(path: Path, data: bytes) -> Path:
    """``data`` to ``path`` under a temporary name, then renamed: a full disk leaves the old
    file or none, never a cut one; a failure is a :class:`WriteError` naming the file."""
    tmp = _part(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:  # not ndarray.tofile: its errors lose the errno
            fh.write(data)
        tmp.replace(path)
    except OSError as e:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise write_error(path, e) from None
    return path


def write_text(path: str | Path, text: str) -> Path:
    """Write a text file (UTF-8) atomically."""
    return _write_atomically(Path(path), text.encode("utf-8"))


def write_image(path: str | Path, image: np.ndarray) -> Path:
    """Write an image atomically (temporary name, then rename). A float image (0..1) goes
    to TIFF as float and to PNG as 16 bit; OpenCV would write it to PNG as 8 bit unscaled,
    0.7 as 1 (black)."""
    path = Path(path)
    suffix = (path.suffix or ".png").lower()
    if image.dtype.kind == "f" and suffix not in (".tif", ".tiff"):
        full = 65535 if suffix == ".png" else 255
        image = np.round(np.clip(np.nan_to_num(image), 0, 1) * full).astype(
            np.uint16 if full == 65535 else np.uint8
        )
    ok, buf = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise ClearlaneError(f"{path}: cannot encode an image with this extension")
    return _write_atomically(path, buf.tobytes())
