"""Where the flow can be trusted: forward-backward consistency, texture, photometric checks.

Pixels whose flow cannot be measured (textureless asphalt, sky, glare, occlusions) must not
count as obstacles just because their flow disagrees with the plane's. These functions
give, per pixel of the frame the flow starts from, whether the flow is trusted, and for the
untrusted ones whether the two images agree under the plane's motion (photometric test).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.core.numeric import length
from vpcli.core.plane import PLANE
from vpcli.core.records import FloatArray, ImageU8

BoolArray = npt.NDArray[np.bool_]


def forward_backward_error(flow: FloatArray, reverse: FloatArray) -> FloatArray:
    """Return |flow(x) + reverse(x + flow(x))| per pixel (inf where it leaves the image).

    ``flow`` goes from frame a to frame b at the pixels of a; ``reverse`` from b to a at the
    pixels of b. For a consistent pair the round trip returns to the start.
    """
    h, w = flow.shape[:2]
    back: FloatArray = np.asarray(
        cv2.remap(
            reverse,
            np.add(flow, _pixel_grid(h, w)),
            None,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(np.nan, np.nan),
        ),
        np.float32,
    )
    back += flow
    # numpy's rounding, not cv2.magnitude's: OpenCV's fused path depends on where the arrays
    # lie in memory, so the same pixel could differ by an ulp from one frame to the next
    err = length(back[..., 0], back[..., 1])
    err[np.isnan(err)] = np.inf
    return err


@functools.lru_cache(maxsize=4)
def _pixel_grid(h: int, w: int) -> FloatArray:
    """Return the (H, W, 2) float32 pixel coordinates (x, y), read-only (cached per size)."""
    grid = np.empty((h, w, 2), np.float32)
    grid[..., 0] = np.arange(w, dtype=np.float32)[None, :]
    grid[..., 1] = np.arange(h, dtype=np.float32)[:, None]
    grid.flags.writeable = False
    return grid


def texture_strength(gray: ImageU8, *, window_px: int = 7) -> FloatArray:
    """Return the smaller eigenvalue of the structure tensor per pixel, contrast-normalised.

    Computed with 3x3 Sobel derivatives (gray levels per pixel) averaged over a
    ``window_px`` box, on the image scaled to a standard deviation of 50 gray levels, so that
    the value does not depend on the exposure or contrast of the whole frame: about the
    squared contrast of the weaker direction of a frame of ordinary contrast.
    """
    # cv2.cornerMinEigenVal on 8-bit input divides the derivatives by 4 * window * 255 and
    # sums over the window: 255**2 / 4 from the Sobel scale 1/8 and the mean used here
    image = np.ascontiguousarray(gray, np.uint8)
    scale = 50.0 / max(float(cv2.meanStdDev(image)[1][0, 0]), 1.0)
    value: FloatArray = np.asarray(cv2.cornerMinEigenVal(image, window_px, ksize=3), np.float32)
    value *= np.float32(scale * scale * 255.0 * 255.0 / 4.0)
    return value


def trusted_flow(
    fb_error_px: FloatArray,
    flow_px: FloatArray,
    texture: FloatArray | None,
    *,
    fb_tolerance_px: float,
    fb_tolerance_rel: float,
    texture_min: float,
) -> BoolArray:
    """Return where the flow is trusted: consistent forward and backward, and textured."""
    mag = length(flow_px[..., 0], flow_px[..., 1])
    ok = np.asarray(fb_error_px < fb_tolerance_px + fb_tolerance_rel * mag)
    if texture is not None and texture_min > 0.0:
        ok &= texture >= texture_min
    return ok


def photometric_error(
    cur: ImageU8, prev: ImageU8, cur_to_prev: npt.NDArray[np.float64], *, window_px: int = 5
) -> FloatArray:
    """Return the mean absolute gray difference between ``cur`` and ``prev`` warped onto it.

    ``cur_to_prev`` maps pixels of ``cur`` to ``prev`` (the plane's backward motion); the
    difference is averaged over a ``window_px`` box. Pixels that come from outside ``prev``
    get +inf.
    """
    diff = _photometric_difference(cur, prev, cur_to_prev, window_px)
    return np.asarray(np.where(diff > OUTSIDE_DIFFERENCE, np.inf, diff), np.float32)


OUTSIDE_DIFFERENCE = 1e5
"""A mean difference above this comes from outside the warped frame (its border is -1e6)."""


def photometric_agrees(
    cur: ImageU8,
    prev: ImageU8,
    cur_to_prev: npt.NDArray[np.float64],
    tolerance: float,
    *,
    window_px: int = 5,
) -> BoolArray:
    """Return ``photometric_error(...) < tolerance`` without turning the outside into +inf.

    The same answer for a tolerance up to OUTSIDE_DIFFERENCE: a difference from outside is
    above it either way.
    """
    diff = _photometric_difference(cur, prev, cur_to_prev, window_px)
    if tolerance > OUTSIDE_DIFFERENCE:
        diff = np.where(diff > OUTSIDE_DIFFERENCE, np.float32(np.inf), diff)
    return np.asarray(diff < tolerance)


def _photometric_difference(
    cur: ImageU8, prev: ImageU8, cur_to_prev: npt.NDArray[np.float64], window_px: int
) -> FloatArray:
    """Return the box mean of |cur - prev warped onto it|, over 1e5 where from outside."""
    h, w = cur.shape
    warped = cv2.warpPerspective(
        prev.astype(np.float32),
        cur_to_prev,
        (w, h),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=-1e6,
    )
    diff = cv2.absdiff(cur.astype(np.float32), warped)
    return np.asarray(cv2.boxFilter(diff, -1, (window_px, window_px)), np.float32)


@dataclass(frozen=True)
class FlowCheck:
    """What the flow-confidence test of one pair needs; evaluated where it is asked for.

    The ground is chosen on the sampled flow, so only the samples are checked before it
    (:meth:`at`); the whole frame (:meth:`everywhere`) is checked for the plane test after.
    Both give the same answer at a pixel.
    """

    flow: FloatArray
    """The flow from a to b (the prewarped b, when the ground's motion was predicted)."""
    reverse: FloatArray | None
    """The flow from b to a, for the forward-backward check (None: no such check)."""
    texture: FloatArray | None
    """:func:`texture_strength` of a (None: no texture check)."""
    fb_tolerance_px: float
    fb_tolerance_rel: float
    texture_min: float

    def everywhere(self) -> BoolArray:
        """Return where the flow is trusted, per pixel of a (worked out once, read-only)."""
        return self._everywhere

    @functools.cached_property
    def _everywhere(self) -> BoolArray:
        """The answer of :meth:`everywhere`, worked out when first asked for."""
        fb = (
            forward_backward_error(self.flow, self.reverse)
            if self.reverse is not None
            else np.zeros(self.flow.shape[:2], np.float32)
        )
        trusted = self._trusted(fb, self.flow, self.texture)
        trusted.flags.writeable = False
        return trusted

    def at(self, ix: npt.NDArray[np.intp], iy: npt.NDArray[np.intp]) -> BoolArray:
        """Return whether the flow is trusted at the pixels (ix, iy) of a.

        Read from :meth:`everywhere`, which the plane test needs after the choice anyway.
        """
        return np.asarray(self._everywhere[iy, ix])

    def _trusted(self, fb: FloatArray, flow: FloatArray, texture: FloatArray | None) -> BoolArray:
        """Return :func:`trusted_flow` with this check's tolerances."""
        return trusted_flow(
            fb,
            flow,
            texture,
            fb_tolerance_px=self.fb_tolerance_px,
            fb_tolerance_rel=self.fb_tolerance_rel,
            texture_min=self.texture_min,
        )


def enclosed_patches(
    plane: ImageU8, holes: BoolArray, share: float
) -> tuple[npt.NDArray[np.int32], BoolArray]:
    """Return the labels of the patches of ``holes`` and, per label, whether plane encloses it.

    A patch is a connected (8-neighbour) set of ``holes`` pixels; its border is the pixels
    next to it, inside the image. It is enclosed when at least ``share`` of its border is
    plane. A pixel next to two patches counts for the one with the larger label. Label 0 (no
    patch) is never enclosed.
    """
    n, found = cv2.connectedComponents(holes.view(np.uint8), connectivity=8)
    labels = np.asarray(found, np.int32)
    if n <= 1:
        return labels, np.zeros(n, np.bool_)
    # float32 holds the labels exactly (fewer than 2**24 pixels); dilate spreads the largest
    grown = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8))
    border = ~holes & (grown > 0)
    owner = grown[border].astype(np.intp)
    total = np.bincount(owner, minlength=n)
    ground = np.bincount(owner, weights=plane[border] > 0, minlength=n)
    enclosed: BoolArray = (total > 0) & (ground >= share * np.maximum(total, 1))
    enclosed[0] = False
    return labels, enclosed


def label_enclosed(plane: ImageU8, untrusted: BoolArray, share: float) -> ImageU8:
    """Return the plane with the untrusted obstacle patches enclosed by plane set to plane.

    The patches are the connected sets of untrusted pixels that are 0 in ``plane``; see
    :func:`enclosed_patches` for when plane encloses one.
    """
    labels, enclosed = enclosed_patches(plane, untrusted & (plane == 0), share)
    if not enclosed.any():
        return plane
    out: ImageU8 = plane.copy()
    out[enclosed[labels]] = PLANE
    return out
