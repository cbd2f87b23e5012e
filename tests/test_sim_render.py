"""The renderer: ground-truth masks against geometry, flow of a forward step vs. the homography."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vpcli.sim.maps import CameraParams, EnvMap, Pose
from vpcli.sim.render import (
    Renderer,
    floor_homography,
    floor_row_px,
    horizon_row_px,
    wall_top_row_px,
)


def open_map(size_m: float = 100.0, mpp: float = 0.5, **camera: float) -> EnvMap:
    """Return an empty square map (only its border is an obstacle), robot in the middle."""
    n = round(size_m / mpp)
    return EnvMap(
        name="open",
        occupied=np.zeros((n, n), bool),
        metres_per_pixel=mpp,
        start=Pose(size_m / 2, size_m / 2, 0.0),
        camera=CameraParams(**camera),  # type: ignore[arg-type]
    )


def wall_map(distance_m: float, height_m: float = 1.0, **camera: float) -> EnvMap:
    """Return a map with a wall across the robot's way ``distance_m`` ahead of the start."""
    mpp = 0.05
    occ = np.zeros((200, 200), bool)
    occ[:, 100:] = True  # everything from x = 5 m on
    return EnvMap(
        name="wall",
        occupied=occ,
        metres_per_pixel=mpp,
        start=Pose(5.0 - distance_m, 5.0, 0.0),
        camera=CameraParams(**camera),  # type: ignore[arg-type]
        obstacle_height_m=height_m,
    )


def test_empty_floor_is_floor_up_to_the_horizon() -> None:
    env = open_map(pitch_deg=8.0, focal_px=300.0)
    frame = Renderer(env).render(env.start)
    horizon = horizon_row_px(env.camera)
    assert 40 < horizon < 100
    rows = np.arange(env.camera.height_px)
    # the border wall 50 m away sits within a few pixels of the horizon
    margin = 5
    below = rows > horizon + margin
    above = rows < horizon - margin
    assert (frame.floor_mask[below] == 255).all()
    assert (frame.floor_mask[above] == 0).all()
    # and the mask edge in the middle column is at the horizon
    edge = int(np.argmax(frame.floor_mask[:, 160] == 255))
    assert abs(edge - horizon) <= margin


def test_camera_looking_down_sees_only_floor() -> None:
    env = open_map(pitch_deg=40.0)
    frame = Renderer(env).render(env.start)
    assert horizon_row_px(env.camera) < 0
    assert (frame.floor_mask == 255).all()
    assert frame.image.std() > 20  # textured


@pytest.mark.parametrize("distance_m", [0.8, 1.2, 2.0])
def test_wall_ahead_occupies_the_expected_rows(distance_m: float) -> None:
    env = wall_map(distance_m, height_m=0.45, pitch_deg=15.0)
    cam = env.camera
    frame = Renderer(env).render(env.start)
    base = floor_row_px(cam, distance_m)
    top = wall_top_row_px(cam, distance_m, 0.45)
    assert 0 < top < base < cam.height_px - 1
    col = frame.floor_mask[:, cam.width_px // 2]
    rows = np.arange(cam.height_px)
    assert (col[rows > base + 1.5] == 255).all()
    assert (col[rows < base - 1.5] == 0).all()
    # the wall (dark texture, mean 85) lies between its top and base rows, the sky (mean
    # 200) above its top
    centre = frame.image[:, cam.width_px // 2 - 20 : cam.width_px // 2 + 20].astype(float)
    wall_rows = (rows > top + 2) & (rows < base - 2)
    sky_rows = rows < top - 2
    assert centre[wall_rows].mean() < 130
    assert centre[sky_rows].mean() > 160


def test_wall_fills_the_view_when_close() -> None:
    env = wall_map(0.3)
    frame = Renderer(env).render(env.start)
    base = floor_row_px(env.camera, 0.3)
    assert base > env.camera.height_px - 1  # base row below the image: no floor seen
    assert (frame.floor_mask == 0).all()


def test_render_is_deterministic() -> None:
    env = wall_map(1.0)
    a = Renderer(env).render(Pose(4.0, 5.1, 0.3))
    b = Renderer(env).render(Pose(4.0, 5.1, 0.3))
    assert np.array_equal(a.image, b.image)
    assert np.array_equal(a.floor_mask, b.floor_mask)


def test_forward_step_flow_fits_the_floor_homography() -> None:
    env = open_map(size_m=40.0, mpp=0.1)
    cam = env.camera
    renderer = Renderer(env)
    step_m = 0.04
    s = env.start
    f0 = renderer.render(s)
    f1 = renderer.render(Pose(s.x_m + step_m, s.y_m, s.heading_rad))
    flow = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(
        f0.image, f1.image, None
    )
    # analytic image motion of the floor: robot-frame floor points move back by step_m
    hf = floor_homography(cam)
    shift = np.array([[1.0, 0.0, -step_m], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    h_true = hf @ shift @ np.linalg.inv(hf)
    ys, xs = np.mgrid[20 : cam.height_px - 40 : 8, 16 : cam.width_px - 16 : 8]
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    ones = np.ones((len(pts), 1))
    proj = (h_true @ np.hstack([pts, ones]).T).T
    expected = proj[:, :2] / proj[:, 2:] - pts
    measured = flow[ys.ravel(), xs.ravel()].astype(np.float64)
    err = np.linalg.norm(measured - expected, axis=1)
    assert np.median(np.linalg.norm(expected, axis=1)) > 1.0  # a few pixels of motion
    assert np.median(err) < 0.25
    # and a homography fitted to the measured flow predicts it to sub-pixel accuracy
    h_fit, inliers = cv2.findHomography(pts, pts + measured, cv2.RANSAC, 0.5)
    assert inliers.mean() > 0.9
    fit = (h_fit @ np.hstack([pts, ones]).T).T
    residual = np.linalg.norm(fit[:, :2] / fit[:, 2:] - (pts + measured), axis=1)
    assert np.median(residual) < 0.2


def test_floor_homography_maps_floor_points_to_their_rows() -> None:
    cam = CameraParams()
    hf = floor_homography(cam)
    for d in (0.5, 1.0, 2.0):
        p = hf @ np.array([d, 0.0, 1.0])
        assert p[1] / p[2] == pytest.approx(floor_row_px(cam, d), abs=1e-6)
        assert p[0] / p[2] == pytest.approx((cam.width_px - 1) / 2)
    # a point to the left appears left of the centre
    p = hf @ np.array([1.0, 0.3, 1.0])
    assert p[0] / p[2] < (cam.width_px - 1) / 2
    assert math.isfinite(horizon_row_px(cam))
