"""Environment maps: an image (dark = obstacle, light = floor) plus a TOML sidecar.

World frame: x to the right of the map image, y up (towards the image's top row), origin
at the map's bottom-left corner, metres; headings counter-clockwise from +x (REP 103).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import CameraParams as CameraParams
from vpcli.config import MapParams, StartParams
from vpcli.errors import InputError, UsageError
from vpcli.headers import check_image
from vpcli.limits import DEFAULT_LIMITS, LimitsParams
from vpcli.schema import check, param, set_values
from vpcli.sim.appearance import Appearance

BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float32]

OBSTACLE_BELOW = 128
"""Pixels darker than this (0..255 gray) are obstacles."""


@dataclass(frozen=True)
class Pose:
    """A robot pose in the world frame."""

    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True)
class MovingBox:
    """An obstacle with its own pose in one frame: a box standing on the floor.

    Centre (x_m, y_m) in the world frame, ``length_m`` along ``heading_rad``, ``width_m``
    across it, ``height_m`` tall. The renderer draws it (textured in its own frame, so its
    texture moves with it); the closed loop does not collide with it.
    """

    x_m: float = param(MISSING, "Centre x in the world frame.", unit="m")
    y_m: float = param(MISSING, "Centre y in the world frame.", unit="m")
    heading_rad: float = param(MISSING, "Heading of its length, CCW from +x.", unit="rad")
    length_m: float = param(4.2, "Length along the heading.", unit="m", low=0.01, high=100.0)
    width_m: float = param(1.8, "Width across the heading.", unit="m", low=0.01, high=100.0)
    height_m: float = param(1.5, "Height.", unit="m", low=0.01, high=100.0)

    def validate(self) -> MovingBox:
        """Raise UsageError on an out-of-range size; return self."""
        return check(self, "moving_box")


@dataclass(frozen=True)
class EnvMap:
    """An environment map: occupancy, scale, start pose, camera and rendering settings."""

    name: str
    occupied: BoolArray
    metres_per_pixel: float
    start: Pose
    camera: CameraParams
    obstacle_height_m: float = 1.0
    texture_seed: int = 0
    appearance: Appearance = field(default_factory=Appearance)
    """Textures, lane marks and a glossy floor's lights (Python API; not in sidecars)."""
    open_border: bool = False
    """Rendering only: rays leave the map through its border (floor and sky to infinity)
    instead of meeting a wall there. The closed loop still treats the border as obstacle."""

    @property
    def width_m(self) -> float:
        """Width of the map in metres."""
        return float(self.occupied.shape[1] * self.metres_per_pixel)

    @property
    def height_m(self) -> float:
        """Height (y extent) of the map in metres."""
        return float(self.occupied.shape[0] * self.metres_per_pixel)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Return the (row, column) of the map pixel holding a world point."""
        col = math.floor(x_m / self.metres_per_pixel)
        row = self.occupied.shape[0] - 1 - math.floor(y_m / self.metres_per_pixel)
        return row, col

    def to_pixel(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Return continuous map-image coordinates (column, row) of a world point."""
        return x_m / self.metres_per_pixel, self.occupied.shape[0] - y_m / self.metres_per_pixel


@dataclass(frozen=True)
class Clearance:
    """Distance from every map pixel centre to the nearest obstacle or border, metres."""

    distance_m: FloatArray
    metres_per_pixel: float

    def at(self, x_m: float, y_m: float) -> float:
        """Return the clearance at a world point (bilinear; 0 outside the map)."""
        h, w = self.distance_m.shape
        c = x_m / self.metres_per_pixel - 0.5
        r = h - y_m / self.metres_per_pixel - 0.5
        if not (-0.5 <= c <= w - 0.5 and -0.5 <= r <= h - 0.5):
            return 0.0
        c0 = min(max(math.floor(c), 0), w - 2)
        r0 = min(max(math.floor(r), 0), h - 2)
        fc = min(max(c - c0, 0.0), 1.0)
        fr = min(max(r - r0, 0.0), 1.0)
        d = self.distance_m
        top = d[r0, c0] * (1 - fc) + d[r0, c0 + 1] * fc
        bottom = d[r0 + 1, c0] * (1 - fc) + d[r0 + 1, c0 + 1] * fc
        return float(top * (1 - fr) + bottom * fr)


def distance_px(free: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
    """Return the exact distance from every nonzero pixel centre to the nearest zero one.

    The same bits wherever the image lies in memory and at any OpenCV thread count.
    """
    dist = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    # The precise transform is exact: each distance is the root of a whole number of square
    # pixels. Its float32 result differs by an ulp or two with where the image lies in
    # memory (2e-6 px, a /tmp check), which made two runs of one seed differ; snapped to
    # that whole number, the distances are the same bits always.
    return np.asarray(np.sqrt(np.rint(np.square(dist, dtype=np.float64))), np.float64)


def clearance_map(env: EnvMap) -> Clearance:
    """Return the distance transform of the free space (map border counts as obstacle)."""
    free = (~env.occupied).astype(np.uint8)
    padded = np.pad(free, 1, constant_values=0)
    dist = distance_px(padded)[1:-1, 1:-1]
    # distanceTransform measures to the nearest obstacle pixel centre; the obstacle's edge
    # is half a pixel nearer.
    dist_m = np.maximum(dist - 0.5, 0.0) * env.metres_per_pixel
    return Clearance(distance_m=dist_m.astype(np.float32), metres_per_pixel=env.metres_per_pixel)


def _map_gray(image: np.ndarray | None) -> np.ndarray | None:
    """Return a map image as 8-bit gray; transparent pixels count as floor (white)."""
    if image is None or image.size == 0:
        return None
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        return None
    if image.ndim == 2:
        return image
    channels = image.shape[2]
    gray = image[..., 0] if channels < 3 else cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2GRAY)
    if channels in (2, 4):
        alpha = image[..., -1].astype(np.float32) / 255.0
        gray = (gray.astype(np.float32) * alpha + 255.0 * (1.0 - alpha)).round()
    return np.asarray(gray, np.uint8)


def load_map(
    path: Path,
    *,
    overrides: Mapping[str, Any] | None = None,
    sidecar: Path | None = None,
    limits: LimitsParams = DEFAULT_LIMITS,
) -> EnvMap:
    """Load a map image and its TOML sidecar (``<stem>.toml`` beside it), then overrides.

    Overrides are ``{"metres_per_pixel": .., "start.x_m": .., "camera.pitch_deg": ..}``;
    None values are skipped. The image's header is checked against
    ``limits.max_map_pixels`` before it is decoded.
    """
    if not path.is_file():
        raise InputError(f"map not found: {path}")
    check_image(path, f"map {path}", limits, map_=True)
    image = _map_gray(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
    if image is None:
        raise InputError(f"cannot read map image {path} (expected PNG or another image)")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise InputError(f"map {path} is too small: {image.shape[1]}x{image.shape[0]} pixels")
    side = sidecar if sidecar is not None else path.with_suffix(".toml")
    data: dict[str, Any] = {}
    if side.is_file():
        try:
            data = tomllib.loads(side.read_text(encoding="utf-8-sig"))
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read map sidecar {side}: {exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise UsageError(f"invalid TOML in map sidecar {side}: {exc}") from exc
    elif sidecar is not None:
        raise InputError(f"map sidecar not found: {side}")
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        table, _, key = dotted.rpartition(".")
        target = data.setdefault(table, {}) if table else data
        if not isinstance(target, dict):
            raise UsageError(f"map sidecar {side}: [{table}] must be a table")
        target[key] = value
    return map_from_mapping(data, occupied=image < OBSTACLE_BELOW, name=path.stem, origin=str(side))


def map_from_mapping(
    data: Mapping[str, Any], *, occupied: BoolArray, name: str, origin: str = "map"
) -> EnvMap:
    """Build a map from sidecar data and an occupancy grid; validate it."""
    own = {k: v for k, v in data.items() if k not in ("start", "camera")}
    try:
        top = check(set_values(MapParams(), own, section=""), "")
        place = check(
            set_values(StartParams(), _table(origin, data, "start"), section="start"), "start"
        )
        camera = set_values(CameraParams(), _table(origin, data, "camera"), section="camera")
        camera.validate()
    except UsageError as exc:
        raise UsageError(f"{origin}: {exc}") from exc
    if top.metres_per_pixel is None:
        raise UsageError(
            f"{origin}: metres_per_pixel is not set (give it in the sidecar or an option)"
        )
    if place.x_m is None or place.y_m is None:
        raise UsageError(f"{origin}: start.x_m and start.y_m must be set")
    heading = place.heading_rad
    if place.heading_deg is not None:
        heading = math.radians(place.heading_deg)
    heading = math.remainder(heading, 2 * math.pi)  # any number of turns, as at most half one
    start = Pose(place.x_m, place.y_m, heading)
    mpp, height, seed = top.metres_per_pixel, top.obstacle_height_m, top.texture_seed
    env = EnvMap(
        name=name,
        occupied=np.ascontiguousarray(occupied, dtype=bool),
        metres_per_pixel=mpp,
        start=start,
        camera=camera,
        obstacle_height_m=height,
        texture_seed=seed,
    )
    if not (0.0 < start.x_m < env.width_m and 0.0 < start.y_m < env.height_m):
        raise UsageError(
            f"{origin}: start ({start.x_m:g}, {start.y_m:g}) m is outside the "
            f"{env.width_m:g} x {env.height_m:g} m map"
        )
    row, col = env.cell_of(start.x_m, start.y_m)
    if env.occupied[row, col]:
        raise UsageError(f"{origin}: start ({start.x_m:g}, {start.y_m:g}) m is on an obstacle")
    return env


def _table(origin: str, data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    """Return a sub-table (empty when absent); raise UsageError when not a table."""
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise UsageError(f"{origin}: {key} must be a table")
    return value
