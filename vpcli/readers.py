"""Readers of vpcli's own analysis MCAP: the control rows, the dominant planes, the metadata.

They read what vpcli.sinks.mcap_log and vpcli.sinks.ros2_log write (both profiles), for
``vpcli export`` and ``vpcli evaluate``; the readers of foreign logs are in vpcli.sources.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vpcli.core.records import ImageU8
from vpcli.sinks.control_series import COLUMNS, OPTIONAL_COLUMNS, validate_row
from vpcli.sinks.mcap_log import CONTROL_SCHEMA_NAME, CONTROL_TOPIC, METADATA_NAME, PLANE_TOPIC


def read_control_rows(path: Path) -> list[dict[str, Any]]:
    """Return the ``/vp/control`` rows of an analysis MCAP, in log-time order."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from vpcli.errors import InputError
    from vpcli.mcap_budget import BoundedFile, chunk_budget

    rows: list[dict[str, Any]] = []
    decoders: dict[int, Any] = {}
    try:
        with path.open("rb") as f, chunk_budget():
            reader = make_reader(BoundedFile(f))  # type: ignore[arg-type]
            for n, (schema, channel, message) in enumerate(
                reader.iter_messages(topics=[CONTROL_TOPIC])
            ):
                try:
                    if channel.message_encoding == "cdr":  # written with --ros2
                        row = _cdr_row(decoders, schema, message.data)
                    else:
                        row = json.loads(message.data)
                    rows.append(validate_row(row))
                except ValueError as exc:  # JSONDecodeError is one
                    raise InputError(
                        f"{path}: {CONTROL_TOPIC} message {n} is not a {CONTROL_SCHEMA_NAME} "
                        f"message: {exc}"
                    ) from None
    except FileNotFoundError:
        raise InputError(f"input not found: {path}") from None
    except (McapError, ValueError, OSError, EOFError) as exc:
        raise InputError(f"{path} is not a readable vpcli analysis MCAP: {exc}") from None
    if not rows:
        raise InputError(f"{path} has no {CONTROL_TOPIC} messages: is it a vpcli analysis?")
    return rows


def _cdr_row(decoders: dict[int, Any], schema: Any, data: bytes) -> dict[str, Any]:
    """Return the control-series fields of one ``vpcli_msgs/msg/Control`` CDR message."""
    from mcap_ros2.decoder import DecoderFactory

    if schema is None:
        raise ValueError(f"{CONTROL_TOPIC} has no schema")
    decode = decoders.get(schema.id)
    if decode is None:
        decode = DecoderFactory().decoder_for("cdr", schema)
        if decode is None:
            raise ValueError(f"cannot decode {schema.name}")
        decoders[schema.id] = decode
    message = decode(data)
    row = {c: getattr(message, c, None) for c in COLUMNS}
    for c in OPTIONAL_COLUMNS:  # NaN in ROS 2 is the CSV's empty cell
        value = row[c]
        if isinstance(value, float) and math.isnan(value):
            row[c] = None
    missing = [c for c in COLUMNS if row[c] is None and c not in OPTIONAL_COLUMNS]
    if missing:
        raise ValueError(f"{CONTROL_TOPIC} lacks {', '.join(missing)}")
    return row


def _cdr_mono8(decoders: dict[int, Any], schema: Any, data: bytes) -> ImageU8 | None:
    """Return the pixels of a mono8 ``sensor_msgs/msg/Image`` CDR message (None if not one)."""
    from mcap_ros2.decoder import DecoderFactory

    if schema is None:
        return None
    decode = decoders.get(schema.id)
    if decode is None:
        decode = DecoderFactory().decoder_for("cdr", schema)
        if decode is None:
            return None
        decoders[schema.id] = decode
    msg = decode(data)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    pixels = np.frombuffer(bytes(msg.data), np.uint8)
    if msg.encoding != "mono8" or step < w or len(pixels) < h * step:
        return None
    return np.ascontiguousarray(pixels[: h * step].reshape(h, step)[:, :w])


def read_plane_images(path: Path) -> Iterator[tuple[int, ImageU8]]:
    """Yield ``(timestamp_ns, plane)`` of the ``/vp/dominant_plane`` messages, in log order.

    The plane is uint8 (H, W), 255 plane / 0 obstacle, at processing resolution; the
    timestamp is the message's log time (the frame time). Raises InputError when the log
    has no plane images (analyze ran without ``--layers``) or cannot be read.
    """
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from google.protobuf.message import DecodeError
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from vpcli.errors import InputError
    from vpcli.headers import check_image
    from vpcli.mcap_budget import BoundedFile, chunk_budget

    count = 0
    try:
        with path.open("rb") as f, chunk_budget():
            reader = make_reader(BoundedFile(f))  # type: ignore[arg-type]
            decoders: dict[int, Any] = {}
            for schema, channel, message in reader.iter_messages(topics=[PLANE_TOPIC]):
                if channel.message_encoding == "cdr":  # --ros2: sensor_msgs/msg/Image, mono8
                    plane = _cdr_mono8(decoders, schema, message.data)
                else:
                    msg = CompressedImage()
                    msg.ParseFromString(message.data)
                    check_image(
                        msg.data, f"{path}: the {PLANE_TOPIC} image at {message.log_time} ns"
                    )
                    buf = np.frombuffer(msg.data, np.uint8)
                    decoded = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE) if len(buf) else None
                    plane = None if decoded is None else np.asarray(decoded, np.uint8)
                if plane is None:
                    raise InputError(
                        f"{path}: the {PLANE_TOPIC} image at {message.log_time} ns is not a "
                        "readable PNG or mono8 image"
                    )
                count += 1
                yield message.log_time, np.asarray(plane, np.uint8)
    except FileNotFoundError:
        raise InputError(f"input not found: {path}") from None
    except (McapError, ValueError, OSError, EOFError, DecodeError) as exc:
        raise InputError(f"{path} is not a readable vpcli analysis MCAP: {exc}") from None
    if count == 0:
        raise InputError(f"{path} has no {PLANE_TOPIC} images: rerun vpcli analyze with --layers")


def read_metadata(path: Path) -> dict[str, str]:
    """Return the ``vpcli`` metadata record of an analysis MCAP (empty when absent)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from vpcli.errors import InputError
    from vpcli.mcap_budget import BoundedFile, chunk_budget

    try:
        with path.open("rb") as f, chunk_budget():
            for record in make_reader(BoundedFile(f)).iter_metadata():  # type: ignore[arg-type]
                if record.name == METADATA_NAME:
                    return dict(record.metadata)
    except FileNotFoundError:
        raise InputError(f"input not found: {path}") from None
    except (McapError, ValueError, OSError, EOFError) as exc:
        raise InputError(f"{path} is not a readable vpcli analysis MCAP: {exc}") from None
    return {}
