"""A rival to the ground: another planar motion in view that takes the pixels it explains better.

The plane test accepts a pixel whose flow is within the tolerance of the ground's planar
flow. A wall ahead, near the floor's foot of it, or a facade beside the road moves like the
floor within that tolerance (the relative part grows with the flow), and is marked plane.
The rival is fitted on the view above the ground region; where it explains the flow
clearly better than the ground, over a small window, the pixels are not ground.

Its homographies map the pixels of the frame the flow starts from, like the ground's
(``core/ground.py``).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import GroundParams, PlaneParams
from vpcli.core.ground import Candidate, Samples, horizon_row, planar_residual
from vpcli.core.plane import fit_planar_motion, planar_flow_at
from vpcli.core.records import FloatArray, ImageU8

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

TRIES = 2
"""Robust fits above the region; the second on the samples the first did not explain."""

DISTINCT_FACTOR = 2.0
DISTINCT_PX = 0.3
"""A rival explains the ground region worse than the ground: its median residual there is at
least DISTINCT_FACTOR times the ground's + DISTINCT_PX (at the reference width)."""

HORIZON_APART = 0.25
"""A rival whose horizon is within this share of the height of the ground's is the far
floor, fitted apart (on the street frames a band of road ahead), not a rival."""

WINDOW_PX = 9
"""The residuals are compared as means over a window of this size (at the reference width)."""

MIN_TRUSTED_SHARE = 0.3
"""A window with fewer trusted pixels than this share is not compared."""

MAX_RESIDUAL_PX = 10.0
"""Residuals are clipped here before they are averaged: one wild flow does not decide."""

MAX_SAMPLES = 300
"""The rival is fitted on at most this many samples, taken evenly (a 160x120 frame has 300)."""

RANSAC_ITERATIONS = 100
"""The rival's robust fits draw at most this many samples of four (the ground's: 500): they
find a motion that holds half the samples above the region with 99.8 % confidence, 40 %
with 92 %. On the clips and rendered scenes no measure moved by more than 0.002 against
500, at about 0.5 ms a frame less."""


def fit_rival(
    samples: Samples,
    ground_fit: Candidate,
    *,
    plane: PlaneParams,
    threshold_px: float,
    tolerance_scale: float,
    shape: tuple[int, int],
    region_top: float,
) -> F64 | None:
    """Return the rival's homography, or None when the view above the region holds none.

    ``region_top`` is the top of the ground region as a share of the height; the samples
    above it are fitted. A fit that explains the region nearly as well as the ground, or
    that shares the ground's horizon, is the ground again.
    """
    src, dst, trusted = samples.src, samples.dst, samples.trusted
    region = trusted & samples.region
    if int(region.sum()) < 8:
        return None
    least = DISTINCT_FACTOR * ground_fit.region_residual_px + DISTINCT_PX * tolerance_scale
    left = trusted & (src[:, 1] < region_top * shape[0])
    drawing = dataclasses.replace(
        plane, ransac_iterations=min(plane.ransac_iterations, RANSAC_ITERATIONS)
    )
    centre = ((shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0)
    for _ in range(TRIES):
        if int(left.sum()) < 8:
            return None
        chosen = np.flatnonzero(left)
        if len(chosen) > MAX_SAMPLES:  # evenly: the robust fit's cost grows with them
            chosen = chosen[:: math.ceil(len(chosen) / MAX_SAMPLES)]
        fit = fit_planar_motion(src[chosen], dst[chosen], drawing, threshold_px=threshold_px)
        if fit is None:
            return None
        rival_res, _ = planar_residual(fit.matrix, src[region], dst[region])
        if float(np.median(rival_res)) >= least and not _same_horizon(
            fit.matrix, ground_fit.horizon_row_px, centre, shape[0]
        ):
            return fit.matrix
        res, _ = planar_residual(fit.matrix, src, dst)
        left &= ~(res < threshold_px)
    return None


def _same_horizon(
    matrix: F64, ground_row_px: float | None, centre: tuple[float, float], height_px: int
) -> bool:
    """Return whether the motion's horizon is near the ground's (False when either has none)."""
    if ground_row_px is None:
        return False
    row = horizon_row(matrix, column_px=centre[0], centre_row_px=centre[1])
    return row is not None and abs(row - ground_row_px) < HORIZON_APART * height_px


def cede_to_rival(
    plane_mask: ImageU8,
    flow: FloatArray,
    ground_flow: tuple[FloatArray, FloatArray],
    rival: F64,
    trusted: BoolArray | None,
    *,
    ground: GroundParams,
    tolerance_scale: float,
) -> ImageU8:
    """Return the plane without the patches that the rival motion explains clearly better.

    ``ground_flow`` is the ground's planar flow (x, y) at every pixel, ``rival`` the rival's
    homography; ``trusted`` the flow confidence (None: every pixel is compared).
    """
    # compared at about the reference width: every f-th pixel (the window is that wide)
    f = max(1, int(tolerance_scale))
    ux, uy = ground_flow[0][::f, ::f], ground_flow[1][::f, ::f]
    h, w = plane_mask.shape
    columns = np.arange(0, w, f, dtype=np.float32)[None, :]
    rows = np.arange(0, h, f, dtype=np.float32)[:, None]
    vx, vy = planar_flow_at(rival, columns, rows)
    fx, fy = flow[::f, ::f, 0], flow[::f, ::f, 1]
    ground_res = np.minimum(np.hypot(fx - ux, fy - uy), MAX_RESIDUAL_PX)
    rival_res = np.minimum(np.hypot(fx - vx, fy - vy), MAX_RESIDUAL_PX)
    k = max(3, round(WINDOW_PX * tolerance_scale / f) | 1)
    if trusted is None:
        ground_mean = cv2.blur(ground_res, (k, k))
        rival_mean = cv2.blur(rival_res, (k, k))
        compared = np.ones(ground_res.shape, bool)
    else:
        weight = trusted[::f, ::f].astype(np.float32)
        count = cv2.blur(weight, (k, k))
        compared = count >= MIN_TRUSTED_SHARE
        safe = np.maximum(count, 1e-6)
        ground_mean = cv2.blur(ground_res * weight, (k, k)) / safe
        rival_mean = cv2.blur(rival_res * weight, (k, k)) / safe
    taken = (
        compared
        & (plane_mask[::f, ::f] > 0)
        & (rival_mean < ground.rival_ratio * ground_mean)
        & (ground_mean - rival_mean > ground.rival_margin_px * tolerance_scale)
        & (np.hypot(ux, uy) >= ground.min_parallax_px * tolerance_scale)
    )
    if not taken.any():
        return plane_mask
    if ground.rival_min_area > 0.0:
        _, labels, stats, _ = cv2.connectedComponentsWithStats(taken.view(np.uint8), connectivity=4)
        large = stats[:, cv2.CC_STAT_AREA] >= ground.rival_min_area * taken.size
        large[0] = False
        taken = large[labels]
    if f > 1:
        taken = np.repeat(np.repeat(taken, f, axis=0), f, axis=1)[:h, :w]
    out: ImageU8 = plane_mask.copy()
    out[taken] = 0
    return out
