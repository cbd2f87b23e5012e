"""Build MCAP test logs with the mcap writers: ROS 2 and Foxglove images, in every encoding."""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.writer import Writer as ProtobufWriter
from mcap_ros2.writer import Writer as Ros2Writer

ImageU8 = npt.NDArray[np.uint8]

_HEADER_DEFS = """
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

ROS2_IMAGE_MSGDEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n" + _HEADER_DEFS
)
ROS2_COMPRESSED_MSGDEF = "std_msgs/Header header\nstring format\nuint8[] data\n" + _HEADER_DEFS
ROS2_STRING_MSGDEF = "string data\n"
ROS2_CAMERA_INFO_MSGDEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
    "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
    "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
    "================================================================================\n"
    "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n"
    "uint32 width\nbool do_rectify\n" + _HEADER_DEFS
)

_TIME_SCHEMA = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
FOXGLOVE_RAW_JSON_SCHEMA = {
    "title": "foxglove.RawImage",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "encoding": {"type": "string"},
        "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
}
FOXGLOVE_COMPRESSED_JSON_SCHEMA = {
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}

FOXGLOVE_CALIBRATION_JSON_SCHEMA = {
    "title": "foxglove.CameraCalibration",
    "type": "object",
    "properties": {
        "timestamp": _TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "distortion_model": {"type": "string"},
        "D": {"type": "array", "items": {"type": "number"}},
        "K": {"type": "array", "items": {"type": "number"}},
        "R": {"type": "array", "items": {"type": "number"}},
        "P": {"type": "array", "items": {"type": "number"}},
    },
}


@dataclass(frozen=True)
class CalibrationSpec:
    """One camera calibration topic of a test log (written once per image)."""

    topic: str = "/camera/camera_info"
    frame_id: str = "camera"
    fx_px: float = 50.0
    fy_px: float = 52.0
    cx_px: float = 31.5
    cy_px: float = 23.5
    width: int = 64
    height: int = 48
    p: tuple[float, ...] | None = None
    binning: tuple[int, int] = (0, 0)
    roi: tuple[int, int, int, int] = (0, 0, 0, 0)
    d: tuple[float, ...] = (0.0,) * 5

    @property
    def k(self) -> list[float]:
        """The 3x3 camera matrix, row-major."""
        return [self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0]

    @property
    def projection(self) -> list[float]:
        """The 3x4 projection matrix, row-major (K with a zero column by default)."""
        if self.p is not None:
            return list(self.p)
        k = self.k
        return [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0]

    def ros2(self, header: dict[str, Any]) -> dict[str, Any]:
        """The sensor_msgs/msg/CameraInfo message."""
        x, y, w, h = self.roi
        return {
            "header": {**header, "frame_id": self.frame_id},
            "height": self.height,
            "width": self.width,
            "distortion_model": "plumb_bob",
            "d": list(self.d),
            "k": self.k,
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": self.projection,
            "binning_x": self.binning[0],
            "binning_y": self.binning[1],
            "roi": {"x_offset": x, "y_offset": y, "height": h, "width": w, "do_rectify": False},
        }

    def foxglove(self) -> dict[str, Any]:
        """The foxglove.CameraCalibration fields (without the timestamp)."""
        return {
            "frame_id": self.frame_id,
            "width": self.width,
            "height": self.height,
            "distortion_model": "plumb_bob",
            "D": list(self.d),
            "K": self.k,
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": self.projection,
        }


RAW_ENCODINGS = (
    "mono8",
    "mono16",
    "rgb8",
    "bgr8",
    "rgba8",
    "bgra8",
    "uyvy",
    "yuv422",
    "yuyv",
    "bayer_rggb8",
    "bayer_bggr8",
    "bayer_gbrg8",
    "bayer_grbg8",
)
BAYER_CHANNELS = {"rggb": "RGGB", "bggr": "BGGR", "gbrg": "GBRG", "grbg": "GRBG"}


@dataclass(frozen=True)
class Payload:
    """One image message's fields: raw (encoding, width, height, step) or compressed (fmt)."""

    data: bytes
    width: int = 0
    height: int = 0
    step: int = 0
    encoding: str = ""
    big_endian: bool = False
    fmt: str = ""

    @property
    def compressed(self) -> bool:
        """True for a compressed image."""
        return bool(self.fmt)


def scene(index: int = 0, *, height: int = 48, width: int = 64) -> ImageU8:
    """Return a textured RGB test image that shifts right by one pixel per index."""
    rng = np.random.default_rng(7)
    base = rng.integers(0, 256, (height, width + 64, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (5, 5), 1.5)
    shift = index % 64
    return np.ascontiguousarray(base[:, 64 - shift : 64 - shift + width])


def gray_of(rgb: ImageU8) -> ImageU8:
    """The gray image vpcli is expected to decode from an RGB image."""
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)


def _mosaic(rgb: ImageU8, pattern: str) -> ImageU8:
    """Sample an RGB image through a Bayer filter with the given 2x2 pattern (e.g. RGGB)."""
    out = np.zeros(rgb.shape[:2], np.uint8)
    channel = {"R": 0, "G": 1, "B": 2}
    for dy in range(2):
        for dx in range(2):
            out[dy::2, dx::2] = rgb[dy::2, dx::2, channel[pattern[dy * 2 + dx]]]
    return out


def raw_payload(rgb: ImageU8, encoding: str, *, pad: int = 0, big_endian: bool = False) -> Payload:
    """Encode an RGB image as a raw image message of the given encoding (rows padded by pad)."""
    h, w = rgb.shape[:2]
    gray = gray_of(rgb)
    if encoding == "mono8":
        pixels = gray
    elif encoding == "mono16":
        wide = gray.astype(np.uint16) << 8
        pixels = wide.astype(">u2" if big_endian else "<u2").view(np.uint8).reshape(h, w * 2)
    elif encoding == "rgb8":
        pixels = rgb.reshape(h, w * 3)
    elif encoding == "bgr8":
        pixels = rgb[..., ::-1].reshape(h, w * 3)
    elif encoding == "rgba8":
        pixels = np.dstack([rgb, np.full((h, w), 255, np.uint8)]).reshape(h, w * 4)
    elif encoding == "bgra8":
        pixels = np.dstack([rgb[..., ::-1], np.full((h, w), 9, np.uint8)]).reshape(h, w * 4)
    elif encoding in ("uyvy", "yuv422", "yuyv"):
        yuv = np.full((h, w, 2), 128, np.uint8)
        if encoding == "yuyv":
            yuv[..., 0] = gray
        else:
            yuv[..., 1] = gray
        pixels = yuv.reshape(h, w * 2)
    elif encoding.startswith("bayer_"):
        pixels = _mosaic(rgb, BAYER_CHANNELS[encoding[6:10]])
    else:
        raise ValueError(f"no fixture for encoding {encoding}")
    pixels = np.ascontiguousarray(pixels)
    if pad:
        pixels = np.hstack([pixels, np.full((h, pad), 0xAB, np.uint8)])
    return Payload(
        data=pixels.tobytes(),
        width=w,
        height=h,
        step=pixels.shape[1],
        encoding=encoding,
        big_endian=big_endian,
    )


def compressed_payload(rgb: ImageU8, fmt: str = "jpeg", *, quality: int = 95) -> Payload:
    """Encode an RGB image as a JPEG or PNG image message."""
    ext = ".jpg" if fmt == "jpeg" else f".{fmt}"
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt == "jpeg" else []
    ok, buf = cv2.imencode(ext, rgb[..., ::-1], params)
    assert ok
    return Payload(data=buf.tobytes(), fmt=fmt)


def _stamp(ns: int) -> tuple[int, int]:
    """Split nanoseconds into (seconds, nanoseconds)."""
    return ns // 1_000_000_000, ns % 1_000_000_000


def write_ros2(
    path: Path,
    payloads: Sequence[Payload],
    *,
    topic: str = "/camera/image",
    log_times_ns: Sequence[int] | None = None,
    stamps_ns: Sequence[int] | None = None,
    chunk_size: int = 1024 * 1024,
    compression: CompressionType = CompressionType.ZSTD,
    chatter: int = 3,
    extra_image_topic: str | None = None,
    frame_id: str = "camera",
    calibrations: Sequence[CalibrationSpec] = (),
) -> Path:
    """Write ROS 2 Image/CompressedImage messages (plus a /chatter String topic).

    Each of ``calibrations`` is a sensor_msgs/msg/CameraInfo topic, written before each image.
    """
    times = list(
        log_times_ns or [1_700_000_000_000_000_000 + i * 40_000_000 for i in range(len(payloads))]
    )
    stamps = list(stamps_ns or times)
    with path.open("wb") as f:
        writer = Ros2Writer(f, chunk_size=chunk_size, compression=compression)
        raw_schema = writer.register_msgdef("sensor_msgs/msg/Image", ROS2_IMAGE_MSGDEF)
        comp_schema = writer.register_msgdef(
            "sensor_msgs/msg/CompressedImage", ROS2_COMPRESSED_MSGDEF
        )
        string_schema = writer.register_msgdef("std_msgs/msg/String", ROS2_STRING_MSGDEF)
        info_schema = writer.register_msgdef("sensor_msgs/msg/CameraInfo", ROS2_CAMERA_INFO_MSGDEF)
        for i in range(chatter):
            writer.write_message(
                "/chatter",
                string_schema,
                {"data": f"hello {i}"},
                log_time=times[0] + i,
                publish_time=times[0] + i,
            )
        for p, t, s in zip(payloads, times, stamps, strict=True):
            sec, nsec = _stamp(s)
            header = {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": frame_id}
            for cal in calibrations:
                writer.write_message(
                    cal.topic, info_schema, cal.ros2(header), log_time=t, publish_time=t
                )
            if p.compressed:
                msg: dict[str, Any] = {"header": header, "format": p.fmt, "data": p.data}
                schema = comp_schema
            else:
                msg = {
                    "header": header,
                    "height": p.height,
                    "width": p.width,
                    "encoding": p.encoding,
                    "is_bigendian": int(p.big_endian),
                    "step": p.step,
                    "data": p.data,
                }
                schema = raw_schema
            writer.write_message(topic, schema, msg, log_time=t, publish_time=t)
            if extra_image_topic is not None:
                writer.write_message(extra_image_topic, schema, msg, log_time=t, publish_time=t)
        writer.finish()
    return path


def write_foxglove_protobuf(
    path: Path,
    payloads: Sequence[Payload],
    *,
    topic: str = "/camera/image",
    log_times_ns: Sequence[int] | None = None,
    stamps_ns: Sequence[int] | None = None,
    frame_id: str = "camera",
    calibrations: Sequence[CalibrationSpec] = (),
) -> Path:
    """Write foxglove.RawImage / foxglove.CompressedImage messages in protobuf.

    Each of ``calibrations`` is a foxglove.CameraCalibration topic, written before each image.
    """
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    times = list(
        log_times_ns or [1_700_000_000_000_000_000 + i * 40_000_000 for i in range(len(payloads))]
    )
    stamps = list(stamps_ns or times)
    with path.open("wb") as f:
        writer = ProtobufWriter(f, chunk_size=256 * 1024)
        for p, t, s in zip(payloads, times, stamps, strict=True):
            for cal in calibrations:
                info = CameraCalibration(**cal.foxglove())
                info.timestamp.FromNanoseconds(s)
                writer.write_message(cal.topic, info, log_time=t, publish_time=t)
            msg: Any
            if p.compressed:
                msg = CompressedImage(frame_id=frame_id, data=p.data, format=p.fmt)
            else:
                msg = RawImage(
                    frame_id=frame_id,
                    width=p.width,
                    height=p.height,
                    encoding=p.encoding,
                    step=p.step,
                    data=p.data,
                )
            msg.timestamp.FromNanoseconds(s)
            writer.write_message(topic, msg, log_time=t, publish_time=t)
        writer.finish()
    return path


def write_foxglove_json(
    path: Path,
    payloads: Sequence[Payload],
    *,
    topic: str = "/camera/image",
    log_times_ns: Sequence[int] | None = None,
    stamps_ns: Sequence[int] | None = None,
    frame_id: str = "camera",
    calibrations: Sequence[CalibrationSpec] = (),
) -> Path:
    """Write foxglove.RawImage / foxglove.CompressedImage messages in JSON (base64 data).

    Each of ``calibrations`` is a JSON foxglove.CameraCalibration topic, before each image.
    """
    times = list(
        log_times_ns or [1_700_000_000_000_000_000 + i * 40_000_000 for i in range(len(payloads))]
    )
    stamps = list(stamps_ns or times)
    compressed = bool(payloads) and payloads[0].compressed
    name = "foxglove.CompressedImage" if compressed else "foxglove.RawImage"
    schema_doc = FOXGLOVE_COMPRESSED_JSON_SCHEMA if compressed else FOXGLOVE_RAW_JSON_SCHEMA
    with path.open("wb") as f:
        writer = McapWriter(f, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="", library="vpcli-tests")
        schema_id = writer.register_schema(
            name, SchemaEncoding.JSONSchema, json.dumps(schema_doc).encode()
        )
        channel_id = writer.register_channel(topic, MessageEncoding.JSON, schema_id)
        cal_schema = writer.register_schema(
            "foxglove.CameraCalibration",
            SchemaEncoding.JSONSchema,
            json.dumps(FOXGLOVE_CALIBRATION_JSON_SCHEMA).encode(),
        )
        cal_channels = [
            writer.register_channel(c.topic, MessageEncoding.JSON, cal_schema) for c in calibrations
        ]
        for p, t, s in zip(payloads, times, stamps, strict=True):
            sec, nsec = _stamp(s)
            for cal, cid in zip(calibrations, cal_channels, strict=True):
                info = {"timestamp": {"sec": sec, "nsec": nsec}, **cal.foxglove()}
                writer.add_message(cid, log_time=t, publish_time=t, data=json.dumps(info).encode())
            doc: dict[str, Any] = {
                "timestamp": {"sec": sec, "nsec": nsec},
                "frame_id": frame_id,
                "data": base64.b64encode(p.data).decode("ascii"),
            }
            if p.compressed:
                doc["format"] = p.fmt
            else:
                doc.update(width=p.width, height=p.height, encoding=p.encoding, step=p.step)
            writer.add_message(
                channel_id, log_time=t, publish_time=t, data=json.dumps(doc).encode()
            )
        writer.finish()
    return path


def write_no_images(path: Path, *, messages: int = 5) -> Path:
    """Write a ROS 2 log with only String and JSON topics."""
    with path.open("wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("std_msgs/msg/String", ROS2_STRING_MSGDEF)
        for i in range(messages):
            t = 1_700_000_000_000_000_000 + i * 100_000_000
            writer.write_message("/chatter", schema, {"data": f"x{i}"}, log_time=t, publish_time=t)
            writer.write_message(
                "/status", schema, {"data": "ok"}, log_time=t + 1, publish_time=t + 1
            )
        writer.finish()
    return path


def truncate(path: Path, keep_fraction: float, out: Path | None = None) -> Path:
    """Copy a file cut to the first keep_fraction of its bytes (a robot that lost power)."""
    data = path.read_bytes()
    target = out or path.with_name(path.stem + "_cut.mcap")
    target.write_bytes(data[: int(len(data) * keep_fraction)])
    return target


def split_ros2(
    directory: Path, payloads: Sequence[Payload], parts: int, *, stem: str = "run"
) -> list[Path]:
    """Write one ROS 2 image stream as a log split into several files, in time order."""
    times = [1_700_000_000_000_000_000 + i * 40_000_000 for i in range(len(payloads))]
    bounds = np.linspace(0, len(payloads), parts + 1).round().astype(int)
    paths = []
    for k in range(parts):
        lo, hi = int(bounds[k]), int(bounds[k + 1])
        paths.append(
            write_ros2(
                directory / f"{stem}_{k}.mcap",
                payloads[lo:hi],
                log_times_ns=times[lo:hi],
                chatter=1,
            )
        )
    return paths
