"""The whole per-frame step on synthetic image pairs: signs, invariants, restarts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.synthetic import forward_pair, texture
from vpcli.config import ControlParams, PipelineParams
from vpcli.core import Pipeline, Status
from vpcli.core.control import ForceReference, force_angle_rad, governed, motion_command
from vpcli.core.potential import gradient_field

FULL = PipelineParams().with_overrides({"frames.scale": 1.0})
LEFT = (slice(30, 210), slice(0, 90))
RIGHT = (slice(30, 210), slice(230, 320))


def run_pair(a: np.ndarray, b: np.ndarray, params: PipelineParams = FULL, **kw: object):
    pipeline = Pipeline(params, layers=True)
    assert pipeline.step(a, frame_index=0, timestamp_ns=0) is None
    result = pipeline.step(b, frame_index=1, timestamp_ns=33_000_000, **kw)  # type: ignore[arg-type]
    assert result is not None
    return result


@pytest.mark.parametrize("flow_method", ["dis", "farneback", "lk"])
def test_obstacle_on_the_left_turns_right_and_on_the_right_turns_left(flow_method: str) -> None:
    params = FULL.with_overrides({"flow.method": flow_method})
    left = run_pair(*forward_pair(obstacle=LEFT), params)
    right = run_pair(*forward_pair(obstacle=RIGHT), params)
    assert left.status is Status.OK and right.status is Status.OK
    assert left.command.rotation_rad < 0 < right.command.rotation_rad
    assert left.command.theta_rad < 0 < right.command.theta_rad
    assert left.command.translation_m > 0 and right.command.translation_m > 0


def test_free_floor_drives_straight_ahead() -> None:
    result = run_pair(*forward_pair())
    assert result.status is Status.OK
    assert result.plane_fraction > 0.95
    assert abs(result.command.theta_rad) < 0.05
    assert result.command.translation_m == pytest.approx(0.05, rel=0.01)


def test_dominant_plane_matches_the_obstacle_region() -> None:
    result = run_pair(*forward_pair(obstacle=LEFT))
    assert result.layers is not None
    d = result.layers.dominant_plane
    truth = np.full(d.shape, 255, np.uint8)
    truth[LEFT] = 0
    assert (d == truth).mean() > 0.95
    assert result.plane_fraction == pytest.approx((truth > 0).mean(), abs=0.05)


def test_no_motion_gives_a_stop_not_nan() -> None:
    still = texture(240, 320, seed=5)
    result = run_pair(still, still.copy())
    assert result.status is Status.NO_MOTION
    c = result.command
    assert (c.translation_m, c.rotation_rad) == (0.0, 0.0)
    assert all(math.isfinite(v) for v in (c.force_x, c.force_y, c.theta_rad))


def test_textureless_frames_give_a_status_not_nan() -> None:
    black = np.zeros((240, 320), np.uint8)
    result = run_pair(black, black.copy())
    assert result.status in (Status.NO_MOTION, Status.NO_PLANE)
    assert result.command.translation_m == 0.0
    assert math.isfinite(result.plane_fraction)


def test_plane_below_the_minimum_fraction_is_reported() -> None:
    a, b = forward_pair(obstacle=LEFT)
    result = run_pair(a, b, FULL.with_overrides({"plane.min_fraction": 0.9}))
    assert result.status is Status.NO_PLANE
    assert result.command.translation_m == 0.0
    assert 0.7 < result.plane_fraction < 0.9


def test_a_static_majority_is_the_dominant_plane() -> None:
    # The largest planar motion wins: here a static textured region covers most of the image.
    a, b = forward_pair(obstacle=(slice(0, 240), slice(0, 220)))
    result = run_pair(a, b)
    assert result.status is Status.NO_MOTION
    assert result.command.translation_m == 0.0


def test_plane_hook_changes_the_plane_used_by_the_potential() -> None:
    a, b = forward_pair()

    def wall_on_left(plane: np.ndarray) -> np.ndarray:
        out = plane.copy()
        out[:, :100] = 0
        return out

    hooked = run_pair(a, b, plane_hook=wall_on_left)
    assert hooked.command.rotation_rad < 0


def test_size_change_restarts_the_pair() -> None:
    pipeline = Pipeline(FULL)
    a, b = forward_pair()
    assert pipeline.step(a, frame_index=0, timestamp_ns=0) is None
    assert pipeline.step(b[:200, :300], frame_index=1, timestamp_ns=1) is None
    assert pipeline.step(a[:200, :300], frame_index=2, timestamp_ns=2) is not None


def test_colour_input_equals_gray_input() -> None:
    a, b = forward_pair(obstacle=LEFT)
    gray = run_pair(a, b)
    colour = run_pair(np.dstack([a, a, a]), np.dstack([b, b, b]))
    assert gray.command == colour.command


def test_same_input_gives_identical_results() -> None:
    a, b = forward_pair(obstacle=RIGHT)
    assert run_pair(a, b).command == run_pair(a, b).command


def test_scale_and_roi_are_applied() -> None:
    a, b = forward_pair(obstacle=LEFT)
    params = PipelineParams().with_overrides(
        {"frames.scale": 0.5, "frames.roi_px": (0, 40, 320, 200), "frames.min_width_px": 160}
    )
    result = run_pair(a, b, params)
    assert result.layers is not None
    assert result.layers.dominant_plane.shape == (100, 160)
    assert result.command.rotation_rad < 0


def test_angle_convention() -> None:
    assert force_angle_rad(0.0, -1.0) == 0.0  # straight up the image: straight ahead
    assert force_angle_rad(-1.0, 0.0) == pytest.approx(math.pi / 2)  # left: left turn
    assert force_angle_rad(1.0, 0.0) == pytest.approx(-math.pi / 2)
    cmd = motion_command(-1.0, -1.0, ControlParams(max_translation_m=1.0, max_rotation_rad=1.0))
    assert cmd.translation_m == pytest.approx(math.cos(math.pi / 4))
    assert cmd.rotation_rad == pytest.approx(math.sin(math.pi / 4))


def force_at(theta_rad: float, size: float = 1.0) -> tuple[float, float]:
    """Return the force of angle theta (CCW from straight ahead, image up) and that size."""
    return -size * math.sin(theta_rad), -size * math.cos(theta_rad)


UNIT = ControlParams(max_translation_m=1.0, max_rotation_rad=1.0)


@pytest.mark.parametrize(
    ("theta_deg", "turn"),
    [(70.0, 1.0), (-70.0, -1.0), (120.0, 1.0), (-150.0, -1.0), (180.0, 1.0)],
)
def test_a_force_far_to_the_side_or_behind_turns_on_the_spot(theta_deg: float, turn: float) -> None:
    # beyond spot_turn_deg (60) the robot does not drive an arc: T = 0, R = Rm towards the
    # force (the sign of θ); the paper's R = Rm sin θ
    # would be almost 0 there and leave the robot standing
    cmd = motion_command(*force_at(math.radians(theta_deg)), UNIT)
    assert cmd.theta_rad == pytest.approx(math.radians(theta_deg))
    assert cmd.translation_m == 0.0
    assert cmd.rotation_rad == turn


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, -59.0])
def test_within_the_spot_turn_angle_the_law_is_the_papers(theta_deg: float) -> None:
    cmd = motion_command(*force_at(math.radians(theta_deg)), UNIT)
    assert cmd.translation_m == pytest.approx(math.cos(math.radians(theta_deg)))
    assert cmd.rotation_rad == pytest.approx(math.sin(math.radians(theta_deg)))


def test_paper_toml_gives_the_papers_control_law() -> None:
    from pathlib import Path

    from vpcli.config import load_params

    paper = load_params(Path(__file__).resolve().parents[1] / "docs" / "paper.toml").control
    assert paper.force_speed_gain == 0.0
    control = ControlParams(
        max_translation_m=1.0, max_rotation_rad=1.0, spot_turn_deg=paper.spot_turn_deg
    )
    for theta in (0.5, 1.2, 2.0, 3.0, -2.5):
        cmd = motion_command(*force_at(theta), control)
        assert cmd.translation_m == pytest.approx(math.cos(theta))  # backwards beyond 90 deg
        assert cmd.rotation_rad == pytest.approx(math.sin(theta))


def test_the_force_reference_counts_full_steps_only() -> None:
    cmd = motion_command(*force_at(0.0, 4.0), UNIT)
    ref = ForceReference()
    assert ref.update(cmd, 0.5, 1.0) == ref  # after half a step: not a reference
    ref = ref.update(cmd, 1.0, 1.0)
    assert ref.size == pytest.approx(4.0)
    ref = ref.update(motion_command(*force_at(0.3, 2.0), UNIT), 0.95, 1.0)
    assert ref.size == pytest.approx(0.9 * 4.0 + 0.1 * 2.0)  # a running mean


@pytest.mark.parametrize(("size", "scale"), [(1.0, 0.5), (2.0, 1.0), (8.0, 1.0), (0.2, 0.1)])
def test_a_small_force_drives_slowly(size: float, scale: float) -> None:
    # T scaled by min(1, gain |force| / reference); R and θ as the law gives them
    control = ControlParams(max_translation_m=1.0, max_rotation_rad=1.0, force_speed_gain=2.0)
    cmd = motion_command(*force_at(0.4, size), control)
    out = governed(cmd, ForceReference(4.0), control)
    assert out.translation_m == pytest.approx(math.cos(0.4) * scale)
    assert (out.rotation_rad, out.theta_rad) == (cmd.rotation_rad, cmd.theta_rad)
    assert governed(cmd, ForceReference(4.0), UNIT) == cmd  # gain 0: the paper's
    assert governed(cmd, ForceReference(), control) == cmd  # no reference yet


def test_gradient_points_from_obstacle_to_floor() -> None:
    plane = np.full((120, 160), 255, np.uint8)
    plane[:, :40] = 0
    g = gradient_field(plane, sigma_px=6.0)
    gx, gy = g.mean()
    assert gx > 0
    assert abs(gy) < 1e-3
    flat = gradient_field(np.full((120, 160), 255, np.uint8), sigma_px=6.0)
    assert flat.mean() == (0.0, 0.0)


def test_a_plane_pixel_without_a_finite_planar_flow_adds_nothing_to_the_attraction() -> None:
    from vpcli.core.potential import mean_planar_flow_on_plane

    plane = np.full((4, 5), 255, np.uint8)
    ux = np.ones((4, 5), np.float32)
    uy = np.full((4, 5), 2.0, np.float32)
    assert mean_planar_flow_on_plane(plane, ux, uy) == (1.0, 2.0)
    ux[1, 2], uy[3, 0] = np.inf, np.nan  # on the ground's vanishing line
    mx, my = mean_planar_flow_on_plane(plane, ux, uy)
    assert (mx, my) == pytest.approx((18 / 20, 36 / 20), rel=1e-6)


def test_a_flow_with_both_infinities_is_made_safe_without_a_warning() -> None:
    import warnings

    from vpcli.core.pipeline import _inf_where_not_finite

    flow = np.zeros((3, 4, 2), np.float32)
    flow[0, 1, 0], flow[2, 3, 1] = np.inf, -np.inf  # their sum is NaN
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        safe = _inf_where_not_finite(flow)
    bad = np.zeros((3, 4), bool)
    bad[0, 1] = bad[2, 3] = True
    assert np.all(np.isposinf(safe[bad])) and np.all(safe[~bad] == 0.0)
