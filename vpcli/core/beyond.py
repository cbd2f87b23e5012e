"""Obstacle patches whose flow puts them beyond the ground: reflections in it, not obstacles.

The paper's test calls obstacle every pixel whose flow differs from the ground's planar flow
û. The sign of the difference says more. Relative to the ground, the flow of a scene point
is parallax: it grows with the inverse of the point's depth. Under forward motion, a point
nearer than the ground along the same ray moves faster than the ground would there, and one
farther moves slower. Whatever stands on the floor below its horizon occludes the floor
behind it, so it is nearer. A pixel that moves slower than the ground is seen in or through
the ground, not on it: a ceiling light mirrored by a glossy floor, a wet road's reflection.
It is also what a flow that falls short of a large displacement gives.

So ``rel``, the residual along the planar flow relative to it, ``(u - û)·û / |û|²``, is
positive for what stands on the ground, 0 on the ground, between -1 and 0 beyond it, and
-1 for what does not move at all: far away, or moving with the camera, like a car ahead at
the same speed, which is an obstacle. An obstacle patch enclosed by the ground (as
:func:`vpcli.core.confidence.enclosed_patches` defines it) becomes ground when its median
``rel`` lies between ``-rel_max`` and ``-rel_min`` and its residual runs along the planar
flow rather than across it (in a turn the residual of an obstacle need not run along û).
A drop-off also lies beyond the ground, but seen from the floor it reaches the far side of
the view and is not enclosed. The rows beyond the ground's horizon count as obstacle.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from vpcli.core.confidence import enclosed_patches
from vpcli.core.plane import PLANE
from vpcli.core.records import FloatArray, ImageU8

MIN_PATCH_PX = 4
"""Smaller patches are left as they are (too few pixels for a median)."""

FEW_GROUPS = 8
"""Up to this many labels, each label's median is a partition of its own values; more are
sorted together. The same medians either way."""


def relative_residual(
    flow: FloatArray, ux: FloatArray, uy: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Return the residual ``u - û`` along and across the planar flow, relative to it.

    Along: ``(u - û)·û / |û|²``; across: ``|(u - û) × û| / |û|²``. Both are NaN where the
    flow is not finite or the planar flow is zero.
    """
    rx, ry = flow[..., 0] - ux, flow[..., 1] - uy
    norm2 = ux * ux + uy * uy
    with np.errstate(divide="ignore", invalid="ignore"):
        along = (rx * ux + ry * uy) / norm2
        across = np.abs(rx * uy - ry * ux) / norm2
    known = np.isfinite(along) & np.isfinite(across)
    return (
        np.asarray(np.where(known, along, np.nan), np.float32),
        np.asarray(np.where(known, across, np.nan), np.float32),
    )


def group_medians(
    labels: npt.NDArray[np.integer], values: FloatArray, n: int
) -> tuple[FloatArray, npt.NDArray[np.intp]]:
    """Return, per label 0 to n-1, the median of its finite values (NaN: none) and their count."""
    finite = np.isfinite(values)
    lab, val = labels[finite], values[finite]
    present = np.flatnonzero(np.bincount(lab, minlength=n)) if len(lab) else lab[:0]
    if len(present) <= FEW_GROUPS:  # the usual one or two patches: a partition each
        medians = np.full(n, np.nan, np.float32)
        counts = np.zeros(n, np.intp)
        for group in present:
            own = val if len(present) == 1 else val[lab == group]
            low, high = (len(own) - 1) // 2, len(own) // 2
            part = np.partition(own, (low, high))
            medians[group] = (part[low] + part[high]) * np.float32(0.5)
            counts[group] = len(own)
        return medians, counts
    order = np.lexsort((val, lab))
    lab, val = lab[order], val[order]
    counts = np.bincount(lab, minlength=n)
    starts = np.cumsum(counts) - counts
    medians = np.full(n, np.nan, np.float32)
    has = counts > 0
    lo = starts[has] + (counts[has] - 1) // 2
    hi = starts[has] + counts[has] // 2
    medians[has] = (val[lo] + val[hi]) * np.float32(0.5)
    return medians, counts


def label_beyond(
    plane: ImageU8,
    flow: FloatArray,
    ux: FloatArray,
    uy: FloatArray,
    *,
    cut_rows: int,
    share: float,
    rel_min: float,
    rel_max: float,
) -> ImageU8:
    """Return the plane with the enclosed obstacle patches beyond the ground set to plane.

    ``flow`` and the planar flow (ux, uy) are measured in the same direction, at the pixels
    of ``plane``; the rows above ``cut_rows`` are beyond the ground's horizon (obstacle for
    the enclosure, never changed). See the module's docstring.
    """
    h, w = plane.shape
    holes = plane == 0
    holes[:cut_rows] = False
    bounded = plane.copy()
    bounded[:cut_rows] = 0
    labels, enclosed = enclosed_patches(bounded, holes, share)
    if not enclosed.any():
        return plane
    ux_full = np.broadcast_to(ux, (h, w))
    uy_full = np.broadcast_to(uy, (h, w))
    iy, ix = _pixels_of(labels, enclosed)
    at = labels[iy, ix]
    rel, cross = relative_residual(flow[iy, ix], ux_full[iy, ix], uy_full[iy, ix])
    along, counts = group_medians(at, rel, len(enclosed))
    across, _ = group_medians(at, cross, len(enclosed))
    with np.errstate(invalid="ignore"):
        take = (counts >= MIN_PATCH_PX) & (-rel_max < along) & (along < -rel_min)
        take &= across < -along
    if not take.any():
        return plane
    out: ImageU8 = plane.copy()
    out[take[labels]] = PLANE
    return out


def _pixels_of(
    labels: npt.NDArray[np.int32], chosen: npt.NDArray[np.bool_]
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Return the rows and columns of the pixels whose label is chosen, in row-major order."""
    which = np.flatnonzero(chosen)
    inside = labels == which[0] if len(which) == 1 else chosen[labels]
    rows, cols = np.nonzero(inside)
    return rows, cols
