"""Parameter records of the pipeline, their defaults and validation; loading from TOML.

The TOML file mirrors the records: one table per record (``[flow]``, ``[plane]``,
``[ground]``, ``[confidence]``, ``[field]``, ``[control]``, ``[frames]``), keys named as the
fields. Every value has a default; ``docs/parameters.md`` explains each.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args

from vpcli.errors import UsageError
from vpcli.limits import LimitsParams

FlowMethod = Literal["dis", "farneback", "lk"]
DisPreset = Literal["ultrafast", "fast", "medium"]
FlowDirection = Literal["backward", "forward"]
MotionModel = Literal["affine", "homography"]
RobustMethod = Literal["ransac", "lmeds", "magsac"]
PlaneSelection = Literal["ground", "largest"]

FLOW_METHODS: tuple[str, ...] = get_args(FlowMethod)
DIS_PRESETS: tuple[str, ...] = get_args(DisPreset)
FLOW_DIRECTIONS: tuple[str, ...] = get_args(FlowDirection)
MOTION_MODELS: tuple[str, ...] = get_args(MotionModel)
ROBUST_METHODS: tuple[str, ...] = get_args(RobustMethod)
PLANE_SELECTIONS: tuple[str, ...] = get_args(PlaneSelection)


@dataclass(frozen=True)
class FlowParams:
    """Optical flow back end and its settings."""

    method: FlowMethod = "dis"
    dis_preset: DisPreset = "medium"
    farneback_pyr_scale: float = 0.5
    farneback_levels: int = 3
    farneback_winsize_px: int = 15
    farneback_iterations: int = 3
    farneback_poly_n: int = 5
    farneback_poly_sigma: float = 1.2
    lk_grid_step_px: int = 8
    lk_window_px: int = 21
    lk_levels: int = 3
    direction: FlowDirection = "backward"

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _choice("flow.method", self.method, FLOW_METHODS)
        _choice("flow.direction", self.direction, FLOW_DIRECTIONS)
        _choice("flow.dis_preset", self.dis_preset, DIS_PRESETS)
        _in_range("flow.farneback_pyr_scale", self.farneback_pyr_scale, 0.05, 0.95)
        _in_range("flow.farneback_levels", self.farneback_levels, 1, 10)
        _in_range("flow.farneback_winsize_px", self.farneback_winsize_px, 3, 101)
        _in_range("flow.farneback_iterations", self.farneback_iterations, 1, 50)
        _choice("flow.farneback_poly_n", self.farneback_poly_n, (5, 7))
        _in_range("flow.farneback_poly_sigma", self.farneback_poly_sigma, 0.5, 3.0)
        _in_range("flow.lk_grid_step_px", self.lk_grid_step_px, 2, 256)
        _in_range("flow.lk_window_px", self.lk_window_px, 5, 101)
        _in_range("flow.lk_levels", self.lk_levels, 0, 8)


@dataclass(frozen=True)
class PlaneParams:
    """Planar-motion fit (RANSAC) and the dominant-plane tolerance test."""

    model: MotionModel = "homography"
    robust_method: RobustMethod = "ransac"
    tolerance_px: float = 0.3
    tolerance_rel: float = 0.15
    min_fraction: float = 0.05
    tolerance_ref_width_px: int = 160
    ransac_iterations: int = 500
    ransac_confidence: float = 0.995
    ransac_threshold_ratio: float = 0.5
    seed: int = 0
    fit_step_px: int = 8
    clean_px: int = 2
    fill_unseen: bool = True

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _choice("plane.model", self.model, MOTION_MODELS)
        _choice("plane.robust_method", self.robust_method, ROBUST_METHODS)
        _in_range("plane.tolerance_px", self.tolerance_px, 1e-3, 1e3, low_open=True)
        _in_range("plane.tolerance_rel", self.tolerance_rel, 0.0, 10.0)
        _in_range("plane.min_fraction", self.min_fraction, 0.0, 1.0)
        _in_range("plane.tolerance_ref_width_px", self.tolerance_ref_width_px, 0, 100_000)
        _in_range("plane.ransac_iterations", self.ransac_iterations, 1, 1_000_000)
        _in_range("plane.ransac_confidence", self.ransac_confidence, 0.5, 1.0)
        _in_range("plane.ransac_threshold_ratio", self.ransac_threshold_ratio, 0.05, 2.0)
        _in_range("plane.seed", self.seed, 0, 2**31 - 1)
        _in_range("plane.fit_step_px", self.fit_step_px, 1, 256)
        _in_range("plane.clean_px", self.clean_px, 0, 50)


@dataclass(frozen=True)
class GroundParams:
    """How the ground is chosen among the planar-motion candidates (docs/method.md)."""

    select: PlaneSelection = "ground"
    use_region: bool = True
    region: tuple[float, float, float, float] = (0.2, 0.8, 0.65, 1.0)
    min_region_support: float = 0.3
    candidates: int = 3
    continuity: bool = True
    continuity_bonus: float = 0.15
    continuity_tolerance_rel: float = 0.25
    continuity_max_misses: int = 5
    horizon: bool = True
    horizon_margin_px: float = 0.0
    min_parallax_px: float = 1.0
    min_parallax_rel: float = 0.0
    normal: bool = True
    max_tilt_deg: float = 40.0

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _choice("ground.select", self.select, PLANE_SELECTIONS)
        if len(self.region) != 4:
            raise UsageError("ground.region must be four fractions: x0, x1, y0, y1")
        x0, x1, y0, y1 = self.region
        if not (0.0 <= x0 < x1 <= 1.0 and 0.0 <= y0 < y1 <= 1.0):
            raise UsageError(
                f"ground.region = {list(self.region)} is invalid: need 0 <= x0 < x1 <= 1 "
                "and 0 <= y0 < y1 <= 1 (fractions of the image width and height)"
            )
        _in_range("ground.min_region_support", self.min_region_support, 0.0, 1.0)
        _in_range("ground.candidates", self.candidates, 0, 10)
        _in_range("ground.continuity_bonus", self.continuity_bonus, 0.0, 1.0)
        _in_range("ground.continuity_tolerance_rel", self.continuity_tolerance_rel, 0.0, 10.0)
        _in_range("ground.continuity_max_misses", self.continuity_max_misses, 0, 10_000)
        _in_range("ground.horizon_margin_px", self.horizon_margin_px, -1e3, 1e3)
        _in_range("ground.max_tilt_deg", self.max_tilt_deg, 0.0, 90.0)
        _in_range("ground.min_parallax_px", self.min_parallax_px, 0.0, 1e3)
        _in_range("ground.min_parallax_rel", self.min_parallax_rel, 0.0, 10.0)


@dataclass(frozen=True)
class ConfidenceParams:
    """Where the flow is trusted, and how untrusted pixels get their label (docs/method.md)."""

    fb_check: bool = True
    fb_tolerance_px: float = 1.0
    fb_tolerance_rel: float = 0.1
    texture_min: float = 0.25
    photometric: bool = True
    photometric_tolerance: float = 6.0

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _in_range("confidence.fb_tolerance_px", self.fb_tolerance_px, 0.0, 1e3)
        _in_range("confidence.fb_tolerance_rel", self.fb_tolerance_rel, 0.0, 10.0)
        _in_range("confidence.texture_min", self.texture_min, 0.0, 1e6)
        _in_range("confidence.photometric_tolerance", self.photometric_tolerance, 0.0, 255.0)


@dataclass(frozen=True)
class FieldParams:
    """Gradient (repulsive) and planar-flow (attractive) parts of the potential field."""

    sigma_px: float = 12.0
    repulsive_weight: float = 1.0
    attractive_weight: float = 1.0
    grid_step_px: int = 16

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _in_range("field.sigma_px", self.sigma_px, 0.3, 500.0)
        _in_range("field.repulsive_weight", self.repulsive_weight, 0.0, 1e6)
        _in_range("field.attractive_weight", self.attractive_weight, 0.0, 1e6)
        _in_range("field.grid_step_px", self.grid_step_px, 2, 512)


@dataclass(frozen=True)
class ControlParams:
    """Control law: T = Tm cos(theta), R = Rm sin(theta)."""

    max_translation_m: float = 0.05
    max_rotation_rad: float = 0.2
    min_motion_px: float = 0.05

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _in_range("control.max_translation_m", self.max_translation_m, 0.0, 1e3)
        _in_range("control.max_rotation_rad", self.max_rotation_rad, 0.0, math.pi)
        _in_range("control.min_motion_px", self.min_motion_px, 0.0, 1e3)


@dataclass(frozen=True)
class FrameParams:
    """Which part of each frame is processed: a processing scale and a region of interest."""

    scale: float = 0.5
    min_width_px: int = 160
    roi_px: tuple[int, int, int, int] | None = None

    def validate(self) -> None:
        """Raise UsageError on an out-of-range value."""
        _in_range("frames.scale", self.scale, 0.05, 4.0)
        _in_range("frames.min_width_px", self.min_width_px, 0, 100_000)
        if self.roi_px is not None:
            if len(self.roi_px) != 4:
                raise UsageError("frames.roi_px must be four integers: x, y, width, height")
            x, y, w, h = self.roi_px
            if x < 0 or y < 0 or w < 8 or h < 8:
                raise UsageError(
                    f"frames.roi_px = {list(self.roi_px)} is invalid: x and y must be >= 0, "
                    "width and height >= 8 pixels"
                )


@dataclass(frozen=True)
class PipelineParams:
    """Every parameter of the per-frame pipeline."""

    flow: FlowParams = dataclasses.field(default_factory=FlowParams)
    plane: PlaneParams = dataclasses.field(default_factory=PlaneParams)
    ground: GroundParams = dataclasses.field(default_factory=GroundParams)
    confidence: ConfidenceParams = dataclasses.field(default_factory=ConfidenceParams)
    field: FieldParams = dataclasses.field(default_factory=FieldParams)
    control: ControlParams = dataclasses.field(default_factory=ControlParams)
    frames: FrameParams = dataclasses.field(default_factory=FrameParams)
    limits: LimitsParams = dataclasses.field(default_factory=LimitsParams)

    def validate(self) -> PipelineParams:
        """Raise UsageError on an out-of-range value; return self."""
        sections = (
            self.flow,
            self.plane,
            self.ground,
            self.confidence,
            self.field,
            self.control,
            self.frames,
        )
        for section in sections:
            section.validate()
        self.limits.validate()
        return self

    def with_overrides(self, overrides: Mapping[str, Any]) -> PipelineParams:
        """Return a copy with ``{"section.key": value}`` overrides applied (None is skipped)."""
        result = self
        for dotted, value in overrides.items():
            if value is None:
                continue
            section_name, _, key = dotted.partition(".")
            section = getattr(result, section_name)
            result = replace(result, **{section_name: _replace_checked(section, key, value)})
        return result

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Return the parameters as nested plain dicts (TOML-ready)."""
        out: dict[str, dict[str, Any]] = {}
        for f in fields(self):
            section = getattr(self, f.name)
            out[f.name] = {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(section).items()
                if v is not None
            }
        return out


_Section = TypeVar("_Section")


def _replace_checked(section: _Section, key: str, value: Any) -> _Section:
    """Replace one field of a section record, checking its name and type."""
    names = {f.name: f for f in fields(section)}  # type: ignore[arg-type]
    if key not in names:
        section_name = type(section).__name__
        raise UsageError(f"unknown parameter {key!r} in {section_name}; known: {sorted(names)}")
    current = getattr(section, key)
    value = _coerce(key, value, current, str(names[key].type))
    return replace(section, **{key: value})  # type: ignore[type-var]


def _coerce(key: str, value: Any, current: Any, type_text: str) -> Any:
    """Coerce a TOML or CLI value to the type of the field it sets."""
    if "tuple[float" in type_text:
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise UsageError(f"{key} must be a list of numbers, got {value!r}")
        return tuple(float(v) for v in value)
    if "tuple" in type_text:
        if not isinstance(value, (list, tuple)) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        ):
            raise UsageError(f"{key} must be a list of integers, got {value!r}")
        return tuple(value)
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise UsageError(f"{key} must be true or false, got {value!r}")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise UsageError(f"{key} must be an integer, got {value!r}")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UsageError(f"{key} must be a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise UsageError(f"{key} must be finite, got {value!r}")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise UsageError(f"{key} must be a string, got {value!r}")
        return value
    return value


def load_params(path: Path | None, base: PipelineParams | None = None) -> PipelineParams:
    """Load parameters from a TOML file over ``base`` (defaults when None)."""
    params = base or PipelineParams()
    if path is None:
        return params
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise UsageError(f"config file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read config file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"invalid TOML in {path}: {exc}") from None
    return params_from_mapping(data, base=params, origin=str(path))


def params_from_mapping(
    data: Mapping[str, Any], *, base: PipelineParams | None = None, origin: str = "config"
) -> PipelineParams:
    """Build parameters from nested ``{section: {key: value}}`` data over ``base``."""
    params = base or PipelineParams()
    sections = {f.name for f in fields(params)}
    overrides: dict[str, Any] = {}
    for section, table in data.items():
        if section not in sections:
            raise UsageError(f"{origin}: unknown section [{section}]; known: {sorted(sections)}")
        if not isinstance(table, Mapping):
            raise UsageError(f"{origin}: [{section}] must be a table")
        for key, value in table.items():
            overrides[f"{section}.{key}"] = value
    try:
        return params.with_overrides(overrides)
    except UsageError as exc:
        raise UsageError(f"{origin}: {exc}") from None


def params_to_toml(params: PipelineParams, *, header: str = "") -> str:
    """Serialise parameters as TOML that ``load_params`` reads back."""
    lines = [f"# {line}" for line in header.splitlines()]
    for section, table in params.to_dict().items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines).lstrip("\n") + "\n"


def _toml_value(value: Any) -> str:
    """Format one scalar or list as a TOML value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def _choice(name: str, value: Any, allowed: tuple[Any, ...]) -> None:
    """Raise UsageError unless value is one of allowed."""
    if value not in allowed:
        options = ", ".join(str(a) for a in allowed)
        raise UsageError(f"{name} = {value!r} is not one of: {options}")


def _in_range(name: str, value: float, low: float, high: float, *, low_open: bool = False) -> None:
    """Raise UsageError unless low <= value <= high (low < value when low_open)."""
    ok = (value > low if low_open else value >= low) and value <= high
    if not ok or (isinstance(value, float) and not math.isfinite(value)):
        bound = ">" if low_open else ">="
        raise UsageError(f"{name} = {value!r} is out of range: must be {bound} {low} and <= {high}")
