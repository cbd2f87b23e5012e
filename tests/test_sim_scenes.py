"""The renderer's scene features against exact geometry: distortion, movers, sky, gloss, walls."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vpcli.errors import UsageError
from vpcli.sim.appearance import Appearance, LaneMark, Light
from vpcli.sim.maps import CameraParams, EnvMap, MovingBox, Pose, map_from_mapping
from vpcli.sim.render import (
    Renderer,
    distort_normalised,
    floor_row_px,
    horizon_row_px,
    undistort_normalised,
    wall_top_row_px,
)
from vpcli.sim.textures import SKY_TEXTURE, TextureSpec

PLAIN = TextureSpec(100.0, 0.0, (4.0,), (1.0,))
"""A textureless surface, gray 100."""


def open_env(
    camera: CameraParams,
    appearance: Appearance | None = None,
    *,
    size_m: float = 40.0,
    mpp: float = 0.5,
    open_border: bool = True,
    occupied: np.ndarray | None = None,
) -> EnvMap:
    """Return a square map, robot in the middle heading +x; no border wall when open."""
    n = round(size_m / mpp)
    return EnvMap(
        name="open",
        occupied=np.zeros((n, n), bool) if occupied is None else occupied,
        metres_per_pixel=mpp,
        start=Pose(size_m / 2, size_m / 2, 0.0),
        camera=camera,
        appearance=appearance or Appearance(),
        open_border=open_border,
    )


def project(cam: CameraParams, ahead_m: float, left_m: float, up_m: float) -> tuple[float, float]:
    """Return the distorted pixel of a point given in the camera's ground frame."""
    phi = math.radians(cam.pitch_deg)
    hz = cam.height_m - up_m
    x_c = -left_m
    y_c = hz * math.cos(phi) - ahead_m * math.sin(phi)
    z_c = ahead_m * math.cos(phi) + hz * math.sin(phi)
    xd, yd = distort_normalised(np.array(x_c / z_c), np.array(y_c / z_c), cam.distortion_k1)
    cx, cy = (cam.width_px - 1) / 2, (cam.height_px - 1) / 2
    return cx + cam.focal_px * float(xd), cy + cam.focal_px * float(yd)


# --- radial distortion -------------------------------------------------------------------


def test_undistort_inverts_distort_and_matches_opencv() -> None:
    cam = CameraParams(focal_px=150.0, distortion_k1=-0.08)
    cam.validate()
    ys, xs = np.mgrid[0:240:7, 0:320:7].astype(np.float64)
    xd, yd = (xs - 159.5) / 150.0, (ys - 119.5) / 150.0
    xu, yu = undistort_normalised(xd, yd, -0.08)
    back_x, back_y = distort_normalised(xu, yu, -0.08)
    assert np.abs(back_x - xd).max() < 1e-9 and np.abs(back_y - yd).max() < 1e-9
    # barrel: the corners come from further out than they appear
    assert np.hypot(xu, yu).max() > 1.15 * np.hypot(xd, yd).max()
    # OpenCV's own forward model takes the undistorted rays back to the pixels
    k = np.array([[150.0, 0, 159.5], [0, 150.0, 119.5], [0, 0, 1]])
    rays = np.stack([xu.ravel(), yu.ravel(), np.ones(xu.size)], axis=1)
    pix, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, np.array([-0.08, 0, 0, 0, 0.0]))
    assert np.abs(pix[:, 0, 0] - xs.ravel()).max() < 1e-6
    assert np.abs(pix[:, 0, 1] - ys.ravel()).max() < 1e-6


def test_folding_distortion_is_refused_in_the_sidecar_style() -> None:
    CameraParams(focal_px=150.0, distortion_k1=-0.08).validate()
    with pytest.raises(UsageError, match=r"distortion_k1 = -0\.2 folds the image corners"):
        CameraParams(focal_px=150.0, distortion_k1=-0.2).validate()
    with pytest.raises(UsageError, match=r"camera\.distortion_k1 = 1\.5 is out of range"):
        CameraParams(distortion_k1=1.5).validate()
    occ = np.zeros((20, 20), bool)
    data = {"metres_per_pixel": 0.1, "start": {"x_m": 1.0, "y_m": 1.0}}
    env = map_from_mapping({**data, "camera": {"distortion_k1": -0.05}}, occupied=occ, name="m")
    assert env.camera.distortion_k1 == -0.05
    with pytest.raises(UsageError, match=r"m\.toml: camera\.distortion_k1 must be a finite number"):
        map_from_mapping(
            {**data, "camera": {"distortion_k1": "barrel"}}, occupied=occ, name="m", origin="m.toml"
        )


def lane_centres(image: np.ndarray, rows: range) -> np.ndarray:
    """Return, per row, the gray-weighted column centre of the bright lane mark."""
    out = []
    cols = np.arange(image.shape[1], dtype=np.float64)
    for r in rows:
        w = np.clip(image[r].astype(np.float64) - 100.0, 0, None)
        assert w.sum() > 100, f"row {r} sees no lane mark"
        out.append(float((w * cols).sum() / w.sum()))
    return np.array(out)


@pytest.mark.parametrize("k1", [0.0, -0.08])
def test_a_straight_floor_line_is_a_curve_under_barrel_distortion(k1: float) -> None:
    cam = CameraParams(height_m=0.3, pitch_deg=20.0, focal_px=150.0, distortion_k1=k1)
    look = Appearance(floor=PLAIN, lane_marks=(LaneMark(y_m=20.0 - 0.6, width_m=0.05),))
    env = open_env(cam, look)
    image = Renderer(env).render(env.start).image
    # the predicted image of the line's centre, 0.6 m to the right, 0.2 to 6 m ahead
    pred = np.array([project(cam, a, -0.6, 0.0) for a in np.linspace(0.2, 6.0, 1000)])
    pred = pred[(pred[:, 0] > 12) & (pred[:, 0] < 307) & (pred[:, 1] < 236)]
    rows = range(int(pred[:, 1].min()) + 3, int(pred[:, 1].max()) - 1)
    order = np.argsort(pred[:, 1])
    expected = np.interp(np.array(rows, float), pred[order, 1], pred[order, 0])
    measured = lane_centres(image, rows)
    assert np.abs(measured - expected).max() < 0.6
    # straight in the pinhole, bowed (several pixels off its chord) with barrel distortion
    r = np.array(rows, float)
    chord = np.polyval(np.polyfit(r, measured, 1), r)
    bow = np.abs(measured - chord).max()
    if k1 == 0.0:
        assert bow < 0.4
    else:
        assert bow > 1.0


@pytest.mark.parametrize("k1", [0.0, -0.08])
def test_the_base_of_a_wall_across_the_view_bows_under_barrel_distortion(k1: float) -> None:
    cam = CameraParams(height_m=0.12, pitch_deg=6.0, focal_px=150.0, distortion_k1=k1)
    occ = np.zeros((200, 200), bool)
    occ[:, 60:] = True  # a wall across the view from x = 3 m, 0.3 m ahead of the camera
    env = open_env(cam, size_m=10.0, mpp=0.05, occupied=occ)
    env = EnvMap(**{**env.__dict__, "start": Pose(2.7, 5.0, 0.0)})
    mask = Renderer(env).render(env.start).floor_mask
    first_floor = np.argmax(mask > 0, axis=0).astype(float)  # per column
    pred = np.array([project(cam, 0.3, b, 0.0) for b in np.linspace(0.45, -0.45, 2000)])
    cols = np.arange(cam.width_px, dtype=float)
    inside = (cols > pred[:, 0].min()) & (cols < pred[:, 0].max())
    expected = np.interp(cols, pred[:, 0], pred[:, 1])
    # the first floor row holds the base line (its pixel is at least half floor)
    assert inside.sum() > 0.9 * cam.width_px
    assert np.abs(first_floor - expected)[inside].max() <= 1.0
    bow = expected[inside].max() - expected[inside].min()
    if k1 == 0.0:
        assert bow < 0.01  # a row
    else:
        assert bow > 4.0  # the ends bend up towards the centre row


# --- moving obstacles --------------------------------------------------------------------


STREET = CameraParams(height_m=1.2, pitch_deg=8.0)


def test_a_vehicle_ahead_is_masked_where_its_rear_face_projects() -> None:
    env = open_env(STREET, Appearance(sky=replace_contrast(SKY_TEXTURE, 0.0)))
    s = env.start
    car = MovingBox(s.x_m + 10.0, s.y_m, 0.0, length_m=4.2, width_m=1.8, height_m=1.5)
    frame = Renderer(env).render(s, (car,))
    assert frame.mover_mask is not None and frame.sky_mask is not None
    rear = 10.0 - 2.1
    ys, xs = np.nonzero(frame.mover_mask)
    cx = (STREET.width_px - 1) / 2
    half = STREET.focal_px * 0.9 / rear
    assert xs.min() == pytest.approx(cx - half, abs=1.0)
    assert xs.max() == pytest.approx(cx + half, abs=1.0)
    assert ys.min() == pytest.approx(wall_top_row_px(STREET, rear, 1.5), abs=1.0)
    assert ys.max() == pytest.approx(floor_row_px(STREET, rear), abs=1.0)
    # the classes do not overlap: floor, sky and the vehicle
    floor, sky, car_px = frame.floor_mask > 0, frame.sky_mask > 0, frame.mover_mask > 0
    assert not (floor & car_px).any() and not (sky & car_px).any() and not (floor & sky).any()
    assert (floor | sky | car_px).mean() > 0.99


def replace_contrast(spec: TextureSpec, contrast: float) -> TextureSpec:
    """Return the texture with another contrast."""
    return TextureSpec(spec.mean, contrast, spec.scales_px, spec.weights)


def test_a_vehicle_at_the_cameras_speed_looks_the_same_while_the_road_moves() -> None:
    env = open_env(STREET)
    renderer = Renderer(env)
    frames = []
    for ahead in (0.0, 0.6):
        pose = Pose(env.start.x_m + ahead, env.start.y_m, 0.0)
        car = MovingBox(pose.x_m + 9.0, pose.y_m + 0.5, 0.0)
        frames.append(renderer.render(pose, (car,)))
    a, b = frames
    assert a.mover_mask is not None and b.mover_mask is not None
    assert np.array_equal(a.mover_mask, b.mover_mask) and a.mover_mask.mean() > 5
    inside = cv2.erode(a.mover_mask, np.ones((3, 3), np.uint8)) > 0
    diff = np.abs(a.image.astype(int) - b.image.astype(int))
    assert diff[inside].max() <= 1  # its texture moves with it
    road = cv2.erode(a.floor_mask, np.ones((3, 3), np.uint8)) > 0
    assert diff[road].mean() > 5  # the road's does not
    # without the vehicle, its pixels are road and sky again; elsewhere nothing changes
    empty = renderer.render(env.start)
    assert empty.mover_mask is not None and not empty.mover_mask.any()
    away = cv2.dilate(a.mover_mask, np.ones((3, 3), np.uint8)) == 0
    assert np.array_equal(empty.floor_mask[away], a.floor_mask[away])
    assert np.array_equal(empty.image[away], a.image[away])
    assert (empty.floor_mask[a.mover_mask > 0] > 0).mean() > 0.3


# --- sky at infinity, open border, facades -------------------------------------------------


def test_the_sky_is_at_infinity_and_can_be_textureless() -> None:
    for contrast in (18.0, 0.0):
        look = Appearance(sky=replace_contrast(SKY_TEXTURE, contrast))
        env = open_env(STREET, look)
        renderer = Renderer(env)
        a = renderer.render(env.start)
        b = renderer.render(Pose(env.start.x_m + 1.5, env.start.y_m - 0.3, 0.0))
        assert a.sky_mask is not None and b.sky_mask is not None
        sky = cv2.erode(a.sky_mask & b.sky_mask, np.ones((5, 5), np.uint8)) > 0
        assert sky.mean() > 0.3
        assert np.array_equal(a.image[sky], b.image[sky])  # no parallax: at infinity
        assert (a.image[sky].std() == 0.0) == (contrast == 0.0)


def test_an_open_border_shows_the_floor_up_to_the_horizon() -> None:
    cam = CameraParams(pitch_deg=8.0)
    horizon = horizon_row_px(cam)
    for open_border in (True, False):
        env = open_env(cam, size_m=12.0, mpp=0.1, open_border=open_border)
        mask = Renderer(env).render(env.start).floor_mask
        top = np.argmax(mask > 0, axis=0)  # first floor row per column
        if open_border:
            assert np.abs(top - horizon).max() <= 1.0
        else:  # the border wall 6 m ahead hides the floor below the horizon
            assert top[160] == pytest.approx(floor_row_px(cam, 6.0), abs=1.0)


def test_facades_parallel_to_the_motion_meet_the_floor_on_lines_through_the_vanishing_point() -> (
    None
):
    occ = np.zeros((160, 400), bool)  # 40 x 16 m at 0.1 m
    occ[: round(5.0 / 0.1)] = True  # y >= 11 m: the left facade, 3 m from the camera
    occ[-round(5.0 / 0.1) :] = True  # y < 5 m: the right facade
    env = EnvMap(
        name="street",
        occupied=occ,
        metres_per_pixel=0.1,
        start=Pose(1.0, 8.0, 0.0),
        camera=STREET,
        obstacle_height_m=15.0,
        open_border=True,
    )
    frame = Renderer(env).render(env.start)
    assert frame.sky_mask is not None
    # the left facade's base: the floor line 3 m to the left
    for ahead in (7.0, 10.0, 15.0):
        u, v = project(STREET, ahead, 3.0, 0.0)
        assert 5 < u < 155
        col = round(u)
        first_floor = int(np.argmax(frame.floor_mask[:, col] > 0))
        assert first_floor == pytest.approx(v, abs=1.5)
    # a 15 m facade, 3 m away on either side, leaves only a strip of sky in the middle
    assert 0.0 < (frame.sky_mask > 0).mean() < 0.12


# --- a glossy floor ----------------------------------------------------------------------


def test_highlights_are_mirror_images_that_move_with_the_camera_not_the_floor() -> None:
    cam = CameraParams()
    light = Light(20.0 + 3.0, 20.0 + 0.3, 2.0)
    matte = open_env(cam, Appearance(floor=PLAIN))
    look = Appearance(floor=PLAIN, lights=(light,), gloss=1.0, highlight_width_rad=0.03)
    glossy = open_env(cam, look)
    r_matte, r_glossy = Renderer(matte), Renderer(glossy)
    peaks = []
    for ahead in (0.0, 0.4):
        pose = Pose(20.0 + ahead, 20.0, 0.0)
        m, g = r_matte.render(pose), r_glossy.render(pose)
        assert np.array_equal(m.floor_mask, g.floor_mask)  # truth: highlights are floor
        diff = g.image.astype(float) - m.image.astype(float)
        assert diff.min() >= 0 and diff.max() > 100
        top = np.where(diff > 0.7 * diff.max(), diff, 0.0)  # the highlight's core
        ys, xs = np.mgrid[0 : diff.shape[0], 0 : diff.shape[1]]
        peak_u, peak_v = (top * xs).sum() / top.sum(), (top * ys).sum() / top.sum()
        expected = project(cam, light.x_m - pose.x_m, light.y_m - pose.y_m, -light.z_m)
        assert peak_u == pytest.approx(expected[0], abs=0.5)
        assert peak_v == pytest.approx(expected[1], abs=0.5)
        peaks.append((peak_u, peak_v))
    # the floor point under the first highlight would have moved much further down
    phi = math.radians(cam.pitch_deg)
    yn = (peaks[0][1] - 119.5) / cam.focal_px
    ahead0 = cam.height_m / math.tan(phi + math.atan(yn))
    floor_v = project(cam, ahead0 - 0.4, 0.0, 0.0)[1]
    assert floor_v - peaks[0][1] > 3 * (peaks[1][1] - peaks[0][1]) + 3


def test_appearance_values_are_validated() -> None:
    with pytest.raises(UsageError, match=r"appearance\.gloss"):
        Appearance(gloss=1.5).validate()
    with pytest.raises(UsageError, match=r"appearance\.sky\.contrast"):
        Appearance(sky=replace_contrast(SKY_TEXTURE, -1.0)).validate()
    with pytest.raises(UsageError, match="lane mark"):
        LaneMark(y_m=1.0, width_m=0.0).validate()
    with pytest.raises(UsageError, match="must be above z 0"):
        Appearance(lights=(Light(0.0, 0.0, -1.0),)).validate()
    with pytest.raises(UsageError, match=r"moving_box\.width_m = 0\.0 is out of range"):
        MovingBox(0.0, 0.0, 0.0, width_m=0.0).validate()


# --- a drive towards a wall ----------------------------------------------------------------


@pytest.mark.parametrize("distance_m", [2.0, 0.6, 0.39])
def test_the_wall_share_of_the_view_follows_the_floor_row(distance_m: float) -> None:
    cam = CameraParams()
    occ = np.zeros((200, 200), bool)
    occ[:, 120:] = True  # x >= 6 m
    env = EnvMap(
        name="wall",
        occupied=occ,
        metres_per_pixel=0.05,
        start=Pose(6.0 - distance_m, 3.8, 0.0),
        camera=cam,
    )
    frame = Renderer(env).render(env.start)
    assert frame.sky_mask is not None
    base = floor_row_px(cam, distance_m)
    expected_floor = min(max(cam.height_px - 0.5 - base, 0.0), cam.height_px) / cam.height_px
    floor_share = float((frame.floor_mask > 0).mean())
    assert floor_share == pytest.approx(expected_floor, abs=1.0 / cam.height_px)
    sky_share = float((frame.sky_mask > 0).mean())
    top = wall_top_row_px(cam, distance_m, 1.0)
    assert sky_share == pytest.approx(max(top + 0.5, 0.0) / cam.height_px, abs=1.0 / 240)
