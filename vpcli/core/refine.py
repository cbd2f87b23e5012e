"""Refinements of the method beyond the paper, each a small function gated by a parameter.

- ``flow.direction = "backward"``: the flow is computed from frame t to frame t-1 and the
  planar motion fitted to it, so the dominant plane is tested at the pixels of frame t
  (whose result it is) and every pixel of t has a source in t-1 under forward motion: the
  rows entering at the bottom of the image, which a forward flow cannot match and marks as
  obstacle, are matched. ``to_forward`` turns the results back into the forward quantities
  the potential uses (û = the planar displacement that brought each pixel of t there).
  The default is ``backward``; ``docs/paper.toml`` keeps the paper's ``forward`` (docs/method.md).
- ``plane.fill_unseen``: pixels whose planar motion takes them above or below the other
  frame have no measurable flow (the paper's test calls them obstacle: a false obstacle
  band along the bottom edge the floor leaves by); ``fill_unseen`` marks them as plane.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vpcli.core.records import FloatArray, ImageU8, PlaneFit


def to_forward(
    planar_x: FloatArray, planar_y: FloatArray, fit: PlaneFit
) -> tuple[FloatArray, FloatArray, PlaneFit]:
    """Return (ûx, ûy, fit) of a backward (t -> t-1) fit as forward quantities at t.

    A pixel x of frame t came from H_b(x) in t-1, so the forward displacement that arrived
    at x is x - H_b(x) = -û_b(x). The fit's matrix becomes
    H_b⁻¹, which maps t-1 to t as ``PlaneFit`` documents (unchanged if H_b is singular).
    """
    try:
        matrix = np.asarray(np.linalg.inv(fit.matrix), dtype=np.float64)
    except np.linalg.LinAlgError:
        matrix = fit.matrix
    return -planar_x, -planar_y, replace(fit, matrix=matrix)


def fill_unseen(plane: ImageU8, planar_y: FloatArray, *, margin_px: float = 1.0) -> ImageU8:
    """Return the plane with 255 wherever y + ûy falls above or below the image (less a
    margin): the rows the floor leaves or enters by under forward motion.

    Only rows: the left and right image edges carry the lateral repulsion (the mean of the
    gradient of the smoothed plane is set by its edge columns), so an obstacle there must
    stay an obstacle even where its flow cannot be measured. ``planar_y`` is the planar flow
    of the direction the flow was measured in (broadcasting to the plane's shape). The
    input is modified in place and returned.
    """
    h = plane.shape[0]
    ys = np.arange(h, dtype=np.float32)[:, None]
    ty = ys + planar_y
    with np.errstate(invalid="ignore"):
        out = (ty < margin_px) | (ty > h - 1 - margin_px)
    plane[np.broadcast_to(out, plane.shape)] = 255
    return plane
