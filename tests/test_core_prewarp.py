"""The flow of a frame pair after warping b by the predicted ground motion (core/flow.py)."""

from __future__ import annotations

import cv2
import numpy as np

from vpcli.config import FlowParams
from vpcli.core.flow import GroundPrediction, make_flow
from vpcli.core.plane import planar_flow_at

H, W = 180, 240


def _texture(seed: int = 0) -> np.ndarray:
    """Return a smooth random texture (uint8), rich at several scales."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(H, W)).astype(np.float32)
    img = sum(cv2.GaussianBlur(noise, (0, 0), s) * s for s in (1.0, 3.0, 8.0))
    img = (img - img.min()) / (img.max() - img.min()) * 255
    return np.asarray(img, np.uint8)


def _motion(dx: float, zoom: float) -> np.ndarray:
    """Return a homography: a zoom about the image centre and a shift of dx pixels."""
    c = np.array([[1, 0, W / 2], [0, 1, H / 2], [0, 0, 1]], float)
    z = np.diag([zoom, zoom, 1.0])
    t = np.array([[1, 0, dx], [0, 1, 0], [0, 0, 1]], float)
    return t @ c @ z @ np.linalg.inv(c)


def _full(matrix: np.ndarray) -> GroundPrediction:
    """Return the prediction that applies the motion at every pixel."""
    return GroundPrediction(matrix, 0.0, 0.0)


def test_composing_a_zero_residual_gives_the_predicted_motion() -> None:
    m = _motion(7.5, 1.04)
    flow = _full(m).compose(np.zeros((H, W, 2), np.float32))
    xs = np.arange(W, dtype=np.float32)[None, :]
    ys = np.arange(H, dtype=np.float32)[:, None]
    ux, uy = planar_flow_at(m, xs, ys)
    assert np.allclose(flow[..., 0], ux, atol=1e-3)
    assert np.allclose(flow[..., 1], uy, atol=1e-3)


def test_warp_by_samples_the_image_at_the_mapped_points() -> None:
    b = _texture()
    m = _motion(10.0, 1.0)
    warped = _full(m).warp(b)
    assert np.array_equal(warped[:, : W - 12], b[:, 10 : W - 2])


def test_small_predicted_motions_are_left_alone_and_large_ones_applied() -> None:
    m = _motion(0.0, 1.05)  # a zoom: the motion grows from 0 at the centre outwards
    pred = GroundPrediction(m, 2.0, 4.0)
    flow = pred.compose(np.zeros((H, W, 2), np.float32))
    xs = np.arange(W, dtype=np.float32)[None, :]
    ys = np.arange(H, dtype=np.float32)[:, None]
    ux, uy = planar_flow_at(m, xs, ys)
    full = np.hypot(ux, uy)
    got = np.hypot(flow[..., 0], flow[..., 1])
    assert np.all(got[full <= 2.0] < 1e-4)
    large = full >= 4.0
    assert large.any() and np.allclose(got[large], full[large], atol=1e-3)
    between = (full > 2.2) & (full < 3.8)
    assert np.all((got[between] > 0) & (got[between] < full[between]))


def test_prewarped_flow_recovers_a_large_motion_the_plain_flow_misses() -> None:
    b = _texture(3)
    truth = _motion(45.0, 1.08)
    a = _full(truth).warp(b)  # a(x) = b(truth x): the flow from a to b is truth's
    dis = make_flow(FlowParams())
    xs = np.arange(W, dtype=np.float32)[None, :]
    ys = np.arange(H, dtype=np.float32)[:, None]
    ux, uy = planar_flow_at(truth, xs, ys)
    inner = (slice(40, H - 40), slice(60, W - 60))

    def error(flow: np.ndarray) -> float:
        e = np.hypot(flow[..., 0] - ux, flow[..., 1] - uy)[inner]
        return float(np.median(e))

    plain = dis(a, b)
    predicted = _motion(41.0, 1.06)  # a prediction a few pixels off
    guess = _full(predicted)
    composed = guess.compose(dis(a, guess.warp(b)))
    assert error(composed) < 0.3
    assert error(composed) < 0.5 * error(plain)


def test_composing_on_the_sampling_grid_gives_the_whole_flow_there() -> None:
    from vpcli.core.plane import grid_flow, grid_points

    rng = np.random.default_rng(4)
    residual = rng.normal(0.0, 2.0, (H, W, 2)).astype(np.float32)
    predicted = GroundPrediction(_motion(3.0, 1.04), 0.5, 2.0)
    whole = predicted.compose(residual)
    for step in (4, 7):
        on_grid = predicted.compose(
            grid_flow(residual, step_px=step), *grid_points((H, W), step_px=step)
        )
        assert np.array_equal(on_grid, grid_flow(whole, step_px=step))
    assert not np.array_equal(whole, residual)  # the prediction moved the flow


def _reference_weight(dx: np.ndarray, dy: np.ndarray, start: float, full: float) -> np.ndarray:
    """The share of the motion applied, from the formula: the length of every point."""
    weight = np.sqrt(dx * dx + dy * dy)
    weight -= np.float32(start)
    weight *= np.float32(1.0 / (full - start))
    np.clip(weight, 0.0, 1.0, out=weight)
    return weight


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Return whether two float32 arrays hold the same bits (NaN and signed zeros included)."""
    return a.shape == b.shape and np.array_equal(a.view(np.uint32), b.view(np.uint32))


def test_the_share_of_the_motion_rises_with_its_length_from_start_to_full() -> None:
    """0 up to start, 1 from full, linear in the length between; inf gives 1, NaN NaN."""
    rng = np.random.default_rng(3)
    for start, full in [(1.0, 3.0), (0.5, 1.5), (0.0, 2.0), (2.0, 6.0)]:
        n = 20_000
        angle = rng.uniform(0, 2 * np.pi, n)
        size = np.sort(rng.uniform(0, 2 * full, n)).astype(np.float32)
        dx = (size * np.cos(angle)).astype(np.float32)
        dy = (size * np.sin(angle)).astype(np.float32)
        got = GroundPrediction(np.eye(3), start, full)._weight(dx, dy)
        true = np.clip((np.hypot(dx, dy).astype(np.float64) - start) / (full - start), 0, 1)
        assert np.abs(got - true).max() < 1e-5, (start, full)
        assert np.all(got[size < start * (1 - 1e-5)] == 0.0)
        assert np.all(got[size > full * (1 + 1e-5)] == 1.0)
        on_ramp = (got > 0) & (got < 1)
        assert np.count_nonzero(on_ramp) > n / 4  # the ramp itself was tested
    odd = GroundPrediction(np.eye(3), 1.0, 3.0)._weight(
        np.float32([np.inf, -np.inf, 3e38, np.nan, 0.0]), np.float32([1.0, 0.0, 3e38, 1.0, -0.0])
    )
    assert np.array_equal(odd[:3], np.float32([1.0, 1.0, 1.0]))
    assert np.isnan(odd[3]) and odd[4] == 0.0
    step = GroundPrediction(np.eye(3), 2.0, 2.0)._weight(
        np.float32([1.9, 2.0, 2.1]), np.float32([0.0, 0.0, 0.0])
    )
    assert np.array_equal(step, np.float32([0.0, 0.0, 1.0]))  # a step beyond start


def test_the_mapped_points_of_a_whole_frame_are_unchanged() -> None:
    """The map of every pixel, by a motion whose vanishing line crosses the frame."""
    m = _motion(6.0, 1.03)
    m[2] = [0.0, -0.005, 0.45]  # the vanishing line: row 90, across the frame
    xs = np.arange(W, dtype=np.float32)[None, :]
    ys = np.arange(H, dtype=np.float32)[:, None]
    pred = GroundPrediction(m, 1.0, 3.0)
    got_x, got_y = pred(xs, ys)
    mm = [[np.float32(v) for v in row] for row in m]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = np.float32(1.0) / (mm[2][0] * xs + mm[2][1] * ys + mm[2][2])
        dx = (mm[0][0] * xs + mm[0][1] * ys + mm[0][2]) * inv - xs
        dy = (mm[1][0] * xs + mm[1][1] * ys + mm[1][2]) * inv - ys
        weight = _reference_weight(dx, dy, 1.0, 3.0)
        want_x, want_y = dx * weight + xs, dy * weight + ys
    assert _same_bits(got_x, want_x) and _same_bits(got_y, want_y)
    with np.errstate(invalid="ignore"):
        assert not np.all(np.abs(got_y) < 1e4)  # points at and beyond the line too
