"""``lanes.mcap``: a run's lanes in the form robotics tools open (Foxglove), at the input's
stamps. JSON-encoded messages with JSON schemas, on three topics:

- ``/clearlane/annotations``: ``foxglove.ImageAnnotations``, the lane lines as polylines in
  image pixels and a line of text, to lay over the input's image topic in an Image panel;
- ``/clearlane/image``: ``foxglove.CompressedImage``, the annotated frame (JPEG);
- ``/clearlane/lanes``: ``clearlane.Lanes``, the per-frame record of ``lanes.jsonl``.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import cv2
import numpy as np

from ..errors import ClearlaneError, write_error

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_POINT = {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}
_COLOR = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("r", "g", "b", "a")},
}
# The parts of Foxglove's schemas these messages use (https://docs.foxglove.dev, "Message
# schemas"): field names, and PointsAnnotationType LINE_STRIP = 3.
IMAGE_ANNOTATIONS_SCHEMA = {
    "title": "foxglove.ImageAnnotations",
    "type": "object",
    "properties": {
        "circles": {"type": "array", "items": {"type": "object"}},
        "points": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "type": {"type": "integer"},
                    "points": {"type": "array", "items": _POINT},
                    "outline_color": _COLOR,
                    "outline_colors": {"type": "array", "items": _COLOR},
                    "fill_color": _COLOR,
                    "thickness": {"type": "number"},
                },
            },
        },
        "texts": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "timestamp": _TIME,
                    "position": _POINT,
                    "text": {"type": "string"},
                    "font_size": {"type": "number"},
                    "text_color": _COLOR,
                    "background_color": _COLOR,
                },
            },
        },
    },
}
COMPRESSED_IMAGE_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
_NUM = {"type": ["number", "null"]}
LANES_SCHEMA = {
    "title": "clearlane.Lanes",
    "description": "One frame's lanes, as a line of clearlane's lanes.jsonl",
    "type": "object",
    "properties": {
        "frame": {"type": "integer"},
        "stamp_ns": {"type": ["integer", "null"]},
        "found": {"type": "boolean"},
        "plausible": {"type": "boolean"},
        "origin": {"type": "string", "enum": ["search", "prior", "predicted", "none"]},
        "confidence": {"type": "number"},
        "curvature_m": _NUM,
        "offset_m": _NUM,
        "width_m": _NUM,
        "left": {"type": ["object", "null"]},
        "right": {"type": ["object", "null"]},
        "left_image_px": {"type": ["array", "null"]},
        "right_image_px": {"type": ["array", "null"]},
        "timings_ms": {"type": "object"},
        "status": {"type": "string"},
        "rain_score": _NUM,
        "derained": {"type": "boolean"},
        "derain_ran": {"type": "boolean"},
        "name": {"type": "string"},
    },
    "required": ["frame", "found", "origin", "confidence"],
}
LEFT_RGBA = {"r": 1.0, "g": 0.85, "b": 0.1, "a": 1.0}
RIGHT_RGBA = {"r": 0.2, "g": 0.55, "b": 1.0, "a": 1.0}


def _time(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def annotations(record: dict) -> dict:
    """The ``foxglove.ImageAnnotations`` of one lane record (at its ``stamp_ns``)."""
    t = _time(record.get("stamp_ns") or 0)
    points = []
    for key, colour in (("left_image_px", LEFT_RGBA), ("right_image_px", RIGHT_RGBA)):
        line = record.get(key)
        if line:
            points.append(
                {
                    "timestamp": t,
                    "type": 3,  # LINE_STRIP
                    "points": [{"x": float(x), "y": float(y)} for x, y in line],
                    "outline_color": colour,
                    "outline_colors": [],
                    "fill_color": {"r": 0, "g": 0, "b": 0, "a": 0},
                    "thickness": 4.0,
                }
            )
    if record.get("found"):
        text = (
            f"offset {record['offset_m']:+.2f} m  width {record['width_m']:.2f} m  "
            f"conf {record['confidence']:.2f}  {record['origin']}"
        )
    else:
        text = f"lanes lost ({record.get('origin', 'none')})"
    if record.get("derained"):
        text += "  derained"
    texts = [
        {
            "timestamp": t,
            "position": {"x": 12.0, "y": 30.0},
            "text": text,
            "font_size": 22.0,
            "text_color": {"r": 1, "g": 1, "b": 1, "a": 1},
            "background_color": {"r": 0, "g": 0, "b": 0, "a": 0.6},
        }
    ]
    return {"circles": [], "points": points, "texts": texts}


class LanesMcapWriter:
    """Writes ``lanes.mcap`` frame by frame (as ``<name>.part``, renamed when complete).

    Args:
        path: the file.
        frame_id: the image frame the annotated pictures belong to.
        jpeg_quality: of the annotated frames.
    """

    def __init__(self, path: str | Path, *, frame_id: str = "camera", jpeg_quality: int = 85):
        try:
            from mcap.writer import Writer
        except ImportError:
            raise ClearlaneError(
                "writing lanes.mcap needs the ros extra: pip install 'clearlane[ros]'"
            ) from None

        self.path = Path(path)
        self._tmp = self.path.with_name(self.path.name + ".part")
        try:
            self._fh = open(self._tmp, "wb")
        except OSError as e:
            raise write_error(self.path, e) from None
        self._w = Writer(self._fh)
        self._w.start(profile="", library="clearlane")
        self.frame_id, self.quality = frame_id, jpeg_quality
        self._ch = {}
        for topic, schema in (
            ("/clearlane/annotations", IMAGE_ANNOTATIONS_SCHEMA),
            ("/clearlane/image", COMPRESSED_IMAGE_SCHEMA),
            ("/clearlane/lanes", LANES_SCHEMA),
        ):
            sid = self._w.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._ch[topic] = self._w.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        self._seq = 0
        self._closed = False

    def _put(self, topic: str, ns: int, msg: dict) -> None:
        try:
            self._w.add_message(
                channel_id=self._ch[topic],
                log_time=ns,
                publish_time=ns,
                data=json.dumps(msg, separators=(",", ":")).encode(),
                sequence=self._seq,
            )
        except OSError as e:
            raise write_error(self.path, e) from None

    def write(self, record: dict, lanes_image: np.ndarray | None = None) -> None:
        """One frame: its annotations and record, and the annotated image if given."""
        ns = int(record.get("stamp_ns") or 0)
        self._put("/clearlane/annotations", ns, annotations(record))
        self._put("/clearlane/lanes", ns, record)
        if lanes_image is not None:
            ok, buf = cv2.imencode(".jpg", lanes_image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if ok:
                self._put(
                    "/clearlane/image",
                    ns,
                    {
                        "timestamp": _time(ns),
                        "frame_id": self.frame_id,
                        "data": base64.b64encode(buf.tobytes()).decode(),
                        "format": "jpeg",
                    },
                )
        self._seq += 1

    def close(self, *, complete: bool = True) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._w.finish()
            self._fh.close()
        except OSError as e:
            self._tmp.unlink(missing_ok=True)
            if complete:
                raise write_error(self.path, e) from None
            return
        if complete:
            self._tmp.replace(self.path)
        else:
            self._tmp.unlink(missing_ok=True)
