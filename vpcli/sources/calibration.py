"""Camera intrinsics given by the user: the ``--camera`` option and calibration files.

Formats (docs/inputs.md): ``--camera fx,fy,cx,cy`` in pixels of the input frames; a ROS
``camera_info`` YAML file (the format of camera_calibration_parsers); a TOML or JSON file
with ``fx_px, fy_px, cx_px, cy_px`` and optionally ``width_px, height_px`` (top level or
in a ``[camera]`` table); a JSON ``foxglove.CameraCalibration`` message.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vpcli.core.camera import CameraIntrinsics, check_distortion
from vpcli.errors import UsageError

SIMPLE_KEYS = (
    "fx_px",
    "fy_px",
    "cx_px",
    "cy_px",
    "width_px",
    "height_px",
    "distortion",
    "distortion_model",
)
"""Keys of the simple TOML/JSON calibration format; all but the first four are optional."""

YAML_SUFFIXES = (".yaml", ".yml")
TOML_SUFFIXES = (".toml",)
JSON_SUFFIXES = (".json",)


@dataclass(frozen=True)
class Calibration:
    """Pinhole intrinsics from one origin, for images of a known size or of any size.

    ``source`` is ``option``, ``file`` or ``mcap:<topic>``; ``origin`` says where exactly
    (the option, the file, the topic and its type).
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int | None
    height_px: int | None
    source: str
    origin: str
    distortion_model: str = ""
    distortion: tuple[float, ...] = ()
    """Lens distortion coefficients in OpenCV's order (ROS ``D``); empty: none given."""
    dropped_distortion: str = ""
    """Why a log's distortion coefficients were not used ('' when they were, or none)."""

    def __post_init__(self) -> None:
        """Reject non-finite values, non-positive focal lengths and sizes, bad distortion."""
        where = self.origin
        check_distortion(self.distortion, self.distortion_model, where)
        for name in ("fx_px", "fy_px", "cx_px", "cy_px"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise UsageError(f"{where}: {name} must be a finite number, got {value}")
        for name in ("fx_px", "fy_px"):
            if getattr(self, name) <= 0:
                raise UsageError(
                    f"{where}: focal length {name} must be positive, got {getattr(self, name)}"
                )
        if (self.width_px is None) != (self.height_px is None):
            raise UsageError(f"{where}: give both width_px and height_px, or neither")
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if value is not None and value <= 0:
                raise UsageError(f"{where}: {name} must be a positive integer, got {value}")

    @property
    def size_text(self) -> str:
        """Return 'WxH', or 'any size' when the calibration does not name one."""
        if self.width_px is None or self.height_px is None:
            return "any size"
        return f"{self.width_px}x{self.height_px}"

    def for_image(self, width_px: int, height_px: int) -> CameraIntrinsics:
        """Return the intrinsics of images of this size; UsageError for another size."""
        if self.width_px is not None and (self.width_px, self.height_px) != (width_px, height_px):
            raise UsageError(
                f"{self.origin} is a calibration for {self.size_text} images, but the images "
                f"are {width_px}x{height_px}"
            )
        if not (-0.5 <= self.cx_px <= width_px - 0.5 and -0.5 <= self.cy_px <= height_px - 0.5):
            raise UsageError(
                f"{self.origin}: principal point ({self.cx_px:g}, {self.cy_px:g}) lies outside "
                f"the {width_px}x{height_px} image; are these intrinsics for another image size?"
            )
        return CameraIntrinsics(
            fx_px=float(self.fx_px),
            fy_px=float(self.fy_px),
            cx_px=float(self.cx_px),
            cy_px=float(self.cy_px),
            width_px=width_px,
            height_px=height_px,
            distortion=tuple(float(v) for v in self.distortion),
            distortion_model=self.distortion_model,
        )

    def record(self, intrinsics: CameraIntrinsics) -> dict[str, Any]:
        """Return the summary.json record of these intrinsics applied to the images."""
        out: dict[str, Any] = {
            "source": self.source,
            "origin": self.origin,
            "fx_px": intrinsics.fx_px,
            "fy_px": intrinsics.fy_px,
            "cx_px": intrinsics.cx_px,
            "cy_px": intrinsics.cy_px,
            "width_px": intrinsics.width_px,
            "height_px": intrinsics.height_px,
        }
        if self.distortion_model:
            out["distortion_model"] = self.distortion_model
        if self.distortion:
            out["distortion"] = [float(v) for v in self.distortion]
        return out


CAMERA_OPTION_LENGTHS = (4, 5, 6, 8, 9, 12)
"""Numbers ``--camera`` takes: fx fy cx cy, then k1 [k2 [p1 p2 [k3 [k4 k5 k6]]]]."""


def parse_camera_option(text: str) -> Calibration:
    """Parse ``--camera fx,fy,cx,cy[,k1[,k2[,p1,p2[,k3[,k4,k5,k6]]]]]`` (input pixels)."""
    parts = text.replace(" ", "").split(",")
    usage = (
        "--camera must be fx,fy,cx,cy in pixels, optionally followed by the distortion "
        f"coefficients k1[,k2[,p1,p2[,k3[,k4,k5,k6]]]] (4, 5, 6, 8, 9 or 12 numbers), got {text!r}"
    )
    if len(parts) not in CAMERA_OPTION_LENGTHS:
        raise UsageError(usage)
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise UsageError(usage) from exc
    fx, fy, cx, cy = values[:4]
    d = values[4:]
    distortion = tuple(d + [0.0] * (4 - len(d))) if 0 < len(d) < 4 else tuple(d)
    return Calibration(
        fx,
        fy,
        cx,
        cy,
        None,
        None,
        source="option",
        origin="--camera",
        distortion_model="plumb_bob" if distortion else "",
        distortion=distortion,
    )


def _distortion_list(value: Any, name: str, where: str) -> tuple[float, ...]:
    """Return a list of distortion coefficients; UsageError for anything else."""
    if value is None:
        return ()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise UsageError(f"{where}: {name} must be a list of numbers, got {value!r}")
    return tuple(_number(v, name, where) for v in value)


def load_calibration_file(path: Path) -> Calibration:
    """Read a calibration file: ROS camera_info YAML, simple TOML or JSON (by suffix)."""
    suffix = path.suffix.lower()
    if suffix not in (*YAML_SUFFIXES, *TOML_SUFFIXES, *JSON_SUFFIXES):
        raise UsageError(
            f"calibration file {path} must end in .yaml/.yml (ROS camera_info), .toml or .json"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise UsageError(f"calibration file not found: {path}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read calibration file {path}: {exc}") from exc
    where = f"calibration file {path}"
    if suffix in YAML_SUFFIXES:
        return _from_ros_yaml(_parse(text, where, "YAML"), where)
    if suffix in TOML_SUFFIXES:
        return _from_simple(_parse(text, where, "TOML"), where)
    data = _parse(text, where, "JSON")
    if isinstance(data, Mapping) and "K" in data:
        return foxglove_calibration(data, source="file", origin=where)
    return _from_simple(data, where)


def _parse(text: str, where: str, fmt: str) -> Any:
    """Parse YAML, TOML or JSON text; UsageError naming the file when it is not valid."""
    loads: Callable[[str], Any]
    errors: type[Exception]
    if fmt == "YAML":
        import yaml

        loads, errors = yaml.safe_load, yaml.YAMLError
    elif fmt == "TOML":
        import tomllib

        loads, errors = tomllib.loads, tomllib.TOMLDecodeError
    else:
        loads, errors = json.loads, json.JSONDecodeError
    try:
        return loads(text)
    except errors as exc:
        raise UsageError(f"{where} is not valid {fmt}: {exc}") from exc


def _number(value: Any, name: str, where: str) -> float:
    """Return a value as a float; UsageError for anything but a real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UsageError(f"{where}: {name} must be a number, got {value!r}")
    return float(value)


def _size(value: Any, name: str, where: str) -> int:
    """Return a value as a positive integer size; UsageError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise UsageError(f"{where}: {name} must be a positive integer, got {value!r}")
    return value


def _from_simple(data: Any, where: str) -> Calibration:
    """Read the simple format: fx_px, fy_px, cx_px, cy_px [, width_px, height_px]."""
    if (
        isinstance(data, Mapping)
        and set(data) == {"camera"}
        and isinstance(data["camera"], Mapping)
    ):
        data = data["camera"]
    if not isinstance(data, Mapping):
        raise UsageError(f"{where} must hold a table of {', '.join(SIMPLE_KEYS)}")
    unknown = sorted(set(data) - set(SIMPLE_KEYS))
    if unknown:
        raise UsageError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(SIMPLE_KEYS)}")
    missing = [k for k in SIMPLE_KEYS[:4] if k not in data]
    if missing:
        raise UsageError(f"{where}: missing {', '.join(missing)}")
    width = _size(data["width_px"], "width_px", where) if "width_px" in data else None
    height = _size(data["height_px"], "height_px", where) if "height_px" in data else None
    fx, fy, cx, cy = (_number(data[k], k, where) for k in SIMPLE_KEYS[:4])
    distortion = _distortion_list(data.get("distortion"), "distortion", where)
    model = data.get("distortion_model", "plumb_bob" if distortion else "")
    if not isinstance(model, str):
        raise UsageError(f"{where}: distortion_model must be a string, got {model!r}")
    return Calibration(
        fx,
        fy,
        cx,
        cy,
        width,
        height,
        source="file",
        origin=where,
        distortion_model=model,
        distortion=distortion,
    )


def _matrix_data(data: Mapping[str, Any], key: str, length: int, where: str) -> list[float]:
    """Return the ``data`` list of a ROS YAML matrix entry ``{rows, cols, data}``."""
    entry = data.get(key)
    values = entry.get("data") if isinstance(entry, Mapping) else None
    if not isinstance(values, list) or len(values) != length:
        raise UsageError(f"{where}: {key} must have a data list of {length} numbers")
    return [_number(v, f"{key} data", where) for v in values]


def _from_ros_yaml(data: Any, where: str) -> Calibration:
    """Read a ROS camera_info YAML file (camera_calibration_parsers)."""
    if not isinstance(data, Mapping):
        raise UsageError(f"{where} is not a ROS camera_info YAML file (no mapping at the top)")
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            raise UsageError(f"{where}: missing {key} (is it a ROS camera_info YAML file?)")
    k = _matrix_data(data, "camera_matrix", 9, where)
    width = _size(data["image_width"], "image_width", where)
    height = _size(data["image_height"], "image_height", where)
    model = data.get("distortion_model", "")
    entry = data.get("distortion_coefficients")
    values = entry.get("data") if isinstance(entry, Mapping) else entry
    distortion = _distortion_list(values, "distortion_coefficients data", where)
    return Calibration(
        k[0],
        k[4],
        k[2],
        k[5],
        width,
        height,
        source="file",
        origin=where,
        distortion_model=str(model or ""),
        distortion=distortion,
    )


def foxglove_calibration(data: Mapping[str, Any], *, source: str, origin: str) -> Calibration:
    """Read a foxglove.CameraCalibration message given as JSON data (width, height, K)."""
    k = data.get("K")
    if not isinstance(k, Sequence) or isinstance(k, str) or len(k) != 9:
        raise UsageError(f"{origin}: K must be a list of 9 numbers")
    values = [_number(v, "K", origin) for v in k]
    width = _size(data.get("width"), "width", origin)
    height = _size(data.get("height"), "height", origin)
    return Calibration(
        values[0],
        values[4],
        values[2],
        values[5],
        width,
        height,
        source=source,
        origin=origin,
        distortion_model=str(data.get("distortion_model", "") or ""),
        distortion=_distortion_list(data.get("D"), "D", origin),
    )


def camera_request(camera: str | None, calibration: Path | None) -> Calibration | None:
    """Return what ``--camera`` or ``--calibration`` ask for (at most one), or None."""
    if camera is not None and calibration is not None:
        raise UsageError("give --camera or --calibration, not both")
    if camera is not None:
        return parse_camera_option(camera)
    if calibration is not None:
        return load_calibration_file(calibration)
    return None


@dataclass(frozen=True)
class IntrinsicsChoice:
    """The intrinsics a run uses (None without), its summary record and any warnings."""

    intrinsics: CameraIntrinsics | None
    record: dict[str, Any]
    warnings: tuple[str, ...] = ()


def describe_intrinsics(record: Mapping[str, Any]) -> str:
    """Return the one-line description of a summary.json intrinsics record."""
    if record.get("source", "none") == "none":
        return f"none ({record.get('reason', 'not given')})"
    r = record
    text = (
        f"fx {r['fx_px']:.6g} fy {r['fy_px']:.6g} cx {r['cx_px']:.6g} cy {r['cy_px']:.6g} px "
        f"for {r['width_px']}x{r['height_px']} images, from {r['origin']}"
    )
    coefficients = r.get("distortion")
    if coefficients and any(v != 0.0 for v in coefficients):
        shown = ",".join(f"{v:.6g}" for v in coefficients)
        done = "rectified" if r.get("rectified") else "not rectified (frames.rectify = false)"
        text += f"; {r.get('distortion_model') or 'plumb_bob'} distortion {shown}, {done}"
    return text


def no_intrinsics(reason: str, warnings: Sequence[str] = ()) -> IntrinsicsChoice:
    """Return the choice of a run without intrinsics, with the reason."""
    return IntrinsicsChoice(None, {"source": "none", "reason": reason}, tuple(warnings))


def choose_intrinsics(
    requested: Calibration | None,
    logged: Calibration | None,
    log_note: str,
    image_size: tuple[int, int] | None,
) -> IntrinsicsChoice:
    """Return the intrinsics of a run for images of ``image_size`` (width, height).

    The user's ``requested`` intrinsics come first (a bad size is a UsageError); else the
    log's own calibration, which is skipped with a warning when it does not fit the images.
    """
    if requested is not None:
        if image_size is None:
            return no_intrinsics("no frame was read")
        intrinsics = requested.for_image(*image_size)
        record = requested.record(intrinsics)
        warnings: tuple[str, ...] = ()
        if logged is not None:
            record["overrides"] = logged.origin
            warnings = (f"{requested.origin} overrides the log's calibration ({logged.origin})",)
        return IntrinsicsChoice(intrinsics, record, warnings)
    if logged is None:
        return no_intrinsics(log_note or "no --camera or --calibration given")
    if image_size is None:
        return no_intrinsics("no frame was read")
    try:
        intrinsics = logged.for_image(*image_size)
    except UsageError as exc:
        text = f"{exc}; analysed without intrinsics (give --camera or --calibration)"
        return no_intrinsics(text, [text])
    return IntrinsicsChoice(intrinsics, logged.record(intrinsics))
