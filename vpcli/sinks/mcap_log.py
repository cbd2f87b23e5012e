"""The control series (and optionally images and layers) as an MCAP file Foxglove opens.

Topics (a public interface; docs/outputs.md describes each):
- ``/vp/control``: JSON messages with the JSON schema ``vpcli.Control`` (the CSV columns,
  plus ``timestamp`` as Foxglove's ``{sec, nsec}`` and ``timestamp_ns_str``, the exact
  nanoseconds as a decimal string that survives a JSON parser using doubles).
- ``/vp/camera/image`` (with images): ``foxglove.CompressedImage`` protobuf, JPEG, the
  processed gray image (optionally downscaled).
- ``/vp/dominant_plane`` (with layers): ``foxglove.CompressedImage`` protobuf, PNG mono8,
  255 plane / 0 obstacle, at processing resolution.
- ``/vp/field/planar_flow``, ``/vp/field/gradient``, ``/vp/field/potential`` (with layers):
  ``foxglove.ImageAnnotations`` protobuf, the arrows of the fields as line lists.
Log and publish times are the frame timestamps on the input's time base.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

import numpy as np

from vpcli import __version__
from vpcli.core.records import FrameResult, Layers
from vpcli.errors import OutputError
from vpcli.files import PartFileWriter, part_path
from vpcli.sinks.control_series import (
    COLUMNS,
    control_row,
    json_properties,
)
from vpcli.sinks.display import (
    arrow_segments,
    downscale,
    encode_jpeg,
    encode_png,
    shown_fields,
)

CONTROL_TOPIC = "/vp/control"
IMAGE_TOPIC = "/vp/camera/image"
PLANE_TOPIC = "/vp/dominant_plane"
FIELD_TOPICS: dict[str, str] = {
    "planar_flow": "/vp/field/planar_flow",
    "gradient": "/vp/field/gradient",
    "potential": "/vp/field/potential",
}
"""Layer name (a ``Layers`` field) to its annotation topic."""
FIELD_COLORS: dict[str, tuple[float, float, float, float]] = {
    "planar_flow": (0.27, 0.63, 1.0, 1.0),
    "gradient": (1.0, 0.67, 0.16, 1.0),
    "potential": (1.0, 1.0, 1.0, 1.0),
}
"""Arrow colours (RGBA, 0..1), as in the Rerun recording."""
CONTROL_SCHEMA_NAME = "vpcli.Control"
PLANE_FRAME_ID = "camera"
CHUNK_SIZE_BYTES = 64 * 1024
METADATA_NAME = "vpcli"
IMAGE_JPEG_QUALITY = 80
"""JPEG quality of the ``/vp/camera/image`` frames."""
NS_PER_S = 1_000_000_000


def control_schema() -> dict[str, Any]:
    """Return the JSON schema of the ``/vp/control`` messages."""
    props = json_properties()
    props["timestamp"] = {
        "type": "object",
        "title": "time",
        "description": "frame time as Foxglove's time: seconds and nanoseconds",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
        "required": ["sec", "nsec"],
    }
    props["timestamp_ns_str"] = {
        "type": "string",
        "pattern": "^-?[0-9]+$",
        "description": "timestamp_ns as a decimal string: exact in any JSON parser",
    }
    return {
        "title": CONTROL_SCHEMA_NAME,
        "description": "Visual-potential control force and motion command for one analysed frame.",
        "type": "object",
        "properties": props,
        "required": [*COLUMNS, "timestamp", "timestamp_ns_str"],
    }


def time_fields(timestamp_ns: int) -> dict[str, Any]:
    """Return the ``timestamp`` ({sec, nsec}) and ``timestamp_ns_str`` forms of a time."""
    sec, nsec = divmod(int(timestamp_ns), NS_PER_S)
    return {"timestamp": {"sec": sec, "nsec": nsec}, "timestamp_ns_str": str(int(timestamp_ns))}


def control_message(result: FrameResult) -> dict[str, Any]:
    """Return the ``/vp/control`` message of one result: the CSV row plus the time forms."""
    return {**control_row(result), **time_fields(result.timestamp_ns)}


def field_segments(layers: Layers, grid_step_px: int) -> dict[str, np.ndarray]:
    """Return the line-list points of each field's shown arrows, in processed-image pixels."""
    origins, vectors, _scale = shown_fields(layers, grid_step_px)
    return {name: arrow_segments(origins, v) for name, v in vectors.items()}


POINT2_FIELD = np.dtype(
    [("tag", "u1"), ("size", "u1"), ("x_tag", "u1"), ("x", "<f8"), ("y_tag", "u1"), ("y", "<f8")]
)
"""One foxglove.Point2 (double x = 1, double y = 2) in field 3 of a PointsAnnotation, encoded."""


def point2_field(points: np.ndarray) -> bytes:
    """Return (N, 2) points as the wire bytes of PointsAnnotation's repeated ``points`` field.

    Adding the points one by one through protobuf costs about 1 microsecond each (5 ms a
    frame with the layers); merging these bytes gives the same message.
    """
    out = np.empty(len(points), POINT2_FIELD)
    out["tag"], out["size"] = (3 << 3) | 2, POINT2_FIELD.itemsize - 2
    out["x_tag"], out["y_tag"] = (1 << 3) | 1, (2 << 3) | 1
    out["x"], out["y"] = points[:, 0], points[:, 1]
    return out.tobytes()


class McapSinkBase(PartFileWriter):
    """What both MCAP writers (Foxglove's encodings and ROS 2's) are given and keep."""

    def __init__(
        self,
        path: Path,
        *,
        layers: bool = False,
        images: bool = False,
        image_scale: float = 1.0,
        grid_step_px: int = 16,
        metadata: dict[str, str] | None = None,
    ) -> None:
        self.path = path
        self.layers = layers
        self.images = images
        self.image_scale = image_scale
        self.grid_step_px = grid_step_px
        self.metadata = metadata or {}
        self._file: IO[bytes] | None = None
        self._writer: Any = None
        self._seq = 0

    def _complete(self) -> bool:
        """Write the summary and footer and close the file."""
        if self._file is None:
            return False
        f, self._file = self._file, None
        if self._writer is not None:
            self._writer.finish()
        f.close()
        return True


class McapSink(McapSinkBase):
    """Context manager writing ``analysis.mcap``; the summary is written on every exit."""

    def __init__(self, path: Path, **options: Any) -> None:
        super().__init__(path, **options)
        self._channels: dict[str, int] = {}
        self._image_cls: Any = None
        self._annotation_cls: Any = None
        self._points_cls: Any = None

    def __enter__(self) -> McapSink:
        """Create the file under its temporary name and register schemas and channels."""
        from mcap.well_known import MessageEncoding, SchemaEncoding
        from mcap.writer import CompressionType, Writer

        try:
            self._file = part_path(self.path).open("wb")
            w = Writer(self._file, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
            w.start(profile="", library=f"vpcli/{__version__}")
            schema_id = w.register_schema(
                name=CONTROL_SCHEMA_NAME,
                encoding=SchemaEncoding.JSONSchema,
                data=json.dumps(control_schema(), sort_keys=True).encode(),
            )
            self._channels[CONTROL_TOPIC] = w.register_channel(
                topic=CONTROL_TOPIC, message_encoding=MessageEncoding.JSON, schema_id=schema_id
            )
            if self.images or self.layers:
                self._register_protobuf(w)
            if self.metadata:
                w.add_metadata(METADATA_NAME, dict(self.metadata))
            self._writer = w
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from exc
        return self

    def _register_protobuf(self, w: Any) -> None:
        """Register the Foxglove protobuf schemas and the image and layer channels."""
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
        from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
        from mcap.well_known import MessageEncoding
        from mcap_protobuf.schema import register_schema

        self._image_cls = CompressedImage
        image_schema = register_schema(w, CompressedImage)
        topics = ([IMAGE_TOPIC] if self.images else []) + ([PLANE_TOPIC] if self.layers else [])
        for topic in topics:
            self._channels[topic] = w.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=image_schema
            )
        if self.layers:
            self._annotation_cls, self._points_cls = ImageAnnotations, PointsAnnotation
            annotation_schema = register_schema(w, ImageAnnotations)
            for topic in FIELD_TOPICS.values():
                self._channels[topic] = w.register_channel(
                    topic=topic,
                    message_encoding=MessageEncoding.Protobuf,
                    schema_id=annotation_schema,
                )

    def write(self, result: FrameResult) -> None:
        """Write the control message (and images and layers, if asked) of one frame."""
        assert self._writer is not None
        t = result.timestamp_ns
        data = json.dumps(control_message(result), separators=(",", ":")).encode()
        try:
            self._add(CONTROL_TOPIC, t, data)
            lay = result.layers
            if lay is not None and self.images:
                jpeg = encode_jpeg(downscale(lay.image, self.image_scale), IMAGE_JPEG_QUALITY)
                self._add(IMAGE_TOPIC, t, self._image(t, jpeg, "jpeg"))
            if lay is not None and self.layers:
                self._add(PLANE_TOPIC, t, self._image(t, encode_png(lay.dominant_plane), "png"))
                segments = field_segments(lay, self.grid_step_px)
                for name, topic in FIELD_TOPICS.items():
                    self._add(topic, t, self._annotations(t, segments[name], FIELD_COLORS[name]))
        except ValueError as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from exc
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from exc
        self._seq += 1

    def _add(self, topic: str, t: int, data: bytes) -> None:
        """Add one message on a topic at frame time t."""
        self._writer.add_message(
            self._channels[topic], log_time=t, publish_time=t, data=data, sequence=self._seq
        )

    def _image(self, t: int, data: bytes, fmt: str) -> bytes:
        """Return a serialised foxglove.CompressedImage."""
        msg = self._image_cls(frame_id=PLANE_FRAME_ID, data=data, format=fmt)
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(t, NS_PER_S)
        return bytes(msg.SerializeToString())

    def _annotations(
        self, t: int, segments: np.ndarray, color: tuple[float, float, float, float]
    ) -> bytes:
        """Return a serialised foxglove.ImageAnnotations with one field's arrows."""
        points = self._points_cls(type=self._points_cls.Type.LINE_LIST, thickness=1.0)
        points.timestamp.seconds, points.timestamp.nanos = divmod(t, NS_PER_S)
        r, g, b, a = color
        points.outline_color.r, points.outline_color.g = r, g
        points.outline_color.b, points.outline_color.a = b, a
        points.MergeFromString(point2_field(segments))
        msg = self._annotation_cls()
        msg.points.append(points)
        return bytes(msg.SerializeToString())
