"""Choosing the ground: region, continuity, horizon and confidence on synthetic truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.synthetic import texture
from vpcli.config import PipelineParams
from vpcli.core import Pipeline, Status
from vpcli.core.confidence import forward_backward_error, texture_strength, trusted_flow
from vpcli.core.ground import Candidate, best_candidate, choose, horizon_row
from vpcli.core.plane import PlaneFit

FULL = PipelineParams().with_overrides({"frames.scale": 1.0})
LARGEST = FULL.with_overrides({"ground.select": "largest", "plane.min_fraction": 0.0})


def floor_homography(yaw_rad: float = 0.0, pitch_deg: float = 28.0) -> np.ndarray:
    """Return the backward (t -> t-1) homography of a floor 0.4 m below a pitched camera."""
    f = 300.0
    k = np.array([[f, 0, 160], [0, f, 120], [0, 0, 1.0]])
    phi = np.radians(pitch_deg)
    normal = np.array([0.0, np.cos(phi), np.sin(phi)])
    forward = np.array([0.0, -np.sin(phi), np.cos(phi)])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    h_fwd = k @ (rot + np.outer(-0.04 * forward, normal) / 0.4) @ np.linalg.inv(k)
    return np.asarray(np.linalg.inv(h_fwd))


def true_horizon(pitch_deg: float) -> float:
    return 120.0 - 300.0 * np.tan(np.radians(pitch_deg))


@pytest.mark.parametrize("pitch_deg", [28.0, 5.0, -3.0])
def test_horizon_of_a_floor_homography(pitch_deg: float) -> None:
    straight = horizon_row(floor_homography(0.0, pitch_deg), column_px=160, centre_row_px=120)
    assert straight == pytest.approx(true_horizon(pitch_deg), abs=0.5)
    turning = horizon_row(floor_homography(0.03, pitch_deg), column_px=160, centre_row_px=120)
    assert turning == pytest.approx(true_horizon(pitch_deg), abs=3.0)


def test_an_affine_motion_has_no_horizon() -> None:
    affine = np.array([[1.01, 0, -1.6], [0, 1.01, 1.8], [0, 0, 1]])
    assert horizon_row(affine, column_px=160, centre_row_px=120) is None


def test_forward_backward_error_is_zero_for_inverse_flows_and_large_otherwise() -> None:
    h, w = 60, 80
    fwd = np.zeros((h, w, 2), np.float32)
    fwd[..., 0] = 2.0
    back = -fwd
    err = forward_backward_error(fwd, back)
    assert np.all(err[: h - 1, : w - 3] < 1e-5)
    assert np.all(np.isinf(err[:, w - 2 :]))  # lands outside the other frame
    err_bad = forward_backward_error(fwd, fwd)
    assert np.all(err_bad[: h - 1, : w - 5] == pytest.approx(4.0))


def test_texture_is_zero_on_flat_images_and_independent_of_contrast() -> None:
    flat = np.full((40, 40), 128, np.uint8)
    assert float(texture_strength(flat).max()) == 0.0
    tex = texture(80, 80, seed=3)
    low = (tex.astype(np.float32) * 0.2 + 100).astype(np.uint8)
    a, b = texture_strength(tex), texture_strength(low)
    assert float(np.median(a)) > 1.0
    assert float(np.median(b)) == pytest.approx(float(np.median(a)), rel=0.2)
    # an edge has one strong direction only: low in its weaker direction
    edge = np.zeros((40, 40), np.uint8)
    edge[:, 20:] = 255
    assert float(texture_strength(edge)[20, 20]) < 0.01 * float(np.median(a))


def test_trusted_flow_needs_consistency_and_texture() -> None:
    fb = np.array([[0.1, 5.0], [0.1, 0.1]], np.float32)
    flow = np.zeros((2, 2, 2), np.float32)
    tex = np.array([[9.0, 9.0], [0.0, 9.0]], np.float32)
    ok = trusted_flow(fb, flow, tex, fb_tolerance_px=1.0, fb_tolerance_rel=0.0, texture_min=1.0)
    assert ok.tolist() == [[True, False], [False, True]]


def far_background_frames(n: int, *, floor_rows: int = 96, seed: int = 0) -> list[np.ndarray]:
    """Two 320x240 frames: a static far background (the largest plane) above a moving floor.

    The upper 240 - floor_rows rows do not move (a plane at infinity under translation);
    the floor at the bottom moves down by 4 px a frame with a slight expansion.
    """
    h, w = 240, 320
    top = texture(h, w, seed=seed + 10)
    floor = texture(2 * h, 2 * w, seed=seed)
    move = np.array([[1.02, 0, -0.02 * w / 2], [0, 1.02, 4.0 - 0.02 * h], [0, 0, 1]])
    crop = np.array([[1, 0, w / 2], [0, 1, h / 2], [0, 0, 1]])
    frames = []
    for k in range(n):
        warp = crop @ np.linalg.matrix_power(np.linalg.inv(move), k)
        image = cv2.warpPerspective(floor, warp, (w, h), flags=cv2.WARP_INVERSE_MAP)
        image[: h - floor_rows] = top[: h - floor_rows]
        frames.append(image)
    return frames


def far_background_pair(*, floor_rows: int = 96, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The first two of far_background_frames."""
    a, b = far_background_frames(2, floor_rows=floor_rows, seed=seed)
    return a, b


def run(frames: list[np.ndarray], params: PipelineParams) -> list:
    pipeline = Pipeline(params, layers=True)
    out = []
    for k, image in enumerate(frames):
        r = pipeline.step(image, frame_index=k, timestamp_ns=k)
        if r is not None:
            out.append(r)
    return out


def test_the_ground_region_picks_the_floor_not_the_largest_plane() -> None:
    a, b = far_background_pair()
    ground = run([a, b], FULL)[0]
    largest = run([a, b], LARGEST)[0]
    assert ground.layers is not None and largest.layers is not None
    floor_rows, sky_rows = slice(150, 240), slice(0, 130)
    g, lg = ground.layers.dominant_plane, largest.layers.dominant_plane
    assert ground.status is Status.OK
    assert (g[floor_rows] > 0).mean() > 0.9
    assert (g[sky_rows] > 0).mean() < 0.1
    # the paper's rule takes the static background, the larger plane
    assert (lg[sky_rows] > 0).mean() > 0.9
    assert (lg[floor_rows] > 0).mean() < 0.5


def test_the_horizon_removes_what_is_above_the_ground() -> None:
    a, b = far_background_pair()
    on = run([a, b], FULL)[0]
    off = run([a, b], FULL.with_overrides({"ground.horizon": False}))[0]
    assert on.layers is not None and off.layers is not None
    # without the cut, the top rows of the background pass a tolerance relative to a
    # planar flow that is small there; with it, nothing above the floor's inliers is ground
    assert (on.layers.dominant_plane[:100] > 0).mean() <= (
        off.layers.dominant_plane[:100] > 0
    ).mean()
    assert (on.layers.dominant_plane[:100] > 0).mean() < 0.02


def test_continuity_keeps_the_ground_through_a_frame_without_region_evidence() -> None:
    frames = far_background_frames(4, seed=1)
    # from the third frame on, the floor in front is a uniform grey (no texture, no flow):
    # the last pair has no evidence in the ground region at all
    for k in (2, 3):
        frames[k][150:] = 90
    with_prior = run(frames, FULL)
    without = run(frames, FULL.with_overrides({"ground.continuity": False}))
    assert with_prior[-1].status is Status.OK
    assert without[-1].status is Status.NO_PLANE


def test_untrusted_textureless_floor_is_not_an_obstacle() -> None:
    # a floor with a textured band and a uniform band: the uniform part has no measurable
    # flow; the photometric test under the floor's motion labels it plane
    a, b = far_background_pair(floor_rows=110)
    a[200:, 100:220] = 90
    b[200:, 100:220] = 90
    on = run([a, b], FULL)[0]
    # the patch's flow, smoothed in from around it, falls short of the floor's: the patches
    # beyond the ground would label it too, so they are off for the comparison
    off = run(
        [a, b], FULL.with_overrides({"confidence.photometric": False, "plane.beyond_share": 0.0})
    )[0]
    assert on.layers is not None and off.layers is not None
    patch = (slice(205, 235), slice(110, 210))
    assert (on.layers.dominant_plane[patch] > 0).mean() > 0.9
    assert (off.layers.dominant_plane[patch] > 0).mean() < 0.5


def test_the_horizon_follows_the_inliers_connected_to_the_ground_region() -> None:
    from vpcli.core.ground import connected_top

    floor = [float(y) for y in range(124, 240, 8) for _ in range(3)]
    far_wall = [4.0, 4.0, 12.0, 12.0]  # agrees by chance, above a band that does not
    rows = np.array(floor + far_wall, np.float32)
    assert connected_top(rows, start_px=160.0) == 124.0
    # a gap of two grid rows is bridged
    bridged = np.array([*floor, 108.0, 108.0], np.float32)
    assert connected_top(bridged, start_px=160.0) == 108.0
    assert connected_top(np.array([200.0] * 5, np.float32), start_px=160.0) is None


def test_no_horizon_without_telling_inliers_above_the_region() -> None:
    from vpcli.core.ground import connected_top

    near_only = np.array([float(y) for y in range(168, 240, 8) for _ in range(3)], np.float32)
    assert connected_top(near_only, start_px=160.0) is None


def perspective_floor_frames(n: int, pitch_deg: float) -> list[np.ndarray]:
    """320x240 frames of a floor seen in perspective, under a static far background.

    The floor moves by ``floor_homography`` every frame; above its horizon the background
    does not move, which near the horizon agrees with the floor's vanishing flow.
    """
    back = floor_homography(0.0, pitch_deg)
    horizon = int(np.floor(true_horizon(pitch_deg)))
    sky = texture(240, 320, seed=21)
    frame = texture(240, 320, seed=22)
    frames = []
    for _ in range(n):
        image = frame.copy()
        image[: horizon + 1] = sky[: horizon + 1]
        frames.append(image)
        frame = cv2.warpPerspective(
            frame, back, (320, 240), flags=cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT
        )
    return frames


def test_nothing_beyond_the_grounds_vanishing_line_is_ground() -> None:
    pitch = 10.0
    frames = perspective_floor_frames(4, pitch)
    horizon = true_horizon(pitch)  # row 67
    # with every inlier counted as telling, the static background above the horizon, which
    # agrees with the floor's vanishing flow there, is connected to the floor's inliers:
    # only the floor's own vanishing line tells it apart (and the rival, the static
    # background's own motion, which is switched off here: test_core_rival.py)
    every = FULL.with_overrides({"ground.min_parallax_px": 0.0, "ground.rival": False})
    on = run(frames, every)[-1]
    off = run(frames, every.with_overrides({"ground.horizon": False}))[-1]
    assert on.status is Status.OK and on.layers is not None and off.layers is not None
    # the cut allows for the error of the line's estimate: a share of the height above it
    above = slice(0, int(horizon - every.ground.vanishing_line_margin * 240) - 3)
    below = slice(int(horizon) + 40, 240)
    assert (off.layers.dominant_plane[above] > 0).mean() > 0.2
    assert (on.layers.dominant_plane[above] > 0).mean() < 0.05
    assert (on.layers.dominant_plane[below] > 0).mean() > 0.9


def test_what_stands_between_the_ground_and_its_vanishing_line_repels() -> None:
    # the plane ends at the top of the floor's telling inliers, below its vanishing line
    # (row 67): the band between may hold a wall or a car standing on the ground, so the
    # field keeps it an obstacle; only the rows beyond the vanishing line are a border
    result = run(perspective_floor_frames(4, 10.0), FULL)[-1]
    assert result.status is Status.OK and result.layers is not None
    layers = result.layers
    top = int(np.flatnonzero((layers.dominant_plane > 0).mean(axis=1) > 0.5).min())
    assert top > true_horizon(10.0) + 16
    size = np.hypot(layers.gradient[:, 0], layers.gradient[:, 1])
    at_edge = np.abs(layers.grid_y_px - top) <= 16
    beyond = layers.grid_y_px < true_horizon(10.0) - 16
    assert float(size[at_edge].mean()) > 1.0
    assert float(size[beyond].max()) < 0.05


CAMERA = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])


def yaw_homography(yaw_rad: float) -> np.ndarray:
    """Return the backward homography of the plane at infinity for a turn (K R K^-1)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.asarray(np.linalg.inv(CAMERA @ rot @ np.linalg.inv(CAMERA)))


def grid_points() -> np.ndarray:
    ys, xs = np.mgrid[130:240:8, 4:320:8]
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)


def test_a_turn_has_no_translational_parallax() -> None:
    from vpcli.core.ground import horizon_and_normal, parallax_px, planar_residual

    pts = grid_points()
    # the floor turning while moving: the rotation is taken out, the translation stays
    turning, straight = floor_homography(0.03, 10.0), floor_homography(0.0, 10.0)
    _, _, rotation = horizon_and_normal(turning, CAMERA, pts)
    assert rotation is not None
    _, flow = planar_residual(turning, pts, pts)
    _, translation = planar_residual(straight, pts, pts)
    parallax = parallax_px(turning, CAMERA, rotation, pts)
    assert float(np.median(flow - translation)) > 5.0  # the turn adds about 9 px
    assert np.allclose(parallax, translation, atol=0.1 * float(translation.max()))
    # the plane at infinity in the same turn: every pixel moves, none by translation
    far = yaw_homography(0.03)
    _, far_flow = planar_residual(far, pts, pts)
    assert float(far_flow.min()) > 5.0
    assert float(parallax_px(far, CAMERA, rotation, pts).max()) < 0.5


def turning_floor_frames(n: int, pitch_deg: float, yaw_rad: float) -> list[np.ndarray]:
    """Frames of a floor in perspective under a far background, the camera turning.

    The floor moves by ``floor_homography(yaw)``; the background above the floor's horizon
    is at infinity and moves by the turn alone, several pixels a frame.
    """
    back, far = floor_homography(yaw_rad, pitch_deg), yaw_homography(yaw_rad)
    horizon = int(np.floor(true_horizon(pitch_deg)))
    sky, frame = texture(240, 320, seed=31), texture(240, 320, seed=32)
    frames = []
    for _ in range(n):
        image = frame.copy()
        image[: horizon + 1] = sky[: horizon + 1]
        frames.append(image)
        warp = {"flags": cv2.WARP_INVERSE_MAP, "borderMode": cv2.BORDER_REFLECT}
        frame = cv2.warpPerspective(frame, back, (320, 240), **warp)
        sky = cv2.warpPerspective(sky, far, (320, 240), **warp)
    return frames


def test_in_a_turn_the_background_is_not_ground() -> None:
    pitch = 10.0
    frames = turning_floor_frames(6, pitch, 0.03)
    horizon = true_horizon(pitch)  # row 67
    on = run(frames, FULL)[-1]
    off = run(frames, FULL.with_overrides({"ground.translational_parallax": False}))[-1]
    assert on.layers is not None and off.layers is not None and on.status is Status.OK
    # the background just above the floor's horizon, within the vanishing line's margin,
    # moves by the turn alone: judged by its whole flow it tells, and lifts the horizon
    band = slice(int(horizon - FULL.ground.vanishing_line_margin * 240) + 2, int(horizon) - 2)
    assert (off.layers.dominant_plane[band] > 0).mean() > 0.5
    assert (on.layers.dominant_plane[band] > 0).mean() < 0.1
    assert (on.layers.dominant_plane[int(horizon) + 60 :] > 0).mean() > 0.9


def plane_frames(normal: np.ndarray, distance_m: float, pitch_deg: float, n: int) -> list:
    """320x240 frames of one textured plane, the camera pitched down driving forward 4 cm."""
    phi = np.radians(pitch_deg)
    forward = np.array([0.0, -np.sin(phi), np.cos(phi)])  # the world's forward, camera frame
    h_fwd = CAMERA @ (np.eye(3) + np.outer(-0.04 * forward, normal) / distance_m)
    back = np.linalg.inv(h_fwd @ np.linalg.inv(CAMERA))
    frame = texture(240, 320, seed=41)
    frames = []
    for _ in range(n):
        frames.append(frame)
        frame = cv2.warpPerspective(
            frame, back, (320, 240), flags=cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT
        )
    return frames


def with_intrinsics(frames: list, params: PipelineParams) -> list:
    from vpcli.core.camera import CameraIntrinsics

    pipeline = Pipeline(
        params, layers=True, intrinsics=CameraIntrinsics(300.0, 300.0, 160.0, 120.0, 320, 240)
    )
    out = [pipeline.step(f, frame_index=k, timestamp_ns=k) for k, f in enumerate(frames)]
    return [r for r in out if r is not None]


def test_with_intrinsics_a_steeply_pitched_camera_keeps_its_floor() -> None:
    phi = np.radians(40.0)  # the floor's normal, 40 deg from the camera's down axis
    floor = plane_frames(np.array([0.0, np.cos(phi), np.sin(phi)]), 0.4, 40.0, 4)
    kept = with_intrinsics(floor, FULL)[-1]
    assert kept.status is Status.OK and kept.layers is not None
    assert (kept.layers.dominant_plane > 0).mean() > 0.9
    assert kept.ground_normal is not None and kept.ground_normal[1] < -0.7
    # the tilt allowed before, 40 deg, had no room for the estimate's error
    strict = with_intrinsics(floor, FULL.with_overrides({"ground.max_tilt_deg": 39.0}))[-1]
    assert strict.status is Status.NO_PLANE


def test_with_intrinsics_a_wall_ahead_is_not_ground() -> None:
    phi = np.radians(20.0)  # a wall 1.5 m ahead: its normal 70 deg from the camera's down axis
    wall = plane_frames(np.array([0.0, -np.sin(phi), np.cos(phi)]), 1.5, 20.0, 4)
    results = with_intrinsics(wall, FULL)
    assert all(r.status is Status.NO_PLANE for r in results)
    # without the normal check the wall is taken for the ground
    taken = with_intrinsics(wall, FULL.with_overrides({"ground.normal": False}))
    assert taken[-1].status is Status.OK


def test_a_pure_turn_has_a_rotation_and_no_horizon_without_a_warning() -> None:
    import warnings

    from vpcli.core.ground import horizon_and_normal

    turn = np.asarray(np.linalg.inv(yaw_homography(0.03)))  # forward, as fitted
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the zero normal was divided by its length
        line, _, rotation = horizon_and_normal(turn, CAMERA, grid_points()[:0])
        on_points = horizon_and_normal(turn, CAMERA, grid_points())
    assert line is None and rotation is not None
    yaw = float(np.arctan2(rotation[0, 2], rotation[0, 0]))
    assert yaw == pytest.approx(0.03, abs=1e-6)
    # with the plane's points given, a zero normal sees none of them: no solution
    assert on_points == (None, None, None)


def test_the_flow_check_at_the_samples_reads_the_check_everywhere_worked_out_once() -> None:
    from vpcli.core.confidence import FlowCheck, texture_strength

    rng = np.random.default_rng(6)
    image = texture(240, 320, seed=7)
    flow = (np.float32([2.5, 1.0]) + rng.normal(0.0, 0.3, (240, 320, 2))).astype(np.float32)
    reverse = (np.float32([-2.5, -1.0]) + rng.normal(0.0, 0.3, flow.shape)).astype(np.float32)
    check = FlowCheck(flow, reverse, texture_strength(image), 0.5, 0.1, 2.0)
    iy, ix = (a.ravel() for a in np.mgrid[2:240:4, 1:320:3])
    at = check.at(ix, iy)  # the samples first, as the choice of the ground asks
    everywhere = check.everywhere()
    assert np.array_equal(at, everywhere[iy, ix])
    assert 0.05 < everywhere.mean() < 0.95  # both answers occur
    assert check.everywhere() is everywhere and not everywhere.flags.writeable
    fb = forward_backward_error(flow, reverse)
    expected = trusted_flow(
        fb,
        flow,
        texture_strength(image),
        fb_tolerance_px=0.5,
        fb_tolerance_rel=0.1,
        texture_min=2.0,
    )
    assert np.array_equal(everywhere, expected)


def test_samples_keep_the_residuals_of_each_motion_bit_for_bit() -> None:
    from vpcli.core.ground import Samples, planar_residual

    rng = np.random.default_rng(21)
    src = (rng.random((500, 2)) * [320, 240]).astype(np.float32)
    dst = (src + rng.normal(0.0, 2.0, src.shape)).astype(np.float32)
    samples = Samples(src, dst, np.ones(len(src), bool), src[:, 1] > 120)
    matrix = floor_homography()
    res, mag = samples.residual(matrix)
    expected_res, expected_mag = planar_residual(matrix, src, dst)
    assert res.tobytes() == expected_res.tobytes() and mag.tobytes() == expected_mag.tobytes()
    assert samples.residual(matrix.copy())[0] is res  # kept per motion, not per array
    assert not res.flags.writeable and not mag.flags.writeable
    part = samples.region
    sub_res, sub_mag = planar_residual(matrix, src[part], dst[part])
    assert res[part].tobytes() == sub_res.tobytes() and mag[part].tobytes() == sub_mag.tobytes()
    other = samples.residual(np.eye(3))[0]
    assert not np.array_equal(other, res)


def test_the_photometric_agreement_is_the_photometric_error_under_the_tolerance() -> None:
    from vpcli.core.confidence import photometric_agrees, photometric_error

    cur = texture(60, 80, seed=3)
    shift = np.array([[1.0, 0.0, 6.5], [0.0, 1.0, -2.25], [0.0, 0.0, 1.0]])
    prev = cv2.warpAffine(cur, shift[:2], (80, 60))  # cur's pixels, some from outside prev
    error = photometric_error(cur, prev, shift)
    assert np.isinf(error).any() and (error < 6.0).any() and (error > 6.0).any()
    for tolerance in (0.0, 6.0, 30.0, 255.0, 2e5):
        agrees = photometric_agrees(cur, prev, shift, tolerance)
        assert np.array_equal(agrees, error < tolerance)


def test_planar_residuals_convert_as_nan_to_num_did() -> None:
    from vpcli.core.ground import _float32

    x = np.array([np.nan, np.inf, -np.inf, 0.1, 3.5, -0.0, 1e-320, 1e30])
    for nan in (np.inf, 0.0):
        with np.errstate(over="ignore"):  # its +inf became the largest float64 first
            expected = np.nan_to_num(x, nan=nan).astype(np.float32)
        assert _float32(x, nan=nan).tobytes() == expected.tobytes()


def test_texture_strength_is_the_smaller_eigenvalue_of_the_structure_tensor() -> None:
    # the definition in numpy: 3x3 Sobel / 8 on the frame scaled to a std of 50, 7x7 mean
    gray = (texture(60, 80, seed=11).astype(np.float32) * 0.6 + 40).astype(np.uint8)
    image = gray.astype(np.float64) * (50.0 / gray.astype(np.float64).std())
    gx = cv2.Sobel(image, cv2.CV_64F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(image, cv2.CV_64F, 0, 1, ksize=3) / 8.0
    a, b, c = (cv2.blur(v, (7, 7)) for v in (gx * gx, gx * gy, gy * gy))
    expected = 0.5 * (a + c) - np.sqrt(0.25 * (a - c) ** 2 + b * b)
    got = texture_strength(gray)
    assert got.dtype == np.float32 and got.shape == gray.shape
    np.testing.assert_allclose(got, expected, rtol=1e-3, atol=1e-3 * float(expected.max()))


def test_forward_backward_error_follows_the_reverse_flow_sampled_bilinearly() -> None:
    rng = np.random.default_rng(12)
    flow = rng.normal(0.0, 2.0, (30, 40, 2)).astype(np.float32)
    # a reverse flow linear in the pixel: sampled bilinearly anywhere it is exact (OpenCV's
    # remap weights come in 1/32 steps: a 0.1 px/px slope gives at most 0.01 px error)
    ys, xs = np.mgrid[0:30, 0:40].astype(np.float32)
    reverse = np.stack([0.1 * xs - 1.0, -0.05 * ys + 0.5], axis=-1).astype(np.float32)
    y, x = 11, 17
    flow[y, x] = (3.5, 2.5)  # between pixels: nearest sampling would be 0.06 px off
    err = forward_backward_error(flow, reverse)
    tx, ty = x + float(flow[y, x, 0]), y + float(flow[y, x, 1])
    back = np.array([0.1 * tx - 1.0, -0.05 * ty + 0.5])
    assert float(err[y, x]) == pytest.approx(float(np.hypot(*(flow[y, x] + back))), abs=0.01)
    assert np.isinf(err[np.rint(xs + flow[..., 0]) > 45]).all()  # lands outside the frame


def test_a_motion_scored_twice_is_scored_as_once() -> None:
    """The region's and the prior's candidates often grow to one fit; both keep their origin."""
    import dataclasses

    from vpcli.core.ground import Samples, _evaluate, candidates, nominal_camera

    # the prior is 1.5 px off the floor: it grows to the floor's fit, which does not agree
    # with it once agreement allows no more than 1 px (continuity_tolerance_rel 0)
    params = PipelineParams().with_overrides({"ground.continuity_tolerance_rel": 0.0})
    matrix = floor_homography()
    prior = np.array([[1.0, 0.0, 1.5], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) @ matrix
    gx, gy = np.meshgrid(np.arange(4.0, 320, 8), np.arange(4.0, 240, 8))
    src = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)
    mapped = np.c_[src, np.ones(len(src))] @ matrix.T
    rng = np.random.default_rng(13)
    dst = (mapped[:, :2] / mapped[:, 2:] + rng.normal(0, 0.05, src.shape)).astype(np.float32)
    region = (src[:, 1] > 150) & (src[:, 0] > 80) & (src[:, 0] < 240)
    samples = Samples(src, dst, np.ones(len(src), bool), region)
    common = {
        "plane": params.plane,
        "ground": params.ground,
        "tolerance_px": 0.6,
        "camera": nominal_camera((240, 320)),
        "prior": prior,
        "has_intrinsics": False,
    }
    found = candidates(samples, threshold_px=0.3, **common)  # type: ignore[arg-type]
    assert [c.origin for c in found] == ["region", "prior"]
    assert found[0].fit.matrix.tobytes() == found[1].fit.matrix.tobytes()  # grown to one fit
    assert [c.agrees_with_prior for c in found] == [False, True]
    for c in found:
        alone = _evaluate(c.fit.matrix, c.origin, samples, **common)  # type: ignore[arg-type]
        fields = [f.name for f in dataclasses.fields(c) if f.name not in ("fit", "normal")]
        assert [getattr(c, f) for f in fields] == [getattr(alone, f) for f in fields]
        np.testing.assert_array_equal(c.normal, alone.normal)


def _ranked(origin: str, support: float, *, prior: bool, samples: int = 50) -> Candidate:
    """A valid candidate with this region support (of ``samples`` trusted region samples)."""
    fit = PlaneFit(matrix=np.eye(3), model="homography", inlier_fraction=1.0)
    return Candidate(fit, origin, support, samples, support, prior, None, None, None, True)


def test_the_ground_is_the_best_of_the_candidates_the_region_supports() -> None:
    ground = PipelineParams().ground
    assert ground.continuity_bonus > 0.1 and ground.min_region_support == pytest.approx(0.3)
    # the prior's candidate ranks first by its continuity bonus (0.2 + bonus against 0.32),
    # but the region supports it too little: the supported one is the ground, not none
    weak_prior = _ranked("prior", 0.2, prior=True)
    fresh = _ranked("sequential", 0.32, prior=False)
    assert best_candidate([weak_prior, fresh], ground) is weak_prior
    assert choose([weak_prior, fresh], ground) is fresh
    assert choose([fresh, weak_prior], ground) is fresh
    # among supported candidates the bonus still ranks: continuity wins a close call
    held = _ranked("prior", 0.5, prior=True)
    assert choose([held, _ranked("region", 0.6, prior=False)], ground) is held
    # none supported: no ground (the best is still the guess a pair is measured again with)
    assert choose([weak_prior, _ranked("region", 0.25, prior=False)], ground) is None
    # without evidence in the region (a textureless floor) the prior's candidate continues
    blind = _ranked("prior", 0.0, prior=True, samples=3)
    assert choose([blind, _ranked("region", 0.1, prior=False)], ground) is blind
