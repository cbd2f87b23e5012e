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


def _noisy_with_outliers(n: int, outlier_share: float, seed: int) -> tuple[np.ndarray, ...]:
    """Correspondences of HOMOGRAPHY with 0.3 px noise, a share moved at random; truth mask."""
    rng = np.random.default_rng(seed)
    src = rng.uniform([0, 0], [W, H], (n, 2)).astype(np.float32)
    ones = np.column_stack([src, np.ones(n)])
    mapped = ones @ HOMOGRAPHY.T
    dst = (mapped[:, :2] / mapped[:, 2:]).astype(np.float32)
    dst += rng.normal(0, 0.3, dst.shape).astype(np.float32)
    wrong = rng.random(n) < outlier_share
    dst[wrong] += rng.uniform(3, 8, (int(wrong.sum()), 2)).astype(np.float32)
    return src, dst, ~wrong


def _residuals(matrix: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    ones = np.column_stack([src, np.ones(len(src))]).astype(np.float64)
    mapped = ones @ matrix.T
    return np.hypot(*(mapped[:, :2] / mapped[:, 2:] - dst).T)


@pytest.mark.parametrize("share", [0.3, 0.6])
def test_usac_finds_the_motion_among_outliers_and_polishes_it_on_its_inliers(
    share: float,
) -> None:
    import cv2

    src, dst, inlier = _noisy_with_outliers(400, share, seed=5)
    params = PlaneParams(robust_method="usac")
    fit = fit_planar_motion(src, dst, params, threshold_px=1.0)
    assert fit is not None
    # as many inliers as the truth holds (within the noise's tail), and no more
    assert fit.inlier_fraction == pytest.approx(inlier.mean(), abs=0.03)
    res = _residuals(fit.matrix, src, dst)
    # the least-squares fit of the inliers, not the best minimal sample's motion: on 0.3 px
    # noise the median residual of the true inliers is near the noise's own (0.35 px)
    assert float(np.median(res[inlier])) < 0.45
    raw_params = cv2.UsacParams()
    raw_params.threshold, raw_params.confidence = 1.0, params.ransac_confidence
    raw_params.maxIterations, raw_params.randomGeneratorState = params.ransac_iterations, 0
    raw_params.sampler, raw_params.score = cv2.SAMPLING_UNIFORM, cv2.SCORE_METHOD_RANSAC
    raw_params.loMethod, raw_params.final_polisher = cv2.LOCAL_OPTIM_NULL, cv2.NONE_POLISHER
    raw, mask = cv2.findHomography(src, dst, raw_params)
    keep = mask.ravel() > 0
    polished, _ = cv2.findHomography(src[keep], dst[keep], 0)
    np.testing.assert_allclose(fit.matrix, polished, rtol=1e-9, atol=1e-12)
    assert not np.allclose(fit.matrix, raw, rtol=1e-6, atol=1e-9)


def test_usac_fits_the_affine_model_by_least_squares_on_its_inliers() -> None:
    flow, _ = _with_outliers(homography_flow(AFFINE, H, W))
    src, dst = sample_correspondences(flow, step_px=4)
    params = PlaneParams(model="affine", robust_method="usac")
    fit = fit_planar_motion(src, dst, params, threshold_px=0.5)
    assert fit is not None
    np.testing.assert_allclose(fit.matrix, AFFINE, atol=1e-4)


def test_usac_and_the_classic_ransac_find_the_same_plane() -> None:
    src, dst, inlier = _noisy_with_outliers(300, 0.5, seed=9)
    found = {
        method: fit_planar_motion(
            src,
            dst,
            PlaneParams(robust_method=method),
            threshold_px=1.0,  # type: ignore[arg-type]
        )
        for method in ("usac", "ransac")
    }
    usac, classic = found["usac"], found["ransac"]
    assert usac is not None and classic is not None
    # the same plane within the noise (0.3 px): the two motions agree to a fifth of a pixel
    gap = _residuals(usac.matrix, src, _apply_all(classic.matrix, src))
    assert float(gap[inlier].max()) < 0.2
    assert usac.inlier_fraction >= classic.inlier_fraction - 0.01


def _apply_all(matrix: np.ndarray, src: np.ndarray) -> np.ndarray:
    ones = np.column_stack([src, np.ones(len(src))]).astype(np.float64)
    mapped = ones @ matrix.T
    return (mapped[:, :2] / mapped[:, 2:]).astype(np.float32)
