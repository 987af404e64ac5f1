"""Robot logs for the tests: the bundled clip's frames written with rosbags, as ROS 2 bags
(mcap and sqlite3 storage), a bare .mcap, and a ROS 1 bag; Image or CompressedImage."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def _types(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    return ts, ts.types


def _message(types, image: np.ndarray, *, kind: str, stamp_ns: int, ros1: bool, encoding="bgr8"):
    t = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    hdr = types["std_msgs/msg/Header"]
    header = hdr(seq=0, stamp=t, frame_id="cam") if ros1 else hdr(stamp=t, frame_id="cam")
    if kind == "compressed":
        buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 92])[1]
        return types["sensor_msgs/msg/CompressedImage"](
            header=header, format="jpeg", data=np.frombuffer(buf.tobytes(), np.uint8)
        )
    data = np.ascontiguousarray(image)
    ch = 1 if data.ndim == 2 else data.shape[2]
    return types["sensor_msgs/msg/Image"](
        header=header,
        height=data.shape[0],
        width=data.shape[1],
        encoding=encoding,
        is_bigendian=0,
        step=data.shape[1] * ch * data.itemsize,
        data=data.reshape(-1).view(np.uint8),
    )


def write_log(
    path: Path,
    frames: list[np.ndarray],
    *,
    fmt: str = "mcap",
    kind: str = "compressed",
    topic: str = "/camera/image",
    period_ns: int = 40_000_000,
    stamps: list[int] | None = None,
    extra_topics: tuple[str, ...] = (),
    encoding: str = "bgr8",
    damaged: tuple[int, ...] = (),
) -> Path:
    """Write ``frames`` as a log: ``fmt`` mcap / sqlite3 (ROS 2 bag folders), ros1 (.bag).
    Header stamps every ``period_ns`` from 1 s (or ``stamps``); log times follow them.
    The compressed messages numbered in ``damaged`` hold bytes that do not decode."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer

    ros1 = fmt == "ros1"
    ts, types = _types(ros1)
    msgtype = "sensor_msgs/msg/" + ("CompressedImage" if kind == "compressed" else "Image")
    stamps = stamps or [10**9 + i * period_ns for i in range(len(frames))]
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=8, storage_plugin=plugin)
    with writer as w:
        cons = [w.add_connection(t, msgtype, typestore=ts) for t in (topic, *extra_topics)]
        for i, (image, ns) in enumerate(zip(frames, stamps)):
            msg = _message(types, image, kind=kind, stamp_ns=ns, ros1=ros1, encoding=encoding)
            if i in damaged:
                garbage = np.frombuffer(b"not a jpeg" * 8, np.uint8)
                msg = types[msgtype](header=msg.header, format="jpeg", data=garbage)
            raw = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
            for con in cons:
                w.write(con, 10**9 + i * period_ns, raw)
    return path
