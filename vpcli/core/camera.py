"""Pinhole camera intrinsics and the plane normal recovered from a plane homography.

Camera frame: x right, y down, z forward (OpenCV). Pixel coordinates put the centre of the
top-left pixel at (0, 0), as OpenCV and ROS ``camera_info`` do.

The normal rule (``plane_normal``)
-----------------------------------
A plane homography ``H`` maps pixels of frame t-1 to frame t. With intrinsics ``K``,
``K⁻¹ H K ∝ R + t nᵀ / d`` where ``(R, t)`` moves points of camera t-1 into camera t and
the plane is ``nᵀ X = d`` in camera t-1. ``cv2.decomposeHomographyMat`` returns up to four
``(R, t/d, n)``; they come in pairs ``(R, t, n)`` and ``(R, -t, -n)`` that give the same H.

1. **In front of the camera.** A plane is seen only at pixels ``p`` whose ray
   ``m = K⁻¹ p`` meets it at positive depth: ``nᵀ m > 0`` (OpenCV's sign, ``d > 0``).
   With the plane's pixels ``points_px`` (frame t-1), a solution is kept when it puts the
   plane in front at ``MIN_IN_FRONT`` (75 %) of them in frame t-1 and, with ``n_t = R n``, at
   their images under H in frame t, and camera t stays on the camera's side of the plane.
   This removes one of each pair and leaves one or two solutions. Without ``points_px``
   the sign cannot be known (a floor seen while driving forward and a ceiling seen while
   driving backward give the same H); then all four compete in step 2, which settles the
   sign by the prior.
2. **The most consistent normal.** Of two remaining solutions, the one whose normal is
   closest in angle to ``prior_normal`` is chosen: by default the camera's up axis
   ``(0, -1, 0)``; a caller following a plane in time passes the previous frame's normal.
   The other solution of a floor under horizontal motion has a normal near the direction
   of travel (horizontal), so the up axis tells them apart; a wall's two solutions are both
   far from up, and when the two are within ``TIE_RAD`` of each other in angle to the
   prior, the one with the smaller frame-to-frame rotation is chosen (the camera turns
   little between frames). ``margin_rad`` is the difference of the two angles and
   ``alternate_normal`` the other normal, so a caller can weigh an ambiguous result.
   When the camera moves along the normal (driving head-on at a wall) the two solutions
   coincide on exact data; under noise they split symmetrically about the true normal
   (``separation_rad`` apart, 10-50 degrees on rendered frames), so the chosen one can be
   off by half that, and the mean of the two is the better estimate. Under motion across
   the normal (a floor) the two are far apart and the choice is reliable.
3. **Enough parallax.** The normal is only defined by the translation part of the motion.
   ``parallax_px`` is the median, over the plane's pixels, of the flow that no pure
   rotation of the camera explains (a rotation fitted to the rays of the pixels and of
   their images). Below ``min_parallax_px`` (near-identity H, pure rotation, far
   background) the result is None: there a normal cannot be told from noise.

The returned normal is in camera frame t, unit length, and points from the plane towards
the camera (a floor below a level camera gives ``(0, -1, 0)``). ``pitch_rad`` is the angle
between the optical axis and the plane, ``asin(-n_z)``: positive when the axis points into
the plane (a camera looking down at the floor), 0 when parallel to it, pi/2 facing a wall
head-on. ``roll_rad = atan2(n_x, -n_y)`` is the image's rotation about the optical axis
relative to the plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.errors import UsageError

F64Array = npt.NDArray[np.float64]

UP: tuple[float, float, float] = (0.0, -1.0, 0.0)
"""The camera's up axis in the camera frame (y points down)."""

MIN_IN_FRONT = 0.75
"""Share of the plane's pixels at which a solution must put the plane in front.

Below 1 so that a few stray pixels in a fitted plane's inliers (far background beyond
its horizon) do not reject the true solution; above 1/2 so that pixels straddling a
plane's own horizon do."""

DEFAULT_MIN_PARALLAX_PX = 2.0
"""Translation-induced flow (pixels) below which ``plane_normal`` returns None."""

TIE_RAD = math.radians(10.0)
"""Two solutions this close in angle to the prior are told apart by their rotation."""

_DEFAULT_GRID = 9
"""Pixels per side of the grid standing in for the plane when no points are given."""


STANDARD_MODELS = ("", "plumb_bob", "rational_polynomial")
"""Distortion models OpenCV's standard lens model covers ("": unnamed, taken as plumb_bob)."""

FISHEYE_MODELS = ("equidistant", "fisheye")
"""Distortion models of OpenCV's fisheye lens model (four coefficients)."""

STANDARD_LENGTHS = (4, 5, 8, 12, 14)
"""Numbers of coefficients the standard model takes: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4
[τx τy]]]] (OpenCV's radial, tangential, thin prism and tilt terms)."""


def distortion_problem(coefficients: tuple[float, ...], model: str) -> str | None:
    """Return why the coefficients cannot be applied under the named model, or None.

    All zeros (or none) fit every model: a camera without distortion.
    """
    for v in coefficients:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return f"distortion coefficients must be finite numbers, not {v!r}"
    if not any(v != 0.0 for v in coefficients):
        return None
    n = len(coefficients)
    if model in FISHEYE_MODELS:
        if n != 4:
            return f"the {model} distortion model takes 4 coefficients (k1 k2 k3 k4), got {n}"
    elif model in STANDARD_MODELS:
        if n not in STANDARD_LENGTHS:
            return (
                f"{model or 'plumb_bob'} distortion takes 4, 5, 8, 12 or 14 coefficients "
                f"(k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]), got {n}"
            )
    else:
        known = ", ".join(m for m in (*STANDARD_MODELS, *FISHEYE_MODELS) if m)
        return f"distortion model {model!r} is not supported (known: {known})"
    return None


def check_distortion(coefficients: tuple[float, ...], model: str, where: str) -> None:
    """Raise UsageError unless the coefficients are finite and fit the named model."""
    problem = distortion_problem(coefficients, model)
    if problem is not None:
        hint = ""
        if problem.startswith("distortion model"):
            hint = "; give the intrinsics of the rectified images with --camera fx,fy,cx,cy instead"
        raise UsageError(f"{where}: {problem}{hint}")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels of an image of ``width_px`` x ``height_px``.

    ``distortion`` holds the lens distortion coefficients in OpenCV's order (ROS ``D``):
    k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, τx, τy]]]] for ``plumb_bob`` and
    ``rational_polynomial``, k1, k2, k3, k4 for ``equidistant`` (fisheye). They act on
    normalised coordinates, so cropping and resizing keep them. Empty or all zero: a
    pinhole camera.
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    distortion: tuple[float, ...] = ()
    distortion_model: str = ""

    def __post_init__(self) -> None:
        """Reject values no camera has: non-finite, non-positive focal lengths or size."""
        for name in ("fx_px", "fy_px", "cx_px", "cy_px"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UsageError(f"camera intrinsics: {name} must be a finite number, not {value}")
        for name in ("fx_px", "fy_px"):
            if getattr(self, name) <= 0:
                raise UsageError(
                    f"camera intrinsics: focal length {name} must be positive, "
                    f"not {getattr(self, name)}"
                )
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise UsageError(
                    f"camera intrinsics: {name} must be a positive integer, not {value}"
                )
        check_distortion(self.distortion, self.distortion_model, "camera intrinsics")

    @property
    def has_distortion(self) -> bool:
        """Return True when some distortion coefficient is not zero."""
        return any(v != 0.0 for v in self.distortion)

    @property
    def fisheye(self) -> bool:
        """Return True for the equidistant (fisheye) distortion model."""
        return self.distortion_model in FISHEYE_MODELS

    def undistorted(self) -> CameraIntrinsics:
        """Return the intrinsics of the rectified image: the same K, no distortion."""
        return replace(self, distortion=(), distortion_model="")

    @property
    def size(self) -> tuple[int, int]:
        """Return (width_px, height_px)."""
        return (self.width_px, self.height_px)

    def matrix(self) -> F64Array:
        """Return the 3x3 camera matrix K."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]],
            dtype=np.float64,
        )

    def scaled(self, sx: float, sy: float) -> CameraIntrinsics:
        """Return the intrinsics of the image resized by (sx, sy), as cv2.resize maps pixels.

        Pixel centres map as ``x' = (x + 0.5) * sx - 0.5``; the size is rounded.
        """
        if not (sx > 0 and sy > 0 and math.isfinite(sx) and math.isfinite(sy)):
            raise UsageError(f"camera intrinsics: scale factors must be positive, not {sx}, {sy}")
        return replace(
            self,
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=(self.cx_px + 0.5) * sx - 0.5,
            cy_px=(self.cy_px + 0.5) * sy - 0.5,
            width_px=max(1, round(self.width_px * sx)),
            height_px=max(1, round(self.height_px * sy)),
        )

    def resized(self, width_px: int, height_px: int) -> CameraIntrinsics:
        """Return the intrinsics of the image resized to exactly ``width_px`` x ``height_px``."""
        out = self.scaled(width_px / self.width_px, height_px / self.height_px)
        return replace(out, width_px=width_px, height_px=height_px)

    def cropped(self, roi_px: tuple[int, int, int, int]) -> CameraIntrinsics:
        """Return the intrinsics of the region ``(x, y, width, height)`` cut from the image."""
        x, y, w, h = roi_px
        if x < 0 or y < 0 or w <= 0 or h <= 0 or x + w > self.width_px or y + h > self.height_px:
            raise UsageError(
                f"region of interest x={x} y={y} w={w} h={h} does not fit the camera's "
                f"{self.width_px}x{self.height_px} image"
            )
        return replace(self, cx_px=self.cx_px - x, cy_px=self.cy_px - y, width_px=w, height_px=h)

    def for_processing(
        self, roi_px: tuple[int, int, int, int] | None, scale: float
    ) -> CameraIntrinsics:
        """Return the intrinsics of the processed image: ROI crop, then the pipeline's resize."""
        out = self.cropped(roi_px) if roi_px is not None else self
        if scale == 1.0:
            return out
        w, h = out.size
        return out.resized(max(8, round(w * scale)), max(8, round(h * scale)))


@dataclass(frozen=True)
class PlaneNormal:
    """A plane's normal recovered from its homography, and the camera's pose against it."""

    normal: tuple[float, float, float]
    """Unit normal in camera frame t, pointing from the plane towards the camera."""
    pitch_rad: float
    """Angle between optical axis and plane; positive when the axis points into the plane."""
    roll_rad: float
    """Rotation of the image about the optical axis relative to the plane."""
    rotation_rad: float
    """Angle of the frame-to-frame rotation of the chosen solution."""
    translation_per_distance: tuple[float, float, float]
    """Camera translation t/d (in camera t) over the distance d of the plane from camera t-1."""
    parallax_px: float
    """Median flow over the plane's pixels not explained by the rotation alone."""
    margin_rad: float
    """Difference of the two solutions' angles to the prior (pi: only one solution)."""
    alternate_normal: tuple[float, float, float] | None
    """The other solution's normal (same convention), None when only one is left."""

    @property
    def separation_rad(self) -> float:
        """Return the angle between the two solutions' normals (0 with only one)."""
        if self.alternate_normal is None:
            return 0.0
        return _angle(np.asarray(self.normal), np.asarray(self.alternate_normal))


def plane_normal(
    homography: npt.ArrayLike,
    camera_matrix: npt.ArrayLike,
    points_px: npt.ArrayLike | None = None,
    *,
    prior_normal: npt.ArrayLike = UP,
    min_parallax_px: float = DEFAULT_MIN_PARALLAX_PX,
) -> PlaneNormal | None:
    """Return the plane's normal and the camera pitch from a plane homography, or None.

    ``homography`` maps pixels of t-1 to t; ``points_px`` (N, 2) are pixels of t-1 on the
    plane. None when the homography is degenerate, no solution puts the plane in front of
    the camera, or the parallax is below ``min_parallax_px`` (see the module's rule).
    """
    h = np.asarray(homography, dtype=np.float64)
    k = np.asarray(camera_matrix, dtype=np.float64)
    if h.shape != (3, 3) or k.shape != (3, 3) or not np.isfinite(h).all():
        return None
    if abs(float(np.linalg.det(h))) < 1e-12:
        return None
    given = points_px is not None
    pts = _plane_points(k, points_px)
    if len(pts) == 0:
        return None
    k_inv = np.asarray(np.linalg.inv(k), np.float64)
    solutions = _decompose(k_inv @ h @ k)
    if solutions is None:
        return None
    rays0 = _rays(k_inv, pts)
    mapped = _apply(h, pts)
    if mapped is None:  # a plane pixel maps to infinity: not a plane seen in both frames
        return None
    rays1 = _rays(k_inv, mapped)
    parallax = _parallax_px(k, pts, mapped) if len(pts) >= 3 else 0.0
    if not math.isfinite(parallax) or parallax < min_parallax_px:
        return None
    prior = _unit(np.asarray(prior_normal, dtype=np.float64))
    candidates: list[_Candidate] = []
    for r, t, n in solutions:
        n_t = r @ n
        d_t = 1.0 + float(n_t @ t)  # distance of the plane from camera t, in units of d
        if d_t <= 0:
            continue
        if given:
            before = float(np.mean(rays0 @ n > 0))
            after = float(np.mean(rays1 @ n_t > 0))
            if before < MIN_IN_FRONT or after < MIN_IN_FRONT:
                continue
        rotation = float(np.linalg.norm(cv2.Rodrigues(r)[0]))
        candidates.append(_Candidate(_angle(-n_t, prior), rotation, r, t, -n_t))
    if not candidates:
        return None
    chosen, other = _choose(candidates)
    normal = chosen.normal
    return PlaneNormal(
        normal=_tuple3(normal),
        pitch_rad=float(math.asin(float(np.clip(-normal[2], -1.0, 1.0)))),
        roll_rad=float(math.atan2(float(normal[0]), float(-normal[1]))),
        rotation_rad=chosen.rotation_rad,
        translation_per_distance=_tuple3(chosen.translation),
        parallax_px=parallax,
        margin_rad=abs(other.angle_rad - chosen.angle_rad) if other else math.pi,
        alternate_normal=_tuple3(other.normal) if other else None,
    )


@dataclass(frozen=True)
class _Candidate:
    """One solution of the decomposition that passed the visibility test."""

    angle_rad: float
    rotation_rad: float
    rotation: F64Array
    translation: F64Array
    normal: F64Array


def _choose(candidates: list[_Candidate]) -> tuple[_Candidate, _Candidate | None]:
    """Return the chosen solution and the best other one (another rotation), by the rule."""
    ranked = sorted(candidates, key=lambda c: c.angle_rad)
    best = ranked[0]
    others = [c for c in ranked[1:] if not np.allclose(c.rotation, best.rotation, atol=1e-9)]
    if not others:
        return best, None
    other = others[0]
    if other.angle_rad - best.angle_rad < TIE_RAD and other.rotation_rad < best.rotation_rad:
        return other, best
    return best, other


def _tuple3(v: F64Array) -> tuple[float, float, float]:
    """Return a 3-vector as a tuple of floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


Solution = tuple[F64Array, F64Array, F64Array]
"""(R, t/d, n) of a plane homography in normalised coordinates: H ∝ R + t nᵀ."""


def _decompose(h_norm: F64Array) -> list[Solution] | None:
    """Return the four (R, t/d, n) of a homography in normalised coordinates, or None.

    cv2.decomposeHomographyMat first; when one of its solutions is not finite or does not
    recompose H (it returns NaN for two thirds of exact synthetic homographies and ~4 % at
    1e-6 relative noise), the SVD method of Ma, Soatto, Košecká and Sastry instead.
    """
    sv = np.linalg.svd(h_norm, compute_uv=False)
    if not np.isfinite(sv).all() or sv[1] <= 0:
        return None
    target = h_norm / sv[1]
    if np.linalg.det(target) < 0:  # det(R + t nᵀ) = d_t / d > 0
        target = -target
    num, rotations, translations, normals = cv2.decomposeHomographyMat(target, np.eye(3))
    cv_solutions = [
        (
            np.asarray(rotations[i], np.float64),
            np.asarray(translations[i], np.float64).reshape(3),
            np.asarray(normals[i], np.float64).reshape(3),
        )
        for i in range(num)
    ]
    if cv_solutions and all(_recomposes(sol, target) for sol in cv_solutions):
        return cv_solutions
    return _decompose_svd(target)


def _recomposes(solution: Solution, target: F64Array) -> bool:
    """Return whether R + t nᵀ is finite and equals the normalised homography."""
    r, t, n = solution
    rebuilt = r + np.outer(t, n)
    return bool(np.isfinite(rebuilt).all() and np.allclose(rebuilt, target, atol=1e-6))


def _decompose_svd(h: F64Array) -> list[Solution] | None:
    """Return the four solutions of H = R + t nᵀ (σ₂(H) = 1, det > 0) by the SVD of HᵀH.

    Ma, Soatto, Košecká, Sastry, "An Invitation to 3-D Vision", section 5.3.3. None when
    σ₁ = σ₃ (a pure rotation: the plane is not defined).
    """
    _, s2, vt = np.linalg.svd(h.T @ h)
    v = vt.T
    if np.linalg.det(v) < 0:
        v = -v
    s1, s3 = float(s2[0]), float(s2[2])
    spread = s1 - s3
    if spread < 1e-12:
        return None
    a = math.sqrt(max(0.0, 1.0 - s3))
    b = math.sqrt(max(0.0, s1 - 1.0))
    v1, v2, v3 = v[:, 0], v[:, 1], v[:, 2]
    out: list[Solution] = []
    for u in ((a * v1 + b * v3) / math.sqrt(spread), (a * v1 - b * v3) / math.sqrt(spread)):
        basis = np.stack([v2, u, np.cross(v2, u)], axis=1)
        hv2, hu = h @ v2, h @ u
        image = np.stack([hv2, hu, np.cross(hv2, hu)], axis=1)
        r = image @ basis.T
        n = np.cross(v2, u)
        t = (h - r) @ n
        out.extend([(r, t, n), (r, -t, -n)])
    return out


def _plane_points(k: F64Array, points_px: npt.ArrayLike | None) -> F64Array:
    """Return the plane's pixels (N, 2), or a grid over the image the camera matrix implies."""
    if points_px is not None:
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        return pts[np.isfinite(pts).all(axis=1)]
    w, hgt = 2.0 * (k[0, 2] + 0.5), 2.0 * (k[1, 2] + 0.5)
    xs = np.linspace(0.0, w - 1.0, _DEFAULT_GRID)
    ys = np.linspace(0.0, hgt - 1.0, _DEFAULT_GRID)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def _rays(k_inv: F64Array, pts: F64Array) -> F64Array:
    """Return the viewing rays K⁻¹ (x, y, 1) of pixels, (N, 3)."""
    homog = np.concatenate([pts, np.ones((len(pts), 1))], axis=1)
    return np.asarray(homog @ k_inv.T, np.float64)


def _apply(h: F64Array, pts: F64Array) -> F64Array | None:
    """Return H applied to pixels, or None when a pixel maps to infinity."""
    homog = np.concatenate([pts, np.ones((len(pts), 1))], axis=1) @ h.T
    w = homog[:, 2:3]
    if not bool(np.all(np.abs(w) > 1e-12)):
        return None
    return np.asarray(homog[:, :2] / w, np.float64)


def _parallax_px(k: F64Array, pts: F64Array, mapped: F64Array) -> float:
    """Return the median flow (pixels) that no pure rotation of the camera explains.

    The rotation is fitted to the viewing rays of the pixels and of their images under H
    (Kabsch); a pure rotation or a near-identity H leaves a residual near 0.
    """
    k_inv = np.asarray(np.linalg.inv(k), np.float64)
    rays0 = _rays(k_inv, pts)
    rays1 = _rays(k_inv, mapped)
    rays0 /= np.linalg.norm(rays0, axis=1, keepdims=True)
    rays1 /= np.linalg.norm(rays1, axis=1, keepdims=True)
    u, _, vt = np.linalg.svd(rays1.T @ rays0)
    fix = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    r = u @ fix @ vt
    rotated = _apply(k @ r @ k_inv, pts)
    if rotated is None:
        return math.inf
    return float(np.median(np.linalg.norm(mapped - rotated, axis=1)))


def _unit(v: F64Array) -> F64Array:
    """Return v scaled to unit length (v itself when zero)."""
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 0 else v


def _angle(a: F64Array, b: F64Array) -> float:
    """Return the angle between two unit vectors."""
    return float(math.acos(float(np.clip(a @ b, -1.0, 1.0))))
