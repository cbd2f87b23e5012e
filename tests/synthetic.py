"""Synthetic ground truth for tests: textures, known plane motions, obstacle regions."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import PipelineParams
from vpcli.core.records import Status
from vpcli.sim.maps import CameraParams, EnvMap, Pose


def texture(height: int, width: int, *, seed: int = 0, blur_px: float = 1.5) -> np.ndarray:
    """Return a band-limited random texture, uint8, full contrast."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), blur_px)
    return cv2.normalize(noise, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def plane_motion(
    k: npt.NDArray[np.float64], t: npt.NDArray[np.float64], n: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Return the pixel homography K (I + t n^T) K^-1 of a plane (n scaled by 1 / its distance),
    normalised so that its last entry is 1."""
    m = k @ (np.eye(3) + np.outer(t, n)) @ np.linalg.inv(k)
    return np.asarray(m / m[2, 2], np.float64)


def homography_flow(
    matrix: npt.NDArray[np.float64], height: int, width: int
) -> npt.NDArray[np.float32]:
    """Return the exact dense flow (H, W, 2) of a 3x3 point motion."""
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    den = matrix[2, 0] * xs + matrix[2, 1] * ys + matrix[2, 2]
    x2 = (matrix[0, 0] * xs + matrix[0, 1] * ys + matrix[0, 2]) / den
    y2 = (matrix[1, 0] * xs + matrix[1, 1] * ys + matrix[1, 2]) / den
    return np.stack([x2 - xs, y2 - ys], axis=-1).astype(np.float32)


def forward_pair(
    *,
    width: int = 320,
    height: int = 240,
    shift_px: float = 3.0,
    obstacle: tuple[slice, slice] | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Two frames of a floor moving down the image (the robot driving forward).

    The floor texture moves by ``shift_px`` per frame with a slight expansion; the pixels
    of ``obstacle`` (row slice, column slice) show their own texture, fixed in the image,
    so its flow is zero where the floor's is not.
    """
    tex = texture(height * 2, width * 2, seed=seed)
    ox, oy = width // 2, height // 2
    move = np.array(
        [[1.01, 0, -0.01 * width / 2], [0, 1.01, shift_px - 0.01 * height / 2], [0, 0, 1]]
    )
    crop = np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1]], dtype=np.float64)
    a = cv2.warpPerspective(tex, crop, (width, height), flags=cv2.WARP_INVERSE_MAP)
    b = cv2.warpPerspective(
        tex, crop @ np.linalg.inv(move), (width, height), flags=cv2.WARP_INVERSE_MAP
    )
    if obstacle is not None:
        patch = texture(height, width, seed=seed + 1)
        a[obstacle] = patch[obstacle]
        b[obstacle] = patch[obstacle]
    return a, b


def wall_env(start_x_m: float) -> EnvMap:
    """Return a 10 m map with a 1 m high wall across it from x = 5 m on, robot at y = 5 m."""
    occ = np.zeros((200, 200), bool)
    occ[:, 100:] = True
    return EnvMap(
        name="wall",
        occupied=occ,
        metres_per_pixel=0.05,
        start=Pose(start_x_m, 5.0, 0.0),
        camera=CameraParams(),
        obstacle_height_m=1.0,
    )


def wall_approach(far_m: float, near_m: float, frames: int) -> list[Pose]:
    """Poses driving straight at the wall of ``wall_env``, the distance shrinking geometrically."""
    face = 5.0 - CameraParams().forward_offset_m
    return [
        Pose(face - far_m * (near_m / far_m) ** (k / (frames - 1)), 5.0, 0.0) for k in range(frames)
    ]


def floor_scores(
    params: PipelineParams, poses: list[Pose], *, intrinsics: bool
) -> list[tuple[Status, float, float]]:
    """Return (status, floor share of the view, IoU of the plane with the floor) per pair.

    The frames are rendered from ``wall_env(3.0)`` at the poses; with ``intrinsics`` the
    pipeline knows the simulator camera's.
    """
    from vpcli.core import Pipeline
    from vpcli.sim.render import Renderer, camera_intrinsics

    renderer = Renderer(wall_env(3.0))
    known = camera_intrinsics(renderer.camera) if intrinsics else None
    pipeline = Pipeline(params, layers=True, intrinsics=known)
    out = []
    for k, pose in enumerate(poses):
        frame = renderer.render(pose)
        r = pipeline.step(frame.image, frame_index=k, timestamp_ns=k * 100_000_000)
        if r is None:
            continue
        assert r.layers is not None
        plane = r.layers.dominant_plane > 0
        h, w = plane.shape
        truth = cv2.resize(frame.floor_mask, (w, h), interpolation=cv2.INTER_NEAREST) > 0
        iou = float((plane & truth).sum()) / max(1, int((plane | truth).sum()))
        out.append((r.status, float(truth.mean()), iou))
    return out
