"""Result records of the per-frame pipeline."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float32]
ImageU8 = npt.NDArray[np.uint8]


class Status(str, Enum):
    """Outcome of one analysed frame pair."""

    OK = "ok"
    NO_PLANE = "no_plane"
    NO_MOTION = "no_motion"


class Reason(str, Enum):
    """Why a frame pair has no plane or no motion (empty for an ok frame)."""

    NONE = ""
    NO_FLOW = "no_flow"
    """Too few trusted flow samples: textureless, blurred or dark images."""
    NO_GROUND = "no_ground"
    """No planar-motion candidate explains the ground region in front of the robot."""
    NO_FIT = "no_fit"
    """The robust fit of the largest plane failed (``ground.select = "largest"``)."""
    SMALL_PLANE = "small_plane"
    """The plane covers less than ``plane.min_fraction`` of the image."""
    STILL = "still"
    """The planar flow is below ``control.min_motion_px``: the camera did not move."""


@dataclass(frozen=True)
class MotionCommand:
    """Control force and the motion command derived from it."""

    force_x: float
    force_y: float
    theta_rad: float
    translation_m: float
    rotation_rad: float


@dataclass(frozen=True)
class PlaneFit:
    """Planar motion fitted to the flow: a 3x3 matrix mapping points of t-1 to t."""

    matrix: npt.NDArray[np.float64]
    model: str
    inlier_fraction: float


@dataclass(frozen=True)
class Layers:
    """Per-frame images and vector fields, at processing resolution, for visualisation.

    ``dominant_plane`` is uint8 (H, W), 255 plane / 0 obstacle. The vector fields are
    sampled on the grid ``grid_x_px``/``grid_y_px`` (each (N,), pixel centres of the
    processed image) and are (N, 2) float32 in pixels per frame (gradient: 1/pixel
    of the 0..255 plane image, times the repulsive weight).
    """

    image: ImageU8
    dominant_plane: ImageU8
    grid_x_px: FloatArray
    grid_y_px: FloatArray
    planar_flow: FloatArray
    gradient: FloatArray
    potential: FloatArray


@dataclass(frozen=True)
class FrameResult:
    """Everything the pipeline computed for the frame pair ending at ``frame_index``."""

    frame_index: int
    timestamp_ns: int
    status: Status
    plane_fraction: float
    command: MotionCommand
    planar_flow_px: float
    fit: PlaneFit | None = None
    layers: Layers | None = None
    ground_normal: tuple[float, float, float] | None = None
    """Unit normal of the ground in the camera frame (x right, y down, z ahead), pointing
    from the ground towards the camera; None without intrinsics or when not measurable."""
    camera_pitch_rad: float | None = None
    """Angle of the optical axis below the ground plane (positive: looking down)."""
    reason: Reason = Reason.NONE
    """Why the status is not ok (see Reason)."""
