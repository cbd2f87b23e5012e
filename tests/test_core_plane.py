"""The robust planar fit and the tolerance test on synthetic flow with known motion."""

from __future__ import annotations

import numpy as np
import pytest

from tests.synthetic import homography_flow
from vpcli.config import PlaneParams
from vpcli.core.plane import (
    dominant_plane,
    fit_planar_motion,
    planar_flow_at,
    sample_correspondences,
)

H, W = 120, 160
AFFINE = np.array([[1.02, 0.01, -1.5], [-0.005, 1.03, 2.0], [0.0, 0.0, 1.0]])
HOMOGRAPHY = np.array([[1.0, 0.02, -1.0], [0.0, 1.05, 1.5], [0.0, 4e-4, 1.0]])


def _with_outliers(flow: np.ndarray, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Replace a block and random pixels of the flow by outliers; return flow and truth mask."""
    rng = np.random.default_rng(seed)
    out = flow.copy()
    truth = np.full((H, W), 255, np.uint8)
    out[20:70, 10:60] = rng.uniform(-6, 6, size=(50, 50, 2))
    truth[20:70, 10:60] = 0
    return out, truth


@pytest.mark.parametrize(("model", "motion"), [("affine", AFFINE), ("homography", HOMOGRAPHY)])
def test_fit_recovers_motion_and_mask_separates_outliers(model: str, motion: np.ndarray) -> None:
    flow, truth = _with_outliers(homography_flow(motion, H, W))
    params = PlaneParams(model=model, clean_px=0)  # type: ignore[arg-type]
    src, dst = sample_correspondences(flow, step_px=4)
    fit = fit_planar_motion(src, dst, params, threshold_px=0.5)
    assert fit is not None
    np.testing.assert_allclose(fit.matrix / fit.matrix[2, 2], motion, atol=2e-3)
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    ux, uy = planar_flow_at(fit.matrix, xs, ys)
    np.testing.assert_allclose(np.stack([ux, uy], -1), homography_flow(motion, H, W), atol=1e-3)
    d = dominant_plane(flow, ux, uy, tolerance_px=0.5, tolerance_rel=0.0, clean_px=0)
    assert set(np.unique(d)) <= {0, 255}
    agreement = (d == truth).mean()
    assert agreement > 0.995
    assert (d[truth == 255] == 255).all()


def test_affine_model_cannot_fit_strong_perspective_exactly() -> None:
    flow = homography_flow(np.array([[1, 0, 0], [0, 1.1, 0], [0, 3e-3, 1.0]]), H, W)
    src, dst = sample_correspondences(flow, step_px=4)
    affine = fit_planar_motion(src, dst, PlaneParams(model="affine"), threshold_px=0.25)
    homog = fit_planar_motion(src, dst, PlaneParams(model="homography"), threshold_px=0.25)
    assert affine is not None and homog is not None
    assert homog.inlier_fraction > 0.99
    assert affine.inlier_fraction < homog.inlier_fraction


def test_relative_tolerance_grows_with_flow_magnitude() -> None:
    flow = homography_flow(np.array([[1, 0, 10.0], [0, 1, 0], [0, 0, 1.0]]), H, W)
    noisy = flow + 0.8
    ux, uy = flow[..., 0], flow[..., 1]
    strict = dominant_plane(noisy, ux, uy, tolerance_px=0.5, tolerance_rel=0.0, clean_px=0)
    relative = dominant_plane(noisy, ux, uy, tolerance_px=0.5, tolerance_rel=0.1, clean_px=0)
    assert strict.max() == 0
    assert relative.min() == 255


@pytest.mark.parametrize("tolerance_rel", [0.0, 0.1])
def test_nan_flow_is_obstacle_and_too_few_points_give_no_fit(tolerance_rel: float) -> None:
    """Pixels without a flow measurement are never plane, even where the plane is still."""
    still = np.zeros((H, W), np.float32)  # the planar motion is zero everywhere
    flow = np.zeros((H, W, 2), np.float32)  # ... and so is the flow, except:
    flow[10:40, 20:60] = np.nan
    flow[50:60, 0:30, 0] = np.nan  # one component missing
    flow[70:80, 100:150] = np.inf
    plane = dominant_plane(
        flow, still, still, tolerance_px=0.5, tolerance_rel=tolerance_rel, clean_px=0
    )
    measured = np.isfinite(flow).all(axis=2)
    assert (plane[~measured] == 0).all()
    assert (plane[measured] == 255).all()
    # the fit samples only measured pixels; with none, there is no fit
    src, dst = sample_correspondences(flow, step_px=8)
    grid = measured[4::8, 4::8]
    assert len(src) == int(grid.sum()) and np.isfinite(dst).all()
    nothing = np.full((H, W, 2), np.nan, np.float32)
    src, dst = sample_correspondences(nothing, step_px=8)
    assert len(src) == 0
    assert fit_planar_motion(src, dst, PlaneParams(), threshold_px=1.0) is None


def test_magsac_is_seeded_and_reproducible() -> None:
    flow, _ = _with_outliers(homography_flow(HOMOGRAPHY, H, W))
    src, dst = sample_correspondences(flow, step_px=4)
    params = PlaneParams(robust_method="magsac", seed=7)
    a = fit_planar_motion(src, dst, params, threshold_px=0.5)
    b = fit_planar_motion(src, dst, params, threshold_px=0.5)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.matrix, b.matrix)
    np.testing.assert_allclose(a.matrix / a.matrix[2, 2], HOMOGRAPHY, atol=1e-3)
