"""Robot logs as frame sources: ROS 2 bags (sqlite3 or mcap storage), ``.mcap`` files and
ROS 1 ``.bag`` files, read with ``rosbags`` (no ROS install needed).

Images come from ``sensor_msgs/Image`` (bgr8, rgb8, bgra8, rgba8, mono8, mono16, the
four 8-bit Bayer patterns, yuv422) or ``sensor_msgs/CompressedImage`` (jpeg, png). Each
frame keeps its stamp: the header's, or the log time when the header's is zero. An
``.mcap`` cut short (a recorder that died) is read up to its last whole chunk.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import ClearlaneError

LOG_SUFFIXES = (".bag", ".mcap")
IMAGE_MSGTYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")

# ROS encoding -> OpenCV conversion. ROS names a Bayer pattern by its first row pair,
# OpenCV by the second row's: rggb is OpenCV's BG (as cv_bridge maps them).
_BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
}
_CHANNELS = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8UC1": 1, "8UC3": 3}
ENCODINGS = (*_CHANNELS, "mono16", "16UC1", *_BAYER, "yuv422", "uyvy", "yuv422_yuy2", "yuyv")


def is_log(path: str | Path) -> bool:
    """A ``.bag`` or ``.mcap`` file, or a ROS 2 bag folder (one holding ``metadata.yaml``)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in LOG_SUFFIXES


@dataclass(frozen=True)
class LogTopic:
    """An image topic of a log: its name, message type and message count."""

    name: str
    msgtype: str
    count: int


def _open(path: Path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ClearlaneError(
            f"{path}: reading robot logs needs the ros extra: pip install 'clearlane[ros]'"
        ) from None

    if not path.exists():
        raise ClearlaneError(f"{path}: no such file or folder")
    # ROS 2 bags without stored definitions (sqlite3) are read with Humble's types
    reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as e:  # rosbags raises its own errors per format
        salvage = _McapSalvage.open(_mcap_file(path), e) if _mcap_file(path) else None
        if salvage is not None:
            return salvage
        hint = " (`rosbag reindex` repairs a ROS 1 bag)" if path.suffix == ".bag" else ""
        raise ClearlaneError(
            f"{path}: cannot read the log ({type(e).__name__}: {_one_line(e)}); a truncated "
            f"or unindexed log?{hint}"
        ) from None
    return reader


@dataclass(frozen=True)
class _Connection:
    id: int
    topic: str
    msgtype: str
    msgcount: int
    encoding: str


class _McapSalvage:
    """The messages of an ``.mcap`` file cut short (a recorder that crashed leaves no
    summary or footer, and rosbags refuses it), read front to back with mcap's stream
    reader up to the cut: what :class:`LogReader` needs of rosbags' reader.

    Attributes:
        damage: what rosbags said, and how many messages were read.
    """

    def __init__(self, path: Path, connections, span, error: BaseException) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.path, self.connections = path, connections
        self.start_time, self.end_time = (span[0] or 0, span[1] or 0)
        self._ros2 = get_typestore(Stores.ROS2_HUMBLE)
        n = sum(c.msgcount for c in connections)
        self.damage = f"{n} messages read before the cut ({_one_line(error).rstrip('.')})"

    @classmethod
    def open(cls, path: Path, error: BaseException):
        """The salvage of ``path``, or None if it holds no ROS image messages either."""
        try:
            channels, counts, span = cls._scan(path)
        except Exception:
            return None
        cons = [
            _Connection(cid, ch.topic, name, counts.get(cid, 0), ch.message_encoding)
            for cid, (ch, name) in channels.items()
            if ch.message_encoding in ("cdr", "ros1") and counts.get(cid)
        ]
        return cls(path, cons, span, error) if cons else None

    @staticmethod
    def _records(path: Path):
        from mcap.stream_reader import StreamReader

        with open(path, "rb") as fh:
            try:
                yield from StreamReader(fh, skip_magic=False).records
            except Exception:  # the cut: mcap raises EndOfFile, McapError or struct errors
                return

    @classmethod
    def _scan(cls, path: Path):
        from mcap.records import Channel, Message, Schema

        schemas, channels, counts, span = {}, {}, {}, [None, None]
        for r in cls._records(path):
            if isinstance(r, Schema):
                schemas[r.id] = r.name
            elif isinstance(r, Channel):
                channels[r.id] = (r, schemas.get(r.schema_id, ""))
            elif isinstance(r, Message):
                counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                lo, hi = span
                span = [r.log_time if lo is None else min(lo, r.log_time), max(hi or 0, r.log_time)]
        return channels, counts, span

    def messages(self, connections):
        from mcap.records import Message

        wanted = {c.id: c for c in connections}
        for r in self._records(self.path):
            if isinstance(r, Message) and r.channel_id in wanted:
                yield wanted[r.channel_id], r.log_time, r.data

    def deserialize(self, raw, msgtype: str):
        return self._ros2.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        pass


def _mcap_file(path: Path) -> Path | None:
    """The one ``.mcap`` file of a log (itself, or a ROS 2 bag folder's only storage file)."""
    if path.is_file():
        return path if path.suffix.lower() == ".mcap" else None
    files = sorted(path.glob("*.mcap")) if path.is_dir() else []
    return files[0] if len(files) == 1 else None


def log_damage(path: str | Path) -> str | None:
    """Why a log could only be read in part (an ``.mcap`` cut short), or None."""
    p = Path(path)
    if _mcap_file(p) is None:
        return None
    try:
        reader = _open(p)
    except ClearlaneError:
        return None
    reader.close()
    return getattr(reader, "damage", None)


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())[:300]


def image_topics(path: str | Path) -> list[LogTopic]:
    """The image topics of a log, by name."""
    reader = _open(Path(path))
    try:
        return _topics(reader)
    finally:
        reader.close()


def _topics(reader) -> list[LogTopic]:
    counts: dict[tuple[str, str], int] = {}
    for c in reader.connections:
        if c.msgtype in IMAGE_MSGTYPES:
            key = (c.topic, c.msgtype)
            counts[key] = counts.get(key, 0) + int(c.msgcount or 0)
    return [LogTopic(t, m, n) for (t, m), n in sorted(counts.items())]


def pick_topic(topics: list[LogTopic], topic: str | None, *, source: str) -> LogTopic:
    """The topic to read: ``topic`` if given, else the only image topic.

    Raises:
        ClearlaneError: no image topic; several and none chosen; an unknown one (the
            message lists the image topics there).
    """
    listed = ", ".join(f"{t.name} ({t.msgtype.rsplit('/', 1)[-1]}, {t.count})" for t in topics)
    if not topics:
        raise ClearlaneError(
            f"{source}: holds no image topic (sensor_msgs/Image or CompressedImage)"
        )
    if topic is None:
        if len(topics) > 1:
            raise ClearlaneError(f"{source}: several image topics; pick one with --topic: {listed}")
        return topics[0]
    for t in topics:
        if t.name == topic:
            return t
    raise ClearlaneError(f"{source}: no image topic '{topic}'; its image topics: {listed}")


class DamagedMessage(ClearlaneError):
    """An image message whose data does not decode or fit its stated size: damage in
    that message, where an encoding clearlane lacks fails every message alike. ``why``
    is the message's fault without its source."""

    def __init__(self, source: str, why: str) -> None:
        super().__init__(f"{source}: {why}")
        self.why = why


def to_bgr(msg, msgtype: str, *, source: str = "message") -> np.ndarray:
    """A ``sensor_msgs`` Image or CompressedImage as (H, W, 3) uint8 BGR.

    Raises:
        ClearlaneError: an encoding clearlane does not convert; :class:`DamagedMessage`
            for data that does not decode or fit the stated size.
    """
    if msgtype.endswith("CompressedImage"):
        img = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise DamagedMessage(source, f"CompressedImage ('{msg.format}') does not decode")
        return img
    enc, h, w, step = str(msg.encoding), int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, np.uint8)
    if enc not in ENCODINGS:
        raise ClearlaneError(
            f"{source}: image encoding '{enc}' is not one clearlane converts "
            f"({', '.join(ENCODINGS)})"
        )
    bpp = 2 if enc in ("mono16", "16UC1", "yuv422", "uyvy", "yuv422_yuy2", "yuyv") else 1
    ch = _CHANNELS.get(enc, 1)
    if h <= 0 or w <= 0 or step < w * ch * bpp or data.size < h * step:
        raise DamagedMessage(source, f"{w}x{h} {enc} image with {data.size} bytes (step {step})")
    rows = data[: h * step].reshape(h, step)
    if enc in ("mono16", "16UC1"):
        px = rows[:, : w * 2].copy().view(">u2" if msg.is_bigendian else "<u2")
        from .sources import sensor_bits  # a 12-bit camera's mono16 is white at 4095

        return cv2.cvtColor((px >> (sensor_bits(px) - 8)).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    if enc in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv"):
        code = cv2.COLOR_YUV2BGR_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUYV
        return cv2.cvtColor(rows[:, : w * 2].reshape(h, w, 2), code)
    px = rows[:, : w * ch].reshape(h, w, ch) if ch > 1 else rows[:, :w]
    if enc in _BAYER:
        return cv2.cvtColor(np.ascontiguousarray(px), _BAYER[enc])
    if ch == 1:
        return cv2.cvtColor(px, cv2.COLOR_GRAY2BGR)
    if enc == "rgb8":
        return cv2.cvtColor(px, cv2.COLOR_RGB2BGR)
    if enc == "bgra8":
        return cv2.cvtColor(px, cv2.COLOR_BGRA2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(px, cv2.COLOR_RGBA2BGR)
    return np.ascontiguousarray(px)


def stamp_ns(msg, log_time_ns: int) -> int:
    """The header stamp in nanoseconds, or the log time when the header's is zero."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is not None:
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        if ns > 0:
            return ns
    return int(log_time_ns)


class LogReader:
    """The frames of one image topic of a log, in log order, decoded on a background
    thread (in line under a one-thread budget, as :class:`~clearlane.io.sources.VideoReader`).

    Args:
        path: a ROS 2 bag folder, a ``.mcap`` file or a ROS 1 ``.bag``.
        topic: the image topic; None takes the only one.
        damaged: when given, a message whose image does not decode
            (:class:`DamagedMessage`) is skipped and described here, as a video's damaged
            packets are (:class:`~clearlane.io.sources.VideoReader`); frames stay numbered
            in the order they are yielded. Else it ends the reading.

    Attributes:
        topic: the :class:`LogTopic` read.
        frame_count: messages on it.
        fps: the rate its log times imply (messages / duration; 25 if unknown).

    Raises:
        ClearlaneError: unreadable log, no or ambiguous image topic.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        topic: str | None = None,
        buffer: int = 8,
        damaged: list[str] | None = None,
    ) -> None:
        self.path = Path(path)
        self.damaged = damaged
        self._reader = _open(self.path)
        try:
            self.topic = pick_topic(_topics(self._reader), topic, source=str(self.path))
        except ClearlaneError:
            self._reader.close()
            raise
        self._connections = [
            c
            for c in self._reader.connections
            if c.topic == self.topic.name and c.msgtype == self.topic.msgtype
        ]
        self.frame_count = self.topic.count
        self.fps = self._rate()
        self._buffer = buffer
        self._stem = self.path.stem if self.path.is_file() else self.path.name

    def _rate(self) -> float:
        n = self.frame_count
        span = (self._reader.end_time - self._reader.start_time) / 1e9
        return float(np.clip((n - 1) / span, 1.0, 240.0)) if n > 1 and span > 0 else 25.0

    def close(self) -> None:
        self._reader.close()

    def messages(self) -> Iterator[tuple[int, object]]:
        """(log time ns, deserialized message) in log order, on this thread."""
        try:
            for con, t, raw in self._reader.messages(connections=self._connections):
                yield t, self._reader.deserialize(raw, con.msgtype)
        except ClearlaneError:
            raise
        except Exception as e:  # a truncated chunk, a corrupt record
            raise ClearlaneError(
                f"{self.path}: the log broke off ({type(e).__name__}: {_one_line(e)})"
            ) from None

    def _frames(self) -> Iterator:
        """Frames in log order, stamps as recorded (a run says where they go back). Images
        are decoded on a small pool, a few messages ahead: one JPEG decoder thread kept
        reading a log 8-15 % behind PyAV's frame-threaded H.264 decoding of the same frames."""
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        from ..threads import thread_limit
        from .sources import Frame

        def decode(i, msg):
            try:
                return to_bgr(msg, self.topic.msgtype, source=f"{self.path} {self.topic.name} #{i}")
            except DamagedMessage as e:
                if self.damaged is None:
                    raise
                return e

        def frames(decoded) -> Iterator:
            k = 0
            for i, ns, image in decoded:
                if isinstance(image, DamagedMessage):
                    self.damaged.append(f"message #{i}: {image.why}")
                    continue
                yield Frame(k, image, f"{self._stem}_{k:06d}", stamp_ns=ns)
                k += 1

        threads = thread_limit() or 2
        if threads == 1:
            yield from frames(
                (i, stamp_ns(msg, t), decode(i, msg)) for i, (t, msg) in enumerate(self.messages())
            )
            return

        def ahead(pool) -> Iterator:
            pending: deque = deque()
            for i, (t, msg) in enumerate(self.messages()):
                pending.append((i, stamp_ns(msg, t), pool.submit(decode, i, msg)))
                if len(pending) > 2 * threads:
                    j, ns, fut = pending.popleft()
                    yield j, ns, fut.result()
            while pending:
                j, ns, fut = pending.popleft()
                yield j, ns, fut.result()

        with ThreadPoolExecutor(threads, thread_name_prefix="log-decode") as pool:
            yield from frames(ahead(pool))

    def sample(self, n: int) -> list[np.ndarray]:
        """Up to ``n`` frames spread through the topic, decoding only those."""
        from ..camera.auto import evenly

        want = set(evenly(max(self.frame_count, 1), n).tolist())
        need, out, damaged = len(want), [], []
        for i, (_t, msg) in enumerate(self.messages()):
            if i in want:
                try:
                    out.append(to_bgr(msg, self.topic.msgtype, source=f"{self.path} #{i}"))
                except DamagedMessage as e:  # the run skips it too: the next one serves
                    damaged.append(e)
                    want.add(i + 1)
                    continue
                if len(out) == need:
                    break
        if not out and damaged:
            raise damaged[0]
        return out

    def __iter__(self) -> Iterator:
        from .sources import run_ahead

        return run_ahead(self._frames, buffer=self._buffer, close=self.close)
