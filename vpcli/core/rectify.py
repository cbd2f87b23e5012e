"""Lens distortion removed from the processed frames, so the floor's motion is a homography.

A plane's image motion is a homography only through a pinhole camera. A wide-angle lens
bends straight lines, and with them the floor's flow: near the edges of a barrel-distorted
view no homography explains it. With distortion coefficients, every processed frame is
resampled into the pinhole image of the same camera matrix K (``cv2.remap``, bilinear;
the fisheye model with ``cv2.fisheye``), before the flow. Everything after works on the
rectified frame: the layers, the plane and the intrinsics, which then have no distortion.
Keeping K crops a barrel-distorted view's periphery, as ROS ``image_proc`` does.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from vpcli.core.camera import CameraIntrinsics
from vpcli.core.records import ImageU8
from vpcli.errors import UsageError

MAX_INVALID_SHARE = 0.5
"""Largest share of the rectified image that may have no source in the frame.

A calibration's polynomial often folds back in the corners that its chessboard views did
not reach; those pixels are left without a source. More than half means the coefficients
do not belong to this camera (or this image size)."""


class Rectifier:
    """Resamples frames of one size into the pinhole image of the same camera matrix."""

    def __init__(self, intrinsics: CameraIntrinsics, *, where: str = "camera intrinsics") -> None:
        self.intrinsics = intrinsics
        size = intrinsics.size
        k = intrinsics.matrix()
        d = np.asarray(intrinsics.distortion, np.float64)
        if intrinsics.fisheye:
            map_x, map_y = cv2.fisheye.initUndistortRectifyMap(
                k, d.reshape(4, 1), np.eye(3), k, size, cv2.CV_32FC1
            )
        else:
            map_x, map_y = cv2.initUndistortRectifyMap(k, d, None, k, size, cv2.CV_32FC1)
        invalid = _without_source(map_x, map_y)
        self.invalid_share = float(invalid.mean())
        """Share of the rectified image without a source: outside the frame, or where the
        lens model folds back. These pixels repeat the frame's corner pixel: no texture,
        so the flow's confidence check does not trust them."""
        if self.invalid_share > MAX_INVALID_SHARE:
            raise UsageError(
                f"{where}: the distortion coefficients leave {self.invalid_share:.0%} of the "
                "rectified image without a source in the frame (outside it or folded back); "
                "are they for this camera and image size?"
            )
        map_x[invalid] = -1.0e4
        map_y[invalid] = -1.0e4
        self._maps = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

    def apply(self, gray: ImageU8) -> ImageU8:
        """Return the rectified frame; frames of another size are returned as they are."""
        h, w = gray.shape[:2]
        if (w, h) != self.intrinsics.size:
            return gray
        out = cv2.remap(
            gray, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        return np.asarray(out, np.uint8)

    def apply_mask(self, mask: np.ndarray) -> np.ndarray:
        """Return a mask of the unrectified frame in the rectified one (nearest neighbour).

        The mask is first resized (nearest) to the processed size, so truth masks of the
        input frames can be scored against the planes of a rectified run.
        """
        w, h = self.intrinsics.size
        if mask.shape[:2] != (h, w):
            mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST)
        out = cv2.remap(
            mask, self._maps[0], self._maps[1], cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
        )
        return np.asarray(out, mask.dtype)

    def record(self) -> dict[str, object]:
        """Return what rebuilds this rectifier (``from_record``), JSON-ready."""
        i = self.intrinsics
        return {
            "fx_px": i.fx_px,
            "fy_px": i.fy_px,
            "cx_px": i.cx_px,
            "cy_px": i.cy_px,
            "width_px": i.width_px,
            "height_px": i.height_px,
            "distortion": list(i.distortion),
            "distortion_model": i.distortion_model,
        }

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> Rectifier:
        """Return the rectifier a ``record`` describes; UsageError when it is not valid."""
        try:
            intrinsics = CameraIntrinsics(
                float(record["fx_px"]),
                float(record["fy_px"]),
                float(record["cx_px"]),
                float(record["cy_px"]),
                int(record["width_px"]),
                int(record["height_px"]),
                distortion=tuple(float(v) for v in record["distortion"]),
                distortion_model=str(record["distortion_model"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"not a rectification record: {exc}") from exc
        return cls(intrinsics)


def _without_source(map_x: np.ndarray, map_y: np.ndarray) -> np.ndarray:
    """Return where a rectification map has no source: outside the frame or folded back.

    Folded: the map's Jacobian is not positive there, and so is everything farther from the
    map's centre (its least-moving point) than the nearest such pixel.
    """
    h, w = map_x.shape
    finite = np.isfinite(map_x) & np.isfinite(map_y)
    mx = np.where(finite, map_x, 0.0)
    my = np.where(finite, map_y, 0.0)
    inside = finite & (mx >= -0.5) & (mx <= w - 0.5) & (my >= -0.5) & (my <= h - 0.5)
    dxdu, dxdv = np.gradient(mx, axis=1), np.gradient(mx, axis=0)
    dydu, dydv = np.gradient(my, axis=1), np.gradient(my, axis=0)
    folded = (dxdu * dydv - dxdv * dydu) <= 0.0
    if folded.any():
        shift = np.hypot(mx - np.arange(w)[None, :], my - np.arange(h)[:, None])
        cy, cx = np.unravel_index(int(np.argmin(np.where(finite, shift, np.inf))), (h, w))
        radius = np.hypot(np.arange(w)[None, :] - cx, np.arange(h)[:, None] - cy)
        folded = radius >= radius[folded].min()
    return np.asarray(~inside | folded | ~finite)
