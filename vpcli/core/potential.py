"""Gradient field of the smoothed dominant plane, the potential field and its mean."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vpcli.core.records import FloatArray, ImageU8


@dataclass(frozen=True)
class GradientField:
    """g = ∇(G * d), computed on a grid ``factor`` times coarser than the plane image.

    ``gx``/``gy`` are in units of the 0..255 plane image per pixel of the processed image.
    """

    gx: FloatArray
    gy: FloatArray
    factor: int

    def mean(self) -> tuple[float, float]:
        """Return the mean of g over the image."""
        return float(self.gx.mean()), float(self.gy.mean())

    def sample(self, x_px: FloatArray, y_px: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return g at points of the processed image (nearest cell of the coarse grid)."""
        h, w = self.gx.shape
        ix = np.clip(((x_px + 0.5) / self.factor).astype(np.intp), 0, w - 1)
        iy = np.clip(((y_px + 0.5) / self.factor).astype(np.intp), 0, h - 1)
        return self.gx[iy, ix], self.gy[iy, ix]


def gradient_field(plane: ImageU8, *, sigma_px: float) -> GradientField:
    """Return the gradient of the Gaussian-smoothed plane image (eq. 5).

    The plane is first reduced by an integer factor of about sigma/3 (area averaging),
    which keeps the smoothing exact to within a few percent at a fraction of the cost.
    Borders replicate, so an obstacle at the image edge repels as if it went on.
    """
    factor = max(1, int(sigma_px // 3))
    h, w = plane.shape
    image: np.ndarray = plane.astype(np.float32)
    if factor > 1:
        size = (max(1, w // factor), max(1, h // factor))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    sigma = sigma_px / factor
    smooth = cv2.GaussianBlur(image, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    # Central differences (numpy.gradient's stencil), in per-processed-pixel units.
    gx = cv2.Sobel(
        smooth, cv2.CV_32F, 1, 0, ksize=1, scale=0.5 / factor, borderType=cv2.BORDER_REPLICATE
    )
    gy = cv2.Sobel(
        smooth, cv2.CV_32F, 0, 1, ksize=1, scale=0.5 / factor, borderType=cv2.BORDER_REPLICATE
    )
    return GradientField(
        gx=np.asarray(gx, np.float32), gy=np.asarray(gy, np.float32), factor=factor
    )


def mean_planar_flow_on_plane(
    plane: ImageU8, planar_x: FloatArray, planar_y: FloatArray
) -> tuple[float, float]:
    """Return the sum of û over the plane pixels divided by the number of all pixels.

    A plane pixel without a finite û (on the ground's vanishing line, which the labelling of
    untrusted pixels can reach) adds nothing: one would make the force NaN.
    """
    on = plane > 0
    n = plane.size
    if n == 0:
        return 0.0, 0.0
    x, y = planar_x[on], planar_y[on]
    sum_x, sum_y = x.sum(), y.sum()
    if not (math.isfinite(sum_x) and math.isfinite(sum_y)):
        finite = np.isfinite(x) & np.isfinite(y)
        sum_x, sum_y = x[finite].sum(), y[finite].sum()
    return float(sum_x / n), float(sum_y / n)


def control_force(
    gradient_mean: tuple[float, float],
    planar_mean: tuple[float, float],
    *,
    repulsive_weight: float,
    attractive_weight: float,
) -> tuple[float, float]:
    """Return p̄ = mean(p) with p = w_r g - w_a û on the plane and w_r g elsewhere (eq. 6-7)."""
    fx = repulsive_weight * gradient_mean[0] - attractive_weight * planar_mean[0]
    fy = repulsive_weight * gradient_mean[1] - attractive_weight * planar_mean[1]
    return fx, fy
