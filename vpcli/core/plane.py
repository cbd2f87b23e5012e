"""Planar motion fitted robustly to the flow, and the dominant-plane tolerance test."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import PlaneParams
from vpcli.core.numeric import linear_sum
from vpcli.core.records import FloatArray, ImageU8, PlaneFit

PLANE = 255

_CLASSIC_METHODS = {"ransac": cv2.RANSAC, "lmeds": cv2.LMEDS}


def sample_correspondences(flow: FloatArray, *, step_px: int) -> tuple[FloatArray, FloatArray]:
    """Return (points at t-1, points at t), each (N, 2) float32, on a grid of the flow."""
    xs, ys = grid_points(flow.shape[:2], step_px=step_px)
    return grid_correspondences(grid_flow(flow, step_px=step_px), xs, ys)


def grid_points(shape: tuple[int, int], *, step_px: int) -> tuple[FloatArray, FloatArray]:
    """Return the x (1, W') and y (H', 1) pixel coordinates of the sampling grid."""
    h, w = shape
    off = step_px // 2
    xs = np.arange(off, w, step_px).astype(np.float32)[None, :]
    ys = np.arange(off, h, step_px).astype(np.float32)[:, None]
    return xs, ys


def grid_flow(flow: FloatArray, *, step_px: int) -> FloatArray:
    """Return the flow at the sampling grid's points (:func:`grid_points`), (H', W', 2)."""
    off = step_px // 2
    return flow[off::step_px, off::step_px]


def grid_correspondences(
    sub: FloatArray, xs: FloatArray, ys: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Return (points at t-1, points at t) from the flow ``sub`` at the grid points (xs, ys)."""
    gx, gy = np.broadcast_arrays(xs, ys)
    src = np.stack([gx, gy], axis=-1).reshape(-1, 2)
    vec = sub.reshape(-1, 2)
    keep = np.isfinite(vec).all(axis=1)
    src = src[keep]
    return src, src + vec[keep]


def fit_planar_motion(
    src: FloatArray, dst: FloatArray, params: PlaneParams, *, threshold_px: float
) -> PlaneFit | None:
    """Fit the plane's motion robustly; return None when no model can be estimated."""
    minimum = 3 if params.model == "affine" else 4
    if len(src) < max(minimum, 8):
        return None
    if params.seed:
        # OpenCV's RANSAC and LMedS draw with their own fixed generator: the seed decides
        # the order of the samples, and so which ones they draw (seed 0: grid order).
        order = np.random.default_rng(params.seed).permutation(len(src))
        src, dst = src[order], dst[order]
    m: Any
    inliers: Any
    if params.robust_method in ("usac", "magsac"):
        m, inliers = _usac_fit(src, dst, params, threshold_px)
    elif params.model == "affine":
        m, inliers = cv2.estimateAffine2D(
            src,
            dst,
            method=_CLASSIC_METHODS[params.robust_method],
            ransacReprojThreshold=threshold_px,
            maxIters=params.ransac_iterations,
            confidence=params.ransac_confidence,
            refineIters=10,
        )
    else:
        m, inliers = cv2.findHomography(
            src,
            dst,
            _CLASSIC_METHODS[params.robust_method],
            ransacReprojThreshold=threshold_px,
            maxIters=params.ransac_iterations,
            confidence=params.ransac_confidence,
        )
    if m is None or inliers is None or not np.all(np.isfinite(m)):
        return None
    matrix = np.eye(3, dtype=np.float64)
    if m.shape == (2, 3):
        matrix[:2] = m
    else:
        matrix = np.asarray(m, dtype=np.float64)
    return PlaneFit(matrix=matrix, model=params.model, inlier_fraction=float(inliers.mean()))


def _usac_fit(
    src: FloatArray, dst: FloatArray, params: PlaneParams, threshold_px: float
) -> tuple[Any, Any]:
    """Fit with OpenCV's USAC framework: ``usac`` (RANSAC, then least squares on its
    inliers) or ``magsac`` (MAGSAC++); return (matrix, inlier mask) as OpenCV does."""
    usac = cv2.UsacParams()
    usac.confidence = params.ransac_confidence
    usac.maxIterations = params.ransac_iterations
    usac.threshold = threshold_px
    usac.randomGeneratorState = params.seed
    usac.sampler = cv2.SAMPLING_UNIFORM
    if params.robust_method == "magsac":
        usac.score = cv2.SCORE_METHOD_MAGSAC
        usac.loMethod = cv2.LOCAL_OPTIM_SIGMA
        usac.final_polisher = cv2.LSQ_POLISHER
        usac.final_polisher_iterations = 10
    else:
        # plain RANSAC: minimal samples drawn uniformly, scored by their inlier count, the
        # best kept (no local optimisation, no polish); the least-squares fit of its inliers
        # follows, as the classic estimator's Levenberg-Marquardt polish does
        usac.score = cv2.SCORE_METHOD_RANSAC
        usac.loMethod = cv2.LOCAL_OPTIM_NULL
        usac.final_polisher = cv2.NONE_POLISHER
    if params.model == "affine":
        m, inliers = cv2.estimateAffine2D(src, dst, usac)
    else:
        m, inliers = cv2.findHomography(src, dst, usac)
    if params.robust_method == "usac" and m is not None and inliers is not None:
        keep = inliers.ravel() > 0
        if int(keep.sum()) >= 8:
            polished = _least_squares(src[keep], dst[keep], params.model)
            if polished is not None:
                m = polished
    return m, inliers


def _least_squares(src: FloatArray, dst: FloatArray, model: str) -> npt.NDArray[np.float64] | None:
    """Return the least-squares motion of these correspondences (3x3, or 2x3 for affine)."""
    if model != "affine":
        return least_squares_homography(src, dst)
    design = np.column_stack([src.astype(np.float64), np.ones(len(src))])
    solution, *_ = np.linalg.lstsq(design, dst.astype(np.float64), rcond=None)
    m = np.asarray(solution.T, np.float64)
    return m if bool(np.all(np.isfinite(m))) else None


def least_squares_homography(src: FloatArray, dst: FloatArray) -> npt.NDArray[np.float64] | None:
    """Return OpenCV's least-squares homography of these correspondences (None: none)."""
    found, _ = cv2.findHomography(src, dst, 0)
    if found is None or not np.all(np.isfinite(found)):
        return None
    return np.asarray(found, np.float64)


def planar_flow_at(
    matrix: npt.NDArray[np.float64], x_px: FloatArray, y_px: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Evaluate the planar flow of a 3x3 motion at points (arrays that broadcast together).

    Pixel grids can be passed as a (1, W) row of x and an (H, 1) column of y; the result
    then has the full (H, W) shape. Computed in float32, in place where possible.
    """
    (a, b, c), (d, e, f), (g, k, m) = np.asarray(matrix, np.float32).tolist()
    den: FloatArray | np.float32 = (
        np.float32(m) if g == 0.0 and k == 0.0 else linear_sum(g, x_px, k, y_px, m)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = linear_sum(a, x_px, b, y_px, c)
        ux /= den
        ux -= x_px
        uy = linear_sum(d, x_px, e, y_px, f)
        uy /= den
        uy -= y_px
    return ux, uy


def dominant_plane(
    flow: FloatArray,
    planar_x: FloatArray,
    planar_y: FloatArray,
    *,
    tolerance_px: float,
    tolerance_rel: float,
    clean_px: int,
) -> ImageU8:
    """Return d: 255 where |u - û| < tolerance_px + tolerance_rel * |û|, 0 elsewhere."""
    # In place, in float32: the same operations as the formula, without the temporaries.
    residual2 = flow[..., 0] - planar_x
    dy = flow[..., 1] - planar_y
    residual2 *= residual2
    dy *= dy
    residual2 += dy
    if tolerance_rel > 0.0:
        tol = planar_x * planar_x
        tol += planar_y * planar_y
        np.sqrt(tol, out=tol)
        tol *= tolerance_rel
        tol += tolerance_px
        tol *= tol
        inside = residual2 < tol
    else:
        inside = residual2 < tolerance_px * tolerance_px
    mask = inside.view(np.uint8) * np.uint8(PLANE)
    if clean_px > 0:
        mask = clean_mask(mask, clean_px)
    return np.asarray(mask, dtype=np.uint8)


def clean_mask(mask: ImageU8, clean_px: int) -> ImageU8:
    """Return the mask after a morphological opening then closing with a disc of clean_px."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * clean_px + 1, 2 * clean_px + 1))
    opened = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    return np.asarray(cv2.morphologyEx(opened, cv2.MORPH_CLOSE, kernel), np.uint8)
