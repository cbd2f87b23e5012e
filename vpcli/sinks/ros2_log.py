"""The analysis as a ROS 2 MCAP (profile ``ros2``, CDR messages) that ROS tooling plays back.

Topics (a public interface; docs/outputs.md describes each):
- ``/vp/cmd_vel``: ``geometry_msgs/msg/TwistStamped``, T in ``linear.x`` (metres per frame)
  and R in ``angular.z`` (radians per frame), zero where the status is not ok.
- ``/vp/control``: ``vpcli_msgs/msg/Control``, the CSV columns (:data:`CONTROL_MSGDEF`).
- ``/vp/camera/image/compressed`` (with images): ``sensor_msgs/msg/CompressedImage``, JPEG.
- ``/vp/dominant_plane`` (with layers): ``sensor_msgs/msg/Image``, mono8, 255 plane.
- ``/vp/field/planar_flow``, ``/vp/field/gradient``, ``/vp/field/potential`` (with layers):
  ``foxglove_msgs/msg/ImageAnnotations``, the field arrows as line lists.
Every header stamp, log time and publish time is the frame's ``timestamp_ns``.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np

from vpcli import __version__
from vpcli.core.records import FrameResult
from vpcli.errors import OutputError
from vpcli.files import part_path
from vpcli.sinks.control_series import SERIES, control_row
from vpcli.sinks.display import downscale, encode_jpeg
from vpcli.sinks.mcap_log import (
    CHUNK_SIZE_BYTES,
    CONTROL_TOPIC,
    FIELD_COLORS,
    FIELD_TOPICS,
    IMAGE_JPEG_QUALITY,
    METADATA_NAME,
    NS_PER_S,
    PLANE_FRAME_ID,
    PLANE_TOPIC,
    McapSinkBase,
    field_segments,
)

CMD_VEL_TOPIC = "/vp/cmd_vel"
IMAGE_TOPIC = "/vp/camera/image/compressed"
CONTROL_TYPE = "vpcli_msgs/msg/Control"

_SEP = "=" * 80 + "\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> str:
    """Return a ROS 2 message definition with its dependencies, as MCAP stores it."""
    return main + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


_ROS_TYPES = {"int": "int64", "float": "float64", "str": "string"}
CONTROL_MSGDEF = _msgdef(
    "std_msgs/Header header\n" + "".join(f"{_ROS_TYPES[c.kind]} {c.name}\n" for c in SERIES),
    ("std_msgs/Header", _HEADER),
    ("builtin_interfaces/Time", _TIME),
)
"""``vpcli_msgs/msg/Control``: a header, then one field per CSV column (int64, float64,
string); an unknown optional value (the ground normal without intrinsics) is NaN."""
TWIST_STAMPED_MSGDEF = _msgdef(
    "std_msgs/Header header\nTwist twist\n",
    ("std_msgs/Header", _HEADER),
    ("builtin_interfaces/Time", _TIME),
    ("geometry_msgs/Twist", "Vector3  linear\nVector3  angular\n"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
)
IMAGE_MSGDEF = _msgdef(
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n",
    ("std_msgs/Header", _HEADER),
    ("builtin_interfaces/Time", _TIME),
)
COMPRESSED_IMAGE_MSGDEF = _msgdef(
    "std_msgs/Header header\nstring format\nuint8[] data\n",
    ("std_msgs/Header", _HEADER),
    ("builtin_interfaces/Time", _TIME),
)
_COLOR = "float64 r\nfloat64 g\nfloat64 b\nfloat64 a\n"
_POINT2 = "float64 x\nfloat64 y\n"
ANNOTATIONS_MSGDEF = _msgdef(
    "foxglove_msgs/CircleAnnotation[] circles\nfoxglove_msgs/PointsAnnotation[] points\n"
    "foxglove_msgs/TextAnnotation[] texts\n",
    (
        "foxglove_msgs/CircleAnnotation",
        "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nfloat64 diameter\n"
        "float64 thickness\nfoxglove_msgs/Color fill_color\nfoxglove_msgs/Color outline_color\n",
    ),
    ("builtin_interfaces/Time", _TIME),
    ("foxglove_msgs/Point2", _POINT2),
    ("foxglove_msgs/Color", _COLOR),
    (
        "foxglove_msgs/PointsAnnotation",
        "builtin_interfaces/Time timestamp\nuint8 UNKNOWN=0\nuint8 POINTS=1\nuint8 LINE_LOOP=2\n"
        "uint8 LINE_STRIP=3\nuint8 LINE_LIST=4\nuint8 type\nfoxglove_msgs/Point2[] points\n"
        "foxglove_msgs/Color outline_color\nfoxglove_msgs/Color[] outline_colors\n"
        "foxglove_msgs/Color fill_color\nfloat64 thickness\n",
    ),
    (
        "foxglove_msgs/TextAnnotation",
        "builtin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nstring text\n"
        "float64 font_size\nfoxglove_msgs/Color text_color\nfoxglove_msgs/Color background_color\n",
    ),
)
LINE_LIST = 4


def ros_time(timestamp_ns: int) -> dict[str, int]:
    """Return a builtin_interfaces/Time of nanoseconds."""
    sec, nsec = divmod(int(timestamp_ns), NS_PER_S)
    return {"sec": sec, "nanosec": nsec}


def header(timestamp_ns: int) -> dict[str, Any]:
    """Return a std_msgs/Header stamped at the frame time, in the camera frame."""
    return {"stamp": ros_time(timestamp_ns), "frame_id": PLANE_FRAME_ID}


def ros_control_fields(result: FrameResult) -> dict[str, Any]:
    """Return the control row for ``vpcli_msgs/msg/Control``: None (unknown) becomes NaN."""
    return {k: math.nan if v is None else v for k, v in control_row(result).items()}


def twist_stamped(result: FrameResult) -> dict[str, Any]:
    """Return the TwistStamped of a result: T in linear.x, R in angular.z (0 unless ok)."""
    ok = result.status.value == "ok"
    t = float(result.command.translation_m) if ok else 0.0
    r = float(result.command.rotation_rad) if ok else 0.0
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    return {
        "header": header(result.timestamp_ns),
        "twist": {"linear": {**zero, "x": t}, "angular": {**zero, "z": r}},
    }


class Ros2McapSink(McapSinkBase):
    """Context manager writing ``analysis.mcap`` in the ROS 2 profile; finalised on every exit."""

    def __init__(self, path: Path, **options: Any) -> None:
        super().__init__(path, **options)
        self._schemas: dict[str, Any] = {}

    def __enter__(self) -> Ros2McapSink:
        """Create the file under its temporary name and register the message definitions."""
        from mcap.writer import CompressionType
        from mcap_ros2.writer import Writer

        try:
            self._file = part_path(self.path).open("wb")
            w = Writer(self._file, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
            defs = {
                CMD_VEL_TOPIC: ("geometry_msgs/msg/TwistStamped", TWIST_STAMPED_MSGDEF),
                CONTROL_TOPIC: (CONTROL_TYPE, CONTROL_MSGDEF),
            }
            if self.images:
                defs[IMAGE_TOPIC] = ("sensor_msgs/msg/CompressedImage", COMPRESSED_IMAGE_MSGDEF)
            if self.layers:
                defs[PLANE_TOPIC] = ("sensor_msgs/msg/Image", IMAGE_MSGDEF)
                for topic in FIELD_TOPICS.values():
                    defs[topic] = ("foxglove_msgs/msg/ImageAnnotations", ANNOTATIONS_MSGDEF)
            registered: dict[str, Any] = {}
            for topic, (name, text) in defs.items():
                if name not in registered:
                    registered[name] = w.register_msgdef(name, text)
                self._schemas[topic] = registered[name]
            meta = {"vpcli_version": __version__, **self.metadata}
            w.add_metadata(METADATA_NAME, meta)
            self._writer = w
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from exc
        return self

    def write(self, result: FrameResult) -> None:
        """Write the command, control message, and images and layers if asked, of one frame."""
        assert self._writer is not None
        t = result.timestamp_ns
        control = {"header": header(t), **ros_control_fields(result)}
        try:
            self._put(CMD_VEL_TOPIC, t, twist_stamped(result))
            self._put(CONTROL_TOPIC, t, control)
            lay = result.layers
            if lay is not None and self.images:
                jpeg = encode_jpeg(downscale(lay.image, self.image_scale), IMAGE_JPEG_QUALITY)
                self._put(IMAGE_TOPIC, t, {"header": header(t), "format": "jpeg", "data": jpeg})
            if lay is not None and self.layers:
                plane = np.ascontiguousarray(lay.dominant_plane)
                h, w = plane.shape
                image = {
                    "header": header(t),
                    "height": h,
                    "width": w,
                    "encoding": "mono8",
                    "is_bigendian": 0,
                    "step": w,
                    "data": plane.tobytes(),
                }
                self._put(PLANE_TOPIC, t, image)
                for name, points in field_segments(lay, self.grid_step_px).items():
                    topic, color = FIELD_TOPICS[name], FIELD_COLORS[name]
                    if not self._put_cdr(topic, t, annotations_cdr(t, points, color)):
                        self._put(topic, t, annotations_message(t, points, color))
        except ValueError as exc:
            raise OutputError(f"cannot write {self.path}: {exc}") from exc
        except OSError as exc:
            raise OutputError.cannot_write(self.path, exc) from exc
        self._seq += 1

    def _put(self, topic: str, t: int, message: dict[str, Any]) -> None:
        """Serialise and add one message at frame time t."""
        self._writer.write_message(
            topic, self._schemas[topic], message, log_time=t, publish_time=t, sequence=self._seq
        )

    def _put_cdr(self, topic: str, t: int, data: bytes) -> bool:
        """Add one message already encoded in CDR; False where the writer cannot take it.

        mcap_ros2's encoder builds each field in Python (8 ms a frame for the arrows' points);
        this goes to the MCAP writer it wraps, through the channel it would have registered.
        """
        inner = getattr(self._writer, "_writer", None)
        channels = getattr(self._writer, "_channel_ids", None)
        if inner is None or not isinstance(channels, dict):
            return False
        if topic not in channels:
            channels[topic] = inner.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[topic].id
            )
        inner.add_message(
            channel_id=channels[topic],
            log_time=t,
            publish_time=t,
            sequence=self._seq,
            data=data,
        )
        return True


def annotations_cdr(
    timestamp_ns: int, points: np.ndarray, color: tuple[float, float, float, float]
) -> bytes:
    """Return :func:`annotations_message` encoded in CDR, as mcap_ros2 encodes it.

    Little-endian CDR (encapsulation 0x0001): each primitive is aligned to its size,
    counted from after the 4-byte encapsulation header; sequences are a uint32 length
    and their elements.
    """
    sec, nanosec = divmod(int(timestamp_ns), NS_PER_S)
    out = bytearray(b"\x00\x01\x00\x00")

    def put(fmt: str, *values: float) -> None:
        size = struct.calcsize("<" + fmt[0])
        out.extend(b"\x00" * (-(len(out) - 4) % size))
        out.extend(struct.pack("<" + fmt, *values))

    put("I", 0)  # circles
    put("I", 1)  # points: one PointsAnnotation
    put("iI", sec, nanosec)  # its timestamp
    put("B", LINE_LIST)  # type
    put("I", len(points))
    if len(points):
        out.extend(b"\x00" * (-(len(out) - 4) % 8))
        out.extend(np.ascontiguousarray(points, dtype="<f8").tobytes())
    put("dddd", *color)  # outline_color
    put("I", 0)  # outline_colors
    put("dddd", 0.0, 0.0, 0.0, 0.0)  # fill_color
    put("d", 1.0)  # thickness
    put("I", 0)  # texts
    return bytes(out)


def annotations_message(
    timestamp_ns: int, points: np.ndarray, color: tuple[float, float, float, float]
) -> dict[str, Any]:
    """Return a foxglove_msgs/ImageAnnotations with one line list of arrow strokes."""
    r, g, b, a = color
    no_color = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}
    return {
        "circles": [],
        "points": [
            {
                "timestamp": ros_time(timestamp_ns),
                "type": LINE_LIST,
                "points": [{"x": x, "y": y} for x, y in points.tolist()],
                "outline_color": {"r": r, "g": g, "b": b, "a": a},
                "outline_colors": [],
                "fill_color": no_color,
                "thickness": 1.0,
            }
        ],
        "texts": [],
    }
