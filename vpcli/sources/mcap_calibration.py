"""Camera intrinsics recorded in MCAP logs: CameraInfo (ROS 2) and foxglove.CameraCalibration.

Matching rule (docs/inputs.md): a calibration topic belongs to the image topic when
1. the frame_id of its first message equals that of the first image (both non-empty); or
2. it is in the image topic's namespace or a parent of it (``/cam/camera_info`` goes with
   ``/cam/image_raw`` and ``/cam/image_raw/compressed``; ``/cam/color/camera_info`` with
   ``/cam/color/image_raw``), and the two frame_ids do not differ (one may be empty).
A frame_id match beats a namespace match, a deeper namespace a shallower one; topics that
tie are taken in name order, with a warning when their intrinsics differ. The first message
of the topic (in file order) is used; the files are read from the start only until each
topic's first message is found. A calibration with fx = fy = 0 (an uncalibrated camera) is ignored;
its binning and region of interest are applied; for an ``image_rect`` topic the
projection matrix P is used instead of K.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader

from vpcli.core.camera import CameraIntrinsics, distortion_problem
from vpcli.errors import UsageError
from vpcli.sources.calibration import Calibration, foxglove_calibration
from vpcli.sources.mcap_log import (
    _READ_ERRORS,
    ImageFamily,
    ImageKind,
    LogInfo,
    TopicInfo,
    _make_decoder,
    _open_mcap,
    image_kind,
)

_ROS2_CAMERA_INFO = ("sensor_msgs/msg/CameraInfo", "sensor_msgs/CameraInfo")
_FOXGLOVE_CALIBRATION = "foxglove.CameraCalibration"

CALIBRATION_TYPES = (
    "sensor_msgs/msg/CameraInfo (cdr, ros2msg)",
    "foxglove.CameraCalibration (protobuf or json)",
)


def calibration_family(
    schema_name: str, schema_encoding: str, message_encoding: str
) -> ImageFamily | None:
    """Return how a channel's calibration messages are encoded, or None if it holds none."""
    if message_encoding == "cdr" and schema_encoding == "ros2msg":
        return ImageFamily.ROS2 if schema_name in _ROS2_CAMERA_INFO else None
    if schema_name != _FOXGLOVE_CALIBRATION:
        return None
    if message_encoding == "protobuf" and schema_encoding == "protobuf":
        return ImageFamily.PROTOBUF
    if message_encoding == "json" and schema_encoding in ("jsonschema", ""):
        return ImageFamily.JSON
    return None


def _family_of(topic: TopicInfo) -> ImageFamily | None:
    """Return the calibration encoding of a topic, or None."""
    return calibration_family(topic.schema_name, topic.schema_encoding, topic.message_encoding)


@dataclass(frozen=True)
class LogCalibration:
    """The log's calibration for an image topic (None without), why, and warnings."""

    calibration: Calibration | None
    note: str
    warnings: tuple[str, ...] = ()


def namespace(topic: str) -> str:
    """Return a topic without its last name: '/cam/camera_info' -> '/cam'."""
    return topic.rstrip("/").rpartition("/")[0]


def _namespace_depth(calibration_topic: str, image_topic: str) -> int | None:
    """Return the depth of the calibration's namespace if it contains the image topic."""
    ns = namespace(calibration_topic)
    if ns and not image_topic.startswith(ns + "/"):
        return None
    return ns.count("/")


def read_log_calibration(paths: Sequence[Path], info: LogInfo, image: TopicInfo) -> LogCalibration:
    """Return the calibration recorded for ``image`` in the log, by the matching rule."""
    topics = [t for t in info.topics if _family_of(t) is not None and t.message_count != 0]
    if not topics:
        return LogCalibration(
            None, f"the log has no calibration topic ({', '.join(CALIBRATION_TYPES)})"
        )
    firsts, warnings = _first_messages(paths, [image, *topics])
    image_frame = _frame_id(firsts.get(image.topic))
    ranked: list[tuple[tuple[int, int], str, Calibration]] = []
    notes: list[str] = []
    for t in topics:
        msg = firsts.get(t.topic)
        if msg is None:
            notes.append(f"{t.topic}: no readable message")
            continue
        frame = _frame_id(msg)
        if image_frame and frame and frame != image_frame:
            notes.append(f"{t.topic}: frame_id {frame!r}, images {image_frame!r}")
            continue
        if image_frame and frame == image_frame:
            score = (1, 0)
        else:
            depth = _namespace_depth(t.topic, image.topic)
            if depth is None:
                notes.append(f"{t.topic}: not in the namespace of {image.topic}")
                continue
            score = (0, depth)
        origin = f"{t.topic} ({t.schema_name})"
        try:
            calibration = _calibration(msg, t, image.topic, origin)
        except UsageError as exc:
            notes.append(str(exc))
            continue
        except (AttributeError, TypeError, ValueError, KeyError) as exc:  # a message of
            notes.append(f"{origin}: not a usable calibration: {exc}")  # another shape
            continue
        if calibration is None:
            notes.append(f"{t.topic}: K has zero focal lengths (an uncalibrated camera)")
            continue
        if calibration.dropped_distortion:
            warnings.append(calibration.dropped_distortion)
        ranked.append((score, t.topic, calibration))
    if not ranked:
        return LogCalibration(
            None,
            "no calibration topic matches " + image.topic + ": " + "; ".join(notes),
            tuple(warnings),
        )
    ranked.sort(key=lambda r: (-r[0][0], -r[0][1], r[1]))
    best = ranked[0]
    ties = [r for r in ranked[1:] if r[0] == best[0] and not _same(r[2], best[2])]
    if ties:
        warnings.append(
            f"calibration topics {', '.join([best[1]] + [r[1] for r in ties])} match "
            f"{image.topic} equally and differ; {best[1]} is used"
        )
    how = "frame_id" if best[0][0] else "namespace"
    return LogCalibration(best[2], f"matched {image.topic} by {how}", tuple(warnings))


def _same(a: Calibration, b: Calibration) -> bool:
    """Return whether two calibrations give the same intrinsics and size."""
    close = all(
        abs(x - y) <= 1e-9 * max(1.0, abs(x))
        for x, y in zip(
            (a.fx_px, a.fy_px, a.cx_px, a.cy_px), (b.fx_px, b.fy_px, b.cx_px, b.cy_px), strict=True
        )
    )
    return close and (a.width_px, a.height_px) == (b.width_px, b.height_px)


@dataclass(frozen=True)
class _Decoded:
    """The decoded first message of a topic and how it is encoded."""

    family: ImageFamily
    message: Any


def _first_messages(
    paths: Sequence[Path], topics: Sequence[TopicInfo]
) -> tuple[dict[str, _Decoded], list[str]]:
    """Return the decoded first message of each topic (by file order), and warnings."""
    wanted = {t.topic: t for t in topics}
    found: dict[str, _Decoded] = {}
    warnings: list[str] = []
    with ExitStack() as stack:
        for path in paths:
            if len(found) == len(wanted):
                break
            # in file order from the start: the first messages come early, and the
            # reading stops once every topic's first message is found
            reader = NonSeekingReader(_open_mcap(path, stack), validate_crcs=True)
            missing = [t for t in wanted if t not in found]
            try:
                for schema, channel, message in reader.iter_messages(
                    topics=missing, log_time_order=False
                ):
                    if channel.topic in found:
                        continue
                    t = wanted[channel.topic]
                    family = _family_of(t)
                    kind = image_kind(t.schema_name, t.schema_encoding, t.message_encoding)
                    family = family or (kind.family if kind else None)
                    if family is None:
                        continue
                    where = f"{path.name} {channel.topic}"
                    try:
                        decoder = _make_decoder(ImageKind(family, False), schema, where)
                        found[channel.topic] = _Decoded(family, decoder(message.data))
                    except Exception as exc:  # schema parsers and decoders raise many kinds
                        warnings.append(f"cannot decode the first message of {where}: {exc}")
                        found[channel.topic] = _Decoded(family, None)
                    if len(found) == len(wanted):
                        break
            except _READ_ERRORS as exc:
                warnings.append(f"{path.name}: calibration search stopped: {exc}")
    return {k: v for k, v in found.items() if v.message is not None}, warnings


def _frame_id(decoded: _Decoded | None) -> str:
    """Return the frame_id of a decoded image or calibration message ('' when unknown)."""
    if decoded is None:
        return ""
    msg = decoded.message
    if decoded.family is ImageFamily.ROS2:
        header = getattr(msg, "header", None)
        return str(getattr(header, "frame_id", "") or "")
    if decoded.family is ImageFamily.JSON:
        return str(msg.get("frame_id", "") or "") if isinstance(msg, dict) else ""
    return str(getattr(msg, "frame_id", "") or "")


def _calibration(
    decoded: _Decoded, topic: TopicInfo, image_topic: str, origin: str
) -> Calibration | None:
    """Return the calibration of a decoded message; None when K is all zeros."""
    source = f"mcap:{topic.topic}"
    msg = decoded.message
    if decoded.family is ImageFamily.ROS2:
        return _from_camera_info(msg, image_topic, source, origin)
    if decoded.family is ImageFamily.JSON:
        if not isinstance(msg, dict):
            raise UsageError(f"{origin}: the message is not a JSON object")
        data = msg
    else:
        data = {
            "K": list(msg.K),
            "width": int(msg.width),
            "height": int(msg.height),
            "distortion_model": str(msg.distortion_model),
            "D": [float(v) for v in msg.D],
        }
    k = data.get("K")
    if isinstance(k, list) and len(k) == 9 and float(k[0]) == 0.0 and float(k[4]) == 0.0:
        return None
    d = data.get("D")
    dropped = ""
    if isinstance(d, list) and all(isinstance(v, (int, float)) for v in d):
        kept, dropped = usable_distortion(
            tuple(float(v) for v in d), str(data.get("distortion_model", "") or ""), origin
        )
        data = {**data, "D": list(kept)}
    cal = foxglove_calibration(data, source=source, origin=origin)
    return replace(cal, dropped_distortion=dropped) if dropped else cal


def usable_distortion(
    coefficients: tuple[float, ...], model: str, origin: str
) -> tuple[tuple[float, ...], str]:
    """Return a log's distortion coefficients, or none and why, when vpcli cannot apply them.

    A log is not the user's to fix: its pinhole intrinsics are still used.
    """
    problem = distortion_problem(coefficients, model)
    if problem is None:
        return coefficients, ""
    return (), f"{origin}: {problem}: the frames are not rectified"


def _from_camera_info(msg: Any, image_topic: str, source: str, origin: str) -> Calibration | None:
    """Return the calibration of a sensor_msgs/msg/CameraInfo, for its binning and ROI."""
    k = [float(v) for v in (getattr(msg, "k", None) or getattr(msg, "K", None) or [])]
    p = [float(v) for v in (getattr(msg, "p", None) or getattr(msg, "P", None) or [])]
    if len(k) != 9:
        raise UsageError(f"{origin}: K must have 9 numbers, has {len(k)}")
    if k[0] == 0.0 and k[4] == 0.0:  # an uncalibrated camera publishes a zero K
        return None
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    model = str(getattr(msg, "distortion_model", "") or "")
    d = tuple(float(v) for v in (getattr(msg, "d", None) or getattr(msg, "D", None) or []))
    d, dropped = usable_distortion(d, model, origin)
    if "image_rect" in image_topic:
        d = ()  # rectified images: no distortion left; P holds their intrinsics
        if len(p) == 12 and p[0] > 0 and p[5] > 0:
            fx, fy, cx, cy = p[0], p[5], p[2], p[6]
    width, height = int(msg.width), int(msg.height)
    if width <= 0 or height <= 0:
        raise UsageError(f"{origin}: image size {width}x{height} is not valid")
    cal = CameraIntrinsics(fx, fy, cx, cy, width, height)
    roi = getattr(msg, "roi", None)
    if roi is not None and int(roi.width) > 0 and int(roi.height) > 0:
        box = (int(roi.x_offset), int(roi.y_offset), int(roi.width), int(roi.height))
        if (box[2], box[3]) != (width, height):
            cal = cal.cropped(box)
    bx = max(1, int(getattr(msg, "binning_x", 0) or 0))
    by = max(1, int(getattr(msg, "binning_y", 0) or 0))
    if bx > 1 or by > 1:
        cal = cal.resized(cal.width_px // bx, cal.height_px // by)
    return Calibration(
        cal.fx_px,
        cal.fy_px,
        cal.cx_px,
        cal.cy_px,
        cal.width_px,
        cal.height_px,
        source=source,
        origin=origin,
        distortion_model=model,
        distortion=d,
        dropped_distortion=dropped,
    )
