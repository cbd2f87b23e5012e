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
from vpcli.core.ground import (
    Candidate,
    Samples,
    fit_alone,
    horizon_row,
    nearest_floor,
)
from vpcli.core.numeric import length, median
from vpcli.core.plane import fit_planar_motion, planar_flow_at
from vpcli.core.records import FloatArray, ImageU8

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

TRIES = 2
"""Robust fits above the region; the second on the samples the first did not explain."""

DISTINCT_FACTOR = 4.0
"""A rival explains the ground region's lower half worse than the best planar motion there:
its median residual is at least DISTINCT_FACTOR times that motion's + ``ground.rival_margin_px``
(at the reference width). The best motion is the better of the ground's and a robust fit of
that lower half alone: driving at a wall whose foot is inside the region, the ground is a
compromise of floor and wall whose residual on the near floor is 2-6 times the floor's own
fit's, and against it the wall was the ground again from a floor share of 19 % (docs/method.md).
Against the compromise the factor was 2, with 0.3 px instead of the margin: a fixed floor that
grew with nothing while the flow shrank near the wall."""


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


class RivalFits:
    """The robust fits above the ground region, made once a pair and judged against a ground.

    The fits do not depend on the ground (the second is made on what the first left); only
    whether one of them is a rival does, so the ground's growth (before the ground is
    chosen) and the plane test (after) share them.
    """

    def __init__(
        self,
        samples: Samples,
        *,
        plane: PlaneParams,
        threshold_px: float,
        tolerance_scale: float,
        shape: tuple[int, int],
        region_top: float,
        margin_px: float,
    ) -> None:
        """Keep what the fits need; ``region_top`` is the top of the ground region (a share),
        ``margin_px`` the rival's least margin (``ground.rival_margin_px``)."""
        self.samples = samples
        self.margin_px = margin_px
        self.threshold_px = threshold_px
        self.tolerance_scale = tolerance_scale
        self.shape = shape
        self._drawing = dataclasses.replace(
            plane, ransac_iterations=min(plane.ransac_iterations, RANSAC_ITERATIONS)
        )
        self._left = samples.trusted & (samples.src[:, 1] < region_top * shape[0])
        self._fits: list[F64] = []
        self._done = False
        self._lower: BoolArray | None = None
        self._nearest: float | None = None

    def _fit(self, k: int) -> F64 | None:
        """Return the k-th fit above the region, made when first asked for (None: no more)."""
        while len(self._fits) <= k and not self._done:
            left = self._left
            if int(left.sum()) < 8:
                self._done = True
                break
            chosen = np.flatnonzero(left)
            if len(chosen) > MAX_SAMPLES:  # evenly: the robust fit's cost grows with them
                chosen = chosen[:: math.ceil(len(chosen) / MAX_SAMPLES)]
            src, dst = self.samples.src, self.samples.dst
            fit = fit_planar_motion(
                src[chosen], dst[chosen], self._drawing, threshold_px=self.threshold_px
            )
            if fit is None:
                self._done = True
                break
            self._fits.append(fit.matrix)
            res, _ = self.samples.residual(fit.matrix)
            self._left = left & ~(res < self.threshold_px)
        return self._fits[k] if k < len(self._fits) else None

    def _nearest_floor(self) -> BoolArray:
        """Return the trusted samples of the region's lower half (of the whole region when
        that half has fewer than 8), worked out when first asked for."""
        if self._lower is None:
            self._lower = nearest_floor(self.samples)
        return self._lower

    def _nearest_residual(self) -> float:
        """Return the median residual of a robust fit of the nearest floor's samples alone on
        them (inf: no fit), made when first asked for: only a close call needs it."""
        if self._nearest is None:
            nearest = fit_alone(
                self.samples, self._nearest_floor(), self._drawing, threshold_px=self.threshold_px
            )
            self._nearest = math.inf if nearest is None else nearest[1]
        return self._nearest

    def against(self, ground_fit: Candidate) -> F64 | None:
        """Return the rival to this ground, or None when the view above the region holds none.

        A fit that explains the region's lower half not clearly worse than the best planar
        motion there (DISTINCT_FACTOR), or that shares the ground's horizon, is the ground
        again. The best motion is the better of the ground and the nearest floor's own fit.
        """
        samples = self.samples
        if int((samples.trusted & samples.region).sum()) < 8:
            return None
        region = self._nearest_floor()
        own = median(samples.residual(ground_fit.fit.matrix)[0][region])
        margin = self.margin_px * self.tolerance_scale
        h, w = self.shape
        centre = ((w - 1) / 2.0, (h - 1) / 2.0)
        for k in range(TRIES):
            fit = self._fit(k)
            if fit is None:
                return None
            rival = median(samples.residual(fit)[0][region])
            if _same_horizon(fit, ground_fit.horizon_row_px, centre, h):
                continue
            if rival >= DISTINCT_FACTOR * own + margin:
                return fit  # clearly worse than the ground: than the best motion too
            if rival >= DISTINCT_FACTOR * min(own, self._nearest_residual()) + margin:
                return fit
        return None

    def apart_from(self, ground_fit: Candidate, ground: GroundParams) -> BoolArray | None:
        """Return the trusted samples the rival to this fit does not explain clearly better.

        None: there is no rival. "Clearly better", per sample: a residual under
        ``ground.rival_ratio`` times the fit's and smaller by ``ground.rival_margin_px``.
        """
        rival = self.against(ground_fit)
        if rival is None:
            return None
        own, _ = self.samples.residual(ground_fit.fit.matrix)
        other, _ = self.samples.residual(rival)
        better = (other < ground.rival_ratio * own) & (
            own - other > ground.rival_margin_px * self.tolerance_scale
        )
        return np.asarray(self.samples.trusted & ~better)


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
    ground_res = np.minimum(length(fx - ux, fy - uy), MAX_RESIDUAL_PX)
    rival_res = np.minimum(length(fx - vx, fy - vy), MAX_RESIDUAL_PX)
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
        & (length(ux, uy) >= ground.min_parallax_px * tolerance_scale)
    )
    if not taken.any():
        return plane_mask
    if ground.rival_min_area > 0.0:
        _, labels, stats, _ = cv2.connectedComponentsWithStats(taken.view(np.uint8), connectivity=4)
        large = stats[:, cv2.CC_STAT_AREA] >= ground.rival_min_area * taken.size
        large[0] = False
        taken = large[np.asarray(labels)]
    if f > 1:
        taken = np.repeat(np.repeat(taken, f, axis=0), f, axis=1)[:h, :w]
    out: ImageU8 = plane_mask.copy()
    out[taken] = 0
    return out
