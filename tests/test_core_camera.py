"""Camera intrinsics and the plane normal, on exact homographies built from known motion."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vpcli.core.camera import CameraIntrinsics, _decompose_svd, plane_normal
from vpcli.errors import UsageError

CAM = CameraIntrinsics(
    fx_px=500.0, fy_px=520.0, cx_px=319.5, cy_px=239.5, width_px=640, height_px=480
)
K = CAM.matrix()


def rot(axis: tuple[float, float, float], angle_rad: float) -> np.ndarray:
    """Return the rotation by ``angle_rad`` about ``axis``."""
    return cv2.Rodrigues(np.asarray(axis, float) * angle_rad)[0]


def homography(r: np.ndarray, t: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    """Return the pixel homography t-1 -> t of the plane n.X = d (camera t-1) under X' = R X + t."""
    return K @ (r + np.outer(t, n) / d) @ np.linalg.inv(K)


def plane_pixels(n: np.ndarray, *, step_px: float = 20.0, min_cos: float = 0.02) -> np.ndarray:
    """Return the pixels of the image at which the plane n.X = d (d > 0) is seen."""
    xs, ys = np.meshgrid(np.arange(0, 640, step_px), np.arange(0, 480, step_px))
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(float)
    rays = np.c_[pts, np.ones(len(pts))] @ np.linalg.inv(K).T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return pts[rays @ n > min_cos]


_XS, _YS = np.meshgrid(np.arange(0, 640, 20.0), np.arange(0, 480, 20.0))
GRID = np.stack([_XS.ravel(), _YS.ravel()], axis=1)


def pitched(pitch_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """Return the rotation world -> camera of a camera pitched down and rolled (y down, z ahead)."""
    return rot((0, 0, 1), roll_rad) @ rot((1, 0, 0), pitch_rad)


def floor_case(
    pitch_rad: float, roll_rad: float, step_m: float, yaw_rad: float, height_m: float = 0.4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (H, floor pixels, true normal towards the camera in camera t) of a floor drive."""
    to_cam = pitched(pitch_rad, roll_rad)
    n_cam = to_cam @ np.array([0.0, 1.0, 0.0])  # the floor is below: world y points down
    forward = to_cam @ np.array([0.0, 0.0, 1.0])  # horizontal direction of travel
    r = to_cam @ rot((0, 1, 0), yaw_rad) @ to_cam.T  # a yaw of the robot, seen by the camera
    t = -r @ (step_m * forward)
    return homography(r, t, n_cam, height_m), plane_pixels(n_cam), -(r @ n_cam)


@pytest.mark.parametrize(
    ("pitch_deg", "roll_deg", "yaw_deg"),
    [(0.0, 0.0, 0.0), (20.0, 0.0, 0.0), (35.0, 4.0, 2.0), (-5.0, -3.0, -1.5), (60.0, 0.0, 3.0)],
)
def test_floor_normal_and_pitch_are_recovered(
    pitch_deg: float, roll_deg: float, yaw_deg: float
) -> None:
    h, pts, truth = floor_case(
        math.radians(pitch_deg), math.radians(roll_deg), 0.05, math.radians(yaw_deg)
    )
    result = plane_normal(h * -2.7, K, pts)  # any scale and sign of H
    assert result is not None
    np.testing.assert_allclose(result.normal, truth, atol=1e-6)
    assert result.pitch_rad == pytest.approx(math.radians(pitch_deg), abs=1e-6)
    assert result.roll_rad == pytest.approx(math.radians(roll_deg), abs=1e-3)
    assert result.rotation_rad == pytest.approx(math.radians(abs(yaw_deg)), abs=1e-6)
    assert result.margin_rad > 0.5  # the other solution is a near-horizontal normal


def test_level_floor_points_up_and_pitch_is_zero() -> None:
    h, pts, _ = floor_case(0.0, 0.0, 0.1, 0.0)
    result = plane_normal(h, K, pts)
    assert result is not None
    np.testing.assert_allclose(result.normal, (0.0, -1.0, 0.0), atol=1e-9)
    assert result.pitch_rad == pytest.approx(0.0, abs=1e-9)
    # moving forward 0.1 m over a floor 0.4 m below: t/d = (0, 0, -0.25)
    np.testing.assert_allclose(result.translation_per_distance, (0.0, 0.0, -0.25), atol=1e-9)


def test_without_points_the_prior_settles_the_sign() -> None:
    h, _, truth = floor_case(math.radians(25), 0.0, 0.05, math.radians(1))
    result = plane_normal(h, K)
    assert result is not None
    np.testing.assert_allclose(result.normal, truth, atol=1e-6)


def test_wall_ahead_faces_the_camera() -> None:
    n = np.array([0.0, 0.0, 1.0])  # wall 3 m ahead, approached at a slant without turning
    t = -np.array([0.02, 0.0, 0.2])
    result = plane_normal(homography(np.eye(3), t, n, 3.0), K, plane_pixels(n))
    assert result is not None
    np.testing.assert_allclose(result.normal, (0.0, 0.0, -1.0), atol=1e-6)
    assert result.pitch_rad == pytest.approx(math.pi / 2, abs=1e-6)
    assert result.rotation_rad == pytest.approx(0.0, abs=1e-9)  # the tie went by rotation
    assert result.alternate_normal is not None  # the other solution, a few degrees off
    assert result.margin_rad < 1e-6  # both are at 90 degrees from up


def test_turning_towards_a_wall_reports_both_close_solutions() -> None:
    n = np.array([0.0, 0.0, 1.0])
    r = rot((0, 1, 0), 0.01)
    t = -r @ np.array([0.02, 0.0, 0.2])
    result = plane_normal(homography(r, t, n, 3.0), K, plane_pixels(n))
    assert result is not None and result.alternate_normal is not None
    truth = -(r @ n)
    errors = [
        math.degrees(math.acos(min(1.0, float(np.dot(v, truth)))))
        for v in (result.normal, result.alternate_normal)
    ]
    assert min(errors) < 1e-4  # one of the two is exact
    assert max(errors) < 7.0  # and both face the camera
    assert result.pitch_rad > math.radians(80)


def test_side_wall_is_not_taken_for_a_floor() -> None:
    # a facade 2 m to the right, parallel to the forward motion of a level camera
    n = np.array([1.0, 0.0, 0.0])
    t = np.array([0.0, 0.0, -0.3])
    result = plane_normal(homography(np.eye(3), t, n, 2.0), K, plane_pixels(n))
    assert result is not None
    up = np.array([0.0, -1.0, 0.0])
    assert abs(float(np.dot(result.normal, up))) < 0.2
    np.testing.assert_allclose(result.normal, (-1.0, 0.0, 0.0), atol=1e-6)


def test_prior_follows_the_previous_normal() -> None:
    # a facade: the two solutions are the facade and a normal near the direction of travel;
    # the prior decides which is reported
    n = np.array([1.0, 0.0, 0.0])
    t = np.array([0.0, 0.0, -0.3])
    h = homography(rot((0, 1, 0), 0.02), t, n, 2.0)
    pts = plane_pixels(n)
    facade = plane_normal(h, K, pts, prior_normal=(-1.0, 0.0, 0.0))
    other = plane_normal(h, K, pts, prior_normal=(0.0, 0.0, -1.0))
    assert facade is not None and other is not None
    assert facade.normal[0] < -0.99
    assert other.normal[0] > -0.9  # the second solution is a different plane


@pytest.mark.parametrize(
    "h",
    [
        np.eye(3),
        cv2.findHomography(  # a fit to 0.3 px of noise and no motion
            GRID.astype(np.float32),
            (GRID + np.random.default_rng(0).normal(0, 0.3, GRID.shape)).astype(np.float32),
            0,
        )[0],
        K @ rot((0.3, 1.0, 0.1), 0.03) @ np.linalg.inv(K),  # pure rotation: no parallax
        np.array([[1.0, 0.0, 0.7], [0.0, 1.0, -0.4], [0.0, 0.0, 1.0]]),  # sub-pixel shift
    ],
    ids=["identity", "noisy-identity", "pure-rotation", "subpixel-shift"],
)
def test_small_motion_gives_none(h: np.ndarray) -> None:
    pts = plane_pixels(np.array([0.0, 1.0, 0.0]))
    assert plane_normal(h, K, pts) is None
    assert plane_normal(h, K) is None


def test_tiny_translation_below_the_parallax_limit_gives_none() -> None:
    h, pts, _ = floor_case(math.radians(15), 0.0, 0.001, 0.0)
    assert plane_normal(h, K, pts) is None
    assert plane_normal(h, K, pts, min_parallax_px=0.1) is not None


@pytest.mark.parametrize(
    "h",
    [np.full((3, 3), np.nan), np.zeros((3, 3)), np.ones((2, 3))],
    ids=["nan", "singular", "shape"],
)
def test_degenerate_homography_gives_none(h: np.ndarray) -> None:
    assert plane_normal(h, K) is None


def test_points_where_no_solution_sees_the_plane_give_none() -> None:
    h, _, _ = floor_case(0.0, 0.0, 0.05, 0.0)
    above = plane_pixels(np.array([0.0, -1.0, 0.0]))  # only pixels above the horizon
    below = plane_pixels(np.array([0.0, 1.0, 0.0]))
    mixed = np.concatenate([above, below[: len(above) // 2]])
    result = plane_normal(h, K, mixed)
    assert result is None or result.normal[1] > -0.5  # never the floor, seen at sky pixels


def test_a_few_stray_points_beyond_the_horizon_are_tolerated() -> None:
    h, pts, truth = floor_case(math.radians(10), 0.0, 0.05, 0.0)
    sky = plane_pixels(-np.array([0.0, math.cos(0.17), math.sin(0.17)]))
    stray = sky[:: max(1, len(sky) * 6 // len(pts))][: len(pts) // 6]  # about 14 %
    result = plane_normal(h, K, np.concatenate([pts, stray]))
    assert result is not None
    np.testing.assert_allclose(result.normal, truth, atol=1e-6)


def test_fitted_homography_from_noisy_correspondences_stays_close() -> None:
    pitch = math.radians(25)
    h, pts, truth = floor_case(pitch, 0.0, 0.08, math.radians(1.0))
    rng = np.random.default_rng(4)
    src = pts.astype(np.float32)
    mapped = cv2.perspectiveTransform(src[None], h)[0]
    dst = (mapped + rng.normal(0.0, 0.2, mapped.shape)).astype(np.float32)
    fitted, _ = cv2.findHomography(src, dst, 0)
    result = plane_normal(fitted, K, pts)
    assert result is not None
    error_deg = math.degrees(math.acos(float(np.clip(np.dot(result.normal, truth), -1, 1))))
    assert error_deg < 3.0
    assert result.pitch_rad == pytest.approx(pitch, abs=math.radians(3.0))


def test_cv2_and_svd_decompositions_agree() -> None:
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(200):
        h, _, _ = floor_case(
            math.radians(rng.uniform(-10, 60)),
            math.radians(rng.uniform(-8, 8)),
            rng.uniform(0.01, 0.2),
            math.radians(rng.uniform(-5, 5)),
        )
        hn = np.linalg.inv(K) @ h @ K
        hn = hn * (1 + 1e-5 * rng.standard_normal((3, 3)))  # cv2 returns NaN on exact H
        hn /= np.linalg.svd(hn, compute_uv=False)[1]
        num, _, _, normals = cv2.decomposeHomographyMat(hn, np.eye(3))
        if not np.isfinite(np.asarray(normals)).all():
            continue
        ours = _decompose_svd(hn)
        assert ours is not None
        for r, t, n in ours:
            np.testing.assert_allclose(r + np.outer(t, n), hn, atol=1e-9)
        theirs = sorted(tuple(np.round(normals[i].ravel(), 4)) for i in range(num))
        assert sorted(tuple(np.round(n, 4)) for _, _, n in ours) == theirs
        checked += 1
    assert checked > 150


# --- CameraIntrinsics ---------------------------------------------------------------


def test_matrix() -> None:
    np.testing.assert_array_equal(K, [[500.0, 0.0, 319.5], [0.0, 520.0, 239.5], [0.0, 0.0, 1.0]])


def _dot_image(cam: CameraIntrinsics, point: np.ndarray) -> np.ndarray:
    """Return a float image with a smooth blob where ``point`` (camera frame) projects."""
    u, v = (cam.matrix() @ point)[:2] / point[2]
    ys, xs = np.mgrid[0 : cam.height_px, 0 : cam.width_px].astype(float)
    return np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * 6.0**2))


def _centroid(img: np.ndarray) -> tuple[float, float]:
    ys, xs = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(float)
    return float((xs * img).sum() / img.sum()), float((ys * img).sum() / img.sum())


@pytest.mark.parametrize("scale", [0.5, 0.37, 2.0])
def test_scaled_matches_cv2_resize(scale: float) -> None:
    point = np.array([0.3, -0.2, 2.0])
    img = _dot_image(CAM, point)
    size = (round(CAM.width_px * scale), round(CAM.height_px * scale))
    small = cv2.resize(img, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    cam = CAM.resized(*size)
    u, v = (cam.matrix() @ point)[:2] / point[2]
    cu, cv_ = _centroid(small)
    assert (cu, cv_) == pytest.approx((u, v), abs=0.05)
    assert cam.size == size


def test_cropped_and_for_processing() -> None:
    roi = (40, 100, 400, 300)
    crop = CAM.cropped(roi)
    assert (crop.cx_px, crop.cy_px, crop.width_px, crop.height_px) == (279.5, 139.5, 400, 300)
    proc = CAM.for_processing(roi, 0.5)
    assert proc.size == (200, 150)
    assert proc.fx_px == pytest.approx(250.0)
    assert proc.cx_px == pytest.approx((279.5 + 0.5) * 0.5 - 0.5)
    assert CAM.for_processing(None, 1.0) == CAM
    with pytest.raises(UsageError, match=r"does not fit the camera's 640x480 image"):
        CAM.cropped((600, 0, 100, 100))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fx_px": 0.0}, "focal length fx_px must be positive"),
        ({"fy_px": -3.0}, "focal length fy_px must be positive"),
        ({"cx_px": math.nan}, "cx_px must be a finite number"),
        ({"cy_px": math.inf}, "cy_px must be a finite number"),
        ({"width_px": 0}, "width_px must be a positive integer"),
        ({"height_px": 2.5}, "height_px must be a positive integer"),
    ],
)
def test_invalid_intrinsics_are_usage_errors(kwargs: dict[str, float], message: str) -> None:
    base = {"fx_px": 500.0, "fy_px": 500.0, "cx_px": 320.0, "cy_px": 240.0}
    sizes = {"width_px": 640, "height_px": 480}
    with pytest.raises(UsageError, match=message):
        CameraIntrinsics(**{**base, **sizes, **kwargs})  # type: ignore[arg-type]


# --- rendered frames: the normal of a fitted homography ---------------------------------


def _rendered_pair(env, step_m: float, turn_rad: float):  # type: ignore[no-untyped-def]
    """Render two frames of a forward step (and a turn); return them and the first's truth."""
    from vpcli.sim.maps import Pose
    from vpcli.sim.render import Renderer

    renderer = Renderer(env)
    s = env.start
    f0 = renderer.render(s)
    f1 = renderer.render(Pose(s.x_m + step_m, s.y_m, s.heading_rad + turn_rad))
    return f0, f1


def _fitted_normal(env, f0, f1, on_plane: np.ndarray):  # type: ignore[no-untyped-def]
    """Fit a homography to the DIS flow on the plane's pixels and return its normal."""
    from vpcli.sim.render import camera_intrinsics

    flow = cv2.DISOpticalFlow.create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(
        f0.image, f1.image, None
    )
    cam = env.camera
    ys, xs = np.mgrid[4 : cam.height_px - 4 : 6, 4 : cam.width_px - 4 : 6]
    keep = on_plane[ys, xs]
    pts = np.stack([xs[keep], ys[keep]], axis=1).astype(np.float32)
    dst = pts + flow[ys[keep], xs[keep]]
    h, inliers = cv2.findHomography(pts, dst, cv2.RANSAC, 0.5)
    k = camera_intrinsics(cam).matrix()
    return plane_normal(h, k, pts[inliers.ravel() > 0])


@pytest.mark.parametrize(("pitch_deg", "turn_rad"), [(28.0, 0.0), (15.0, 0.02), (40.0, -0.03)])
def test_rendered_floor_gives_the_camera_pitch(pitch_deg: float, turn_rad: float) -> None:
    from tests.test_sim_render import open_map

    env = open_map(size_m=40.0, mpp=0.1, pitch_deg=pitch_deg)
    f0, f1 = _rendered_pair(env, 0.06, turn_rad)
    floor = f0.floor_mask > 0
    floor[: int(floor.shape[0] * 0.45)] = False  # the near floor, where its flow is measured
    result = _fitted_normal(env, f0, f1, floor)
    assert result is not None
    assert math.degrees(result.pitch_rad) == pytest.approx(pitch_deg, abs=1.5)
    assert math.degrees(abs(result.roll_rad)) < 1.5
    up = math.degrees(math.acos(-result.normal[1] / np.linalg.norm(result.normal)))
    assert up == pytest.approx(pitch_deg, abs=1.5)


def test_rendered_wall_ahead_is_not_up() -> None:
    from tests.test_sim_render import wall_map

    env = wall_map(1.5, height_m=2.0)
    f0, f1 = _rendered_pair(env, 0.06, 0.0)
    result = _fitted_normal(env, f0, f1, f0.floor_mask == 0)
    assert result is not None and result.alternate_normal is not None
    phi = math.radians(env.camera.pitch_deg)
    truth = np.array([0.0, math.sin(phi), -math.cos(phi)])  # the wall faces the camera
    for normal in (result.normal, result.alternate_normal):
        assert normal[1] > 0.3  # both solutions are far from the up axis (0, -1, 0)
    # motion along the normal: the two solutions split about the truth; their mean is on it
    mean = np.add(result.normal, result.alternate_normal)
    mean /= np.linalg.norm(mean)
    assert math.degrees(math.acos(float(np.clip(mean @ truth, -1, 1)))) < 3.0
    assert result.separation_rad > math.radians(5)
    assert result.pitch_rad > math.radians(45)
