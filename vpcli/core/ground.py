"""Choosing the ground among several planar-motion candidates, and the ground's horizon.

The paper's dominant plane is the largest planar region. On real footage that is often not
the floor: the sky and far background move like a plane at infinity, a facade is a plane.
Here several candidates are fitted per frame (from the ground region in front of the robot,
from the previous frame's ground, and by robust fits one after another on the samples that
are left) and the ground is chosen by evidence:

- **ground region**: the share of the trusted samples in the region where the robot's floor
  must be (a band at the bottom centre) that a candidate explains;
- **continuity**: the previous ground predicts the current one (constant velocity); a
  candidate that agrees with it gets a bonus, and the prediction is a candidate itself;
- **horizon of the homography**: the vertex of the candidate's vertical flow (horizon_row)
  estimates its horizon without intrinsics; a candidate whose whole ground region lies
  beyond it is not the ground, nor one without evidence in the region whose horizon
  crosses it;
- **normal**: from the decomposition of the homography (intrinsics given, or nominal ones)
  the ground's normal lies near the camera's down axis; with nominal intrinsics only its
  lateral part is checked (a facade beside the road is not ground), with given intrinsics
  its whole tilt (a wall ahead is not ground either);
- **telling inliers**: rows above the highest trusted inlier whose planar flow less the
  camera's rotation (parallax_px) is large enough to tell planes apart (``min_parallax_px``;
  in a turn every pixel moves, near or far) and is connected to the ground region
  (connected_top) are not ground: far objects near the focus of expansion pass any
  tolerance test. This is the horizon the pipeline cuts at.

Of candidates with about the same region support (within TIE_SUPPORT_STEP) the one that
fits the region tightest is the ground (``tie_break``): one that also explains a wall ahead
explains more of the view but fits the floor worse. Another planar motion in view, the
rival, takes the pixels it explains clearly better (``core/rival.py``).

All homographies here map the pixels of the frame the flow starts from (frame t for the
backward flow, the default) to the other frame.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import GroundParams, PlaneParams
from vpcli.core.numeric import length, median
from vpcli.core.plane import fit_planar_motion, least_squares_homography
from vpcli.core.records import FloatArray, PlaneFit

F64 = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

SETTLED_SUPPORT = 0.7
"""A valid candidate that continues the prior and explains this share of the region ends the
search: the sequential robust fits are skipped (they cost most of the time of a frame)."""

TIE_SUPPORT_STEP = 0.05
"""Region supports (with the continuity bonus) are compared in steps of this size; within
one step the tie is broken by ``GroundParams.tie_break``."""

MIN_REGION_SAMPLES = 8
"""Fewer trusted samples than this in the ground region are no evidence for or against."""

NOMINAL_FOCAL_PER_WIDTH = 0.9
"""Focal length (pixels per image width) assumed when no intrinsics are given (about 58 deg)."""


@dataclass(frozen=True)
class Samples:
    """Flow correspondences on a grid of the current frame: pixel, where it came from, flags."""

    src: FloatArray
    """(N, 2) pixels of frame t."""
    dst: FloatArray
    """(N, 2) where they were in frame t-1."""
    trusted: BoolArray
    """(N,) the flow there is trusted (consistent and textured)."""
    region: BoolArray
    """(N,) inside the ground region."""
    _residuals: dict[bytes, tuple[FloatArray, FloatArray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def residual(self, matrix: F64) -> tuple[FloatArray, FloatArray]:
        """Return :func:`planar_residual` of a motion at every sample, read-only.

        Kept per motion: the candidates' growth and scoring, the rival and its test ask for
        the residuals of the same motions again. A subset of the samples gets the same
        values indexed (the residual of a sample does not depend on the others).
        """
        key = np.asarray(matrix, np.float64).tobytes()
        found = self._residuals.get(key)
        if found is None:
            res, mag = planar_residual(matrix, self.src, self.dst)
            res.flags.writeable = False
            mag.flags.writeable = False
            found = self._residuals[key] = (res, mag)
        return found


@dataclass(frozen=True)
class Candidate:
    """One planar-motion hypothesis and the evidence for it being the ground."""

    fit: PlaneFit
    origin: str
    """'region', 'prior', 'prior-fit', 'sequential' or 'region-only' (ground.region_fallback)."""
    region_support: float
    region_samples: int
    """How many trusted samples the ground region holds (0: no evidence there)."""
    inlier_share: float
    agrees_with_prior: bool
    horizon_row_px: float | None
    """The plane's horizon from its homography (see horizon_row)."""
    top_row_px: float | None
    """The top of the plane's telling inliers: trusted, and moving enough to tell planes apart."""
    normal: F64 | None
    valid: bool
    reason: str = ""
    region_residual_px: float = math.inf
    """The median flow residual on the region's trusted samples (inf without them)."""
    region_parallax_px: float = 0.0
    """The median translational parallax of the region's trusted inliers (0 without them)."""


def nominal_camera(shape: tuple[int, int]) -> F64:
    """Return a nominal camera matrix: principal point at the centre, focal 0.9 widths."""
    h, w = shape
    f = NOMINAL_FOCAL_PER_WIDTH * w
    return np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])


def planar_residual(matrix: F64, src: FloatArray, dst: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return (|measured - planar| displacement, |planar| displacement) at sample points."""
    # per coordinate, in float64: a third of the cost of stacking the points for a product
    (a, b, c), (d, e, f), (g, k, m) = np.asarray(matrix, np.float64).tolist()
    x, y = src[:, 0].astype(np.float64), src[:, 1].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.divide(1.0, g * x + k * y + m)
        px = (a * x + b * y + c) * inv
        py = (d * x + e * y + f) * inv
    res = length(dst[:, 0] - px, dst[:, 1] - py)
    mag = length(px - x, py - y)
    return _float32(res, nan=np.inf), _float32(mag, nan=0.0)


def _float32(values: npt.NDArray[np.float64], *, nan: float) -> FloatArray:
    """Return ``np.nan_to_num(values, nan=nan).astype(np.float32)``, at a fraction of its cost.

    Its +inf becomes the largest float64 there, which is +inf in float32 as it is here.
    """
    out = values.astype(np.float32)
    out[np.isnan(out)] = nan
    return out


def inliers_of(
    matrix: F64, samples: Samples, *, tolerance_px: float, tolerance_rel: float
) -> BoolArray:
    """Return which samples agree with a planar motion within the plane test's tolerance."""
    res, mag = samples.residual(matrix)
    return np.asarray(res < tolerance_px + tolerance_rel * mag)


def refit(samples: Samples, keep: BoolArray, plane: PlaneParams) -> F64 | None:
    """Return the least-squares homography (or affine motion) on the given samples, or None."""
    src, dst = samples.src[keep], samples.dst[keep]
    if len(src) < 8:
        return None
    if plane.model == "affine":
        m, _ = cv2.estimateAffine2D(src, dst, method=cv2.LMEDS)
        if m is None:
            return None
        out = np.eye(3)
        out[:2] = m
        return out
    return least_squares_homography(src, dst)


def horizon_and_normal(
    matrix: F64, camera: F64, points: FloatArray
) -> tuple[F64 | None, F64 | None, F64 | None]:
    """Return the plane's vanishing line (a, b, c), normal and the camera's rotation.

    The line is scaled so that a x + b y + c is the signed distance in pixels, positive on
    the side where the plane is seen (the side of most of ``points``, the plane's inlier
    pixels). The normal is in the camera frame (x right, y down, z forward), pointing from
    the camera to the plane. Of the decompositions (``cv2.decomposeHomographyMat``) those
    that put most of the points behind the camera are dropped, and of the rest the one whose
    normal is nearest the camera's down axis is taken; the rotation is that solution's.
    None when the motion is too small to decompose.
    """
    det = float(np.linalg.det(matrix))
    if not math.isfinite(det) or det <= 0.0:
        return None, None, None
    unit = matrix / np.cbrt(det)
    if np.abs(unit - np.eye(3)).max() < 1e-6:
        return None, None, None
    try:
        _, rotations, _ts, normals = cv2.decomposeHomographyMat(unit, camera)
    except cv2.error:
        return None, None, None
    k_inv = np.linalg.inv(camera)
    pts = np.concatenate([points.astype(np.float64), np.ones((len(points), 1))], axis=1)
    best: tuple[float, F64, F64, F64] | None = None
    for r, n in zip(rotations, normals, strict=True):
        normal = np.asarray(n, np.float64).reshape(3)
        rotation = np.asarray(r, np.float64)
        if not (np.all(np.isfinite(normal)) and np.all(np.isfinite(rotation))):
            continue  # OpenCV returns NaN for some exact inputs
        line = k_inv.T @ normal  # in the image the homography maps from
        if len(pts) and float(np.mean(pts @ line > 0)) < 0.5:
            continue
        down = normal[1]
        if best is None or down > best[0]:
            best = (down, line, normal, rotation)
    if best is None:
        return None, None, None
    _, line, normal, rotation = best
    norm = math.hypot(line[0], line[1])
    # a pure rotation's normal is zero (kept only when no points are given): it stays NaN,
    # as before, without the warning (the closed-loop figures of docs/simulate.md)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit_normal = normal / np.linalg.norm(normal)
    if norm == 0.0 or not math.isfinite(norm):
        return None, unit_normal, rotation
    return line / norm, unit_normal, rotation


def parallax_px(matrix: F64, camera: F64, rotation: F64, points: FloatArray) -> FloatArray:
    """Return the translational part of a planar motion at the points, in pixels.

    The plane's flow less the flow the camera's rotation alone would give (the homography
    of the plane at infinity, K R K^-1): only this part tells a plane from what lies in
    front of or behind it. A turn moves every pixel, near or far, by about the same amount.
    """
    at_infinity = camera @ rotation @ np.linalg.inv(camera)
    moved = _apply(matrix, points)
    turned = _apply(at_infinity, points)
    out = np.hypot(*(moved - turned).T)
    return np.asarray(np.nan_to_num(out, nan=0.0, posinf=0.0), np.float32)


def horizon_row(matrix: F64, *, column_px: float, centre_row_px: float) -> float | None:
    """Return the image row of the plane's horizon on a column, from its homography alone.

    Along a column x the plane's vertical flow is u(y) = (a y + b) / (c y + d) - y. Moving
    parallel to the plane, the focus of expansion lies on the plane's horizon, where the
    flow's translational part vanishes to second order: the horizon is the vertex of u(y),
    where u'(y) = (ad - bc) / (cy + d)^2 - 1 = 0. A rotation adds a nearly constant flow and
    moves the vertex little (a yaw of 0.03 rad a frame by about 1 px at the centre column), so
    no intrinsics are needed. Of the two roots the one nearer the image centre is taken;
    None for an affine motion or when u has no vertex (a wall, no motion).
    """
    a = matrix[1, 1]
    b = matrix[1, 0] * column_px + matrix[1, 2]
    c = matrix[2, 1]
    d = matrix[2, 0] * column_px + matrix[2, 2]
    disc = a * d - b * c
    if abs(c) < 1e-12 or not disc > 0.0 or not math.isfinite(disc):
        return None
    roots = [(sign * math.sqrt(disc) - d) / c for sign in (1.0, -1.0)]
    return float(min(roots, key=lambda y: abs(y - centre_row_px)))


def region_mask(points: FloatArray, shape: tuple[int, int], region: tuple[float, ...]) -> BoolArray:
    """Return which points lie in the ground region (x0, x1, y0, y1 as image fractions)."""
    h, w = shape
    x0, x1, y0, y1 = region
    x, y = points[:, 0], points[:, 1]
    return np.asarray((x >= x0 * w) & (x <= x1 * w) & (y >= y0 * h) & (y <= y1 * h))


def _support(
    matrix: F64, samples: Samples, plane: PlaneParams, tolerance_px: float
) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray, float, float]:
    """Return a motion's residuals, planar flows, trusted inliers, the region's trusted
    samples, the share of those it explains and the share of all trusted samples."""
    res, mag = samples.residual(matrix)
    good = (res < tolerance_px + plane.tolerance_rel * mag) & samples.trusted
    region = samples.region & samples.trusted
    n_region = int(region.sum())
    support = float((good & region).sum()) / n_region if n_region else 0.0
    share = float(good.sum()) / max(1, int(samples.trusted.sum()))
    return res, mag, good, region, support, share


def _evaluate(
    matrix: F64,
    origin: str,
    samples: Samples,
    *,
    plane: PlaneParams,
    ground: GroundParams,
    tolerance_px: float,
    camera: F64,
    prior: F64 | None,
    has_intrinsics: bool,
) -> Candidate:
    """Score one candidate: region support, agreement with the prior, horizon and normal."""
    res, mag, good, region, support, share = _support(matrix, samples, plane, tolerance_px)
    n_region = int(region.sum())
    scale = tolerance_px / plane.tolerance_px if plane.tolerance_px > 0 else 1.0
    in_region = good & samples.region
    normal = rotation = None
    if ground.normal or ground.translational_parallax:
        _, normal, rotation = horizon_and_normal(matrix, camera, samples.src[good])
    moving = mag
    if ground.translational_parallax and rotation is not None:
        moving = parallax_px(matrix, camera, rotation, samples.src)
    region_flow = median(moving[in_region]) if bool(in_region.any()) else 0.0
    least = max(ground.min_parallax_px * scale, ground.min_parallax_rel * region_flow)
    telling = good & (moving >= least)
    top = connected_top(
        samples.src[telling, 1], start_px=float(samples.src[samples.region, 1].min(initial=np.inf))
    )
    agrees = origin == "prior"  # the prediction itself, refitted
    if prior is not None and ground.continuity and n_region and not agrees:
        pts = samples.src[region]
        now, _ = planar_residual(matrix, pts, _apply(prior, pts))
        _, mag_prior = planar_residual(prior, pts, pts)
        # compared in float32, the precision of the residuals
        now_px, prior_px = np.float32(median(now)), np.float32(median(mag_prior))
        agrees = bool(now_px < ground.continuity_tolerance_rel * prior_px + 1.0)
    row = None
    valid, reason = True, ""
    if ground.horizon:
        row = horizon_row(matrix, column_px=camera[0, 2], centre_row_px=camera[1, 2])
        height = 2.0 * camera[1, 2] + 1.0
        if row is not None and 0.0 <= row <= height and n_region:
            # the vertex is a weak estimate (see horizon_row): only a region wholly beyond it
            # rules a candidate out
            below = samples.src[samples.region][:, 1] > row
            if float(np.mean(below)) < 0.1:
                valid, reason = False, "ground region beyond its horizon"
        if (
            valid
            and row is not None
            and n_region < MIN_REGION_SAMPLES
            and ground.region[2] * height <= row <= height
        ):
            # without evidence in the region, a horizon that crosses it: the floor seen there
            # lies below its own horizon (OpenBot at every 2nd frame, docs/method.md step 1)
            valid, reason = False, "horizon across the ground region, no evidence there"
    if valid and ground.normal and normal is not None:
        if has_intrinsics:
            tilt = math.degrees(math.acos(min(1.0, abs(float(normal[1])))))
            most = ground.max_tilt_deg
        else:  # a nominal camera gives the normal's lateral part, not its pitch
            tilt = math.degrees(math.asin(min(1.0, abs(float(normal[0])))))
            most = ground.max_lateral_tilt_deg
        if tilt > most:
            valid, reason = False, f"normal {tilt:.0f} deg from the camera's down axis"
    fit = PlaneFit(matrix=matrix, model=plane.model, inlier_fraction=share)
    residual = median(res[region]) if n_region else math.inf
    return Candidate(
        fit,
        origin,
        support,
        n_region,
        share,
        agrees,
        row,
        top,
        normal,
        valid,
        reason,
        residual,
        region_flow,
    )


def _region_summary(
    matrix: F64,
    samples: Samples,
    *,
    plane: PlaneParams,
    ground: GroundParams,
    tolerance_px: float,
    camera: F64,
) -> Candidate:
    """Score only what the rival needs of a fit: region support, residual and horizon.

    The same values as ``_evaluate``'s, without its normal, parallax and checks (not valid).
    """
    res, _, _, region, support, share = _support(matrix, samples, plane, tolerance_px)
    n_region = int(region.sum())
    row = None
    if ground.horizon:
        row = horizon_row(matrix, column_px=camera[0, 2], centre_row_px=camera[1, 2])
    residual = median(res[region]) if n_region else math.inf
    fit = PlaneFit(matrix=matrix, model=plane.model, inlier_fraction=share)
    return Candidate(
        fit, "region", support, n_region, share, False, row, None, None, False, "", residual
    )


def connected_top(rows_px: FloatArray, *, start_px: float, max_gap_rows: int = 2) -> float | None:
    """Return the highest sample row reached from ``start_px`` upwards without a long gap.

    ``rows_px`` are the rows of the telling inliers (on the sampling grid, so they take few
    distinct values). Walking up from the top of the ground region, a row with at least two
    inliers continues the ground; more than ``max_gap_rows`` grid rows without end it, so a
    wall or a facade that happens to agree far above the floor, across a band that does not,
    does not lift the horizon. None without telling inliers at or above ``start_px`` (the
    far ground moves too little to tell: no evidence of where it ends).
    """
    if len(rows_px) < 10 or not math.isfinite(start_px):
        return None
    values, counts = np.unique(rows_px, return_counts=True)
    supported = values[counts >= 2]
    if len(supported) == 0:
        return None
    steps = np.diff(values)
    step = median(steps) if len(steps) else 1.0
    top: float | None = None
    for row in sorted(supported, reverse=True):
        if row > start_px:
            top = float(row)
            continue
        if top is not None and top - row > (max_gap_rows + 1) * step:
            break
        top = float(row)
    if top is None or top > start_px:
        return None  # nothing telling above the ground region: no evidence where it ends
    return top


def _apply(matrix: F64, pts: FloatArray) -> FloatArray:
    """Return the points mapped by a homography."""
    p = np.concatenate([pts.astype(np.float64), np.ones((len(pts), 1))], axis=1) @ matrix.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(p[:, :2] / p[:, 2:3], np.float32)


def candidates(
    samples: Samples,
    *,
    plane: PlaneParams,
    ground: GroundParams,
    tolerance_px: float,
    threshold_px: float,
    camera: F64,
    prior: F64 | None,
    has_intrinsics: bool,
    apart: Callable[[Candidate], BoolArray | None] | None = None,
) -> list[Candidate]:
    """Fit the candidates: from the ground region, from the prior, and one after another.

    ``apart`` (``ground.rival_first``): given the region's own fit, the trusted samples the
    region's and the prior's candidates may grow onto (None: every trusted sample).
    """
    out: list[Candidate] = []
    common = {
        "plane": plane,
        "ground": ground,
        "tolerance_px": tolerance_px,
        "camera": camera,
        "prior": prior,
        "has_intrinsics": has_intrinsics,
    }

    fits: dict[bytes, F64 | None] = {}

    def grow(matrix: F64, within: BoolArray | None = None) -> F64:
        """Refit on every trusted sample the motion explains (of ``within`` only), twice.

        The fits are kept by the set of samples they were made on: the region's and the
        prior's candidates often grow to the same set, and a set that did not change in the
        second round gives the same fit again.
        """
        among = samples.trusted if within is None else within
        for _ in range(2):
            keep = among & inliers_of(
                matrix, samples, tolerance_px=tolerance_px, tolerance_rel=plane.tolerance_rel
            )
            key = keep.tobytes()
            if key not in fits:
                fits[key] = refit(samples, keep, plane)
            fitted = fits[key]
            if fitted is not None:
                matrix = fitted
        return matrix

    scored: dict[bytes, Candidate] = {}

    def evaluate(matrix: F64, origin: str) -> Candidate:
        """Score a candidate; a motion already scored differs in its origin and agreement only.

        The region's and the prior's candidates often grow to the same fit.
        """
        key = matrix.tobytes()
        seen = scored.get(key)
        if seen is not None and (origin == "prior" or seen.origin != "prior"):
            agrees = True if origin == "prior" else seen.agrees_with_prior
            return dataclasses.replace(seen, origin=origin, agrees_with_prior=agrees)
        found = _evaluate(matrix, origin, samples, **common)  # type: ignore[arg-type]
        scored[key] = found
        return found

    trusted = samples.trusted
    region_fit: F64 | None = None
    within: BoolArray | None = None
    if ground.use_region:
        sel = trusted & samples.region
        if int(sel.sum()) >= 8:
            fit = fit_planar_motion(
                samples.src[sel], samples.dst[sel], plane, threshold_px=threshold_px
            )
            if fit is not None:
                region_fit = fit.matrix
                if apart is not None:
                    # a wall ahead near its foot moves like the floor within the tolerance:
                    # grown onto it, the floor's fit becomes a compromise of the two planes.
                    # Only a region fit that explains most of the region is the floor's: a
                    # poor one (large motion) lost most of its samples to any rival
                    raw = _region_summary(
                        fit.matrix,
                        samples,
                        plane=plane,
                        ground=ground,
                        tolerance_px=tolerance_px,
                        camera=camera,
                    )
                    if raw.region_support >= SETTLED_SUPPORT:
                        within = apart(raw)
                out.append(evaluate(grow(fit.matrix, within), "region"))
    if prior is not None and ground.continuity:
        out.append(evaluate(grow(prior, within), "prior"))
    if any(c.valid and c.agrees_with_prior and c.region_support >= SETTLED_SUPPORT for c in out):
        return out  # the ground continues, well supported: the sequential fits are skipped
    out += _sequential(
        samples,
        plane=plane,
        tolerance_px=tolerance_px,
        threshold_px=threshold_px,
        count=ground.candidates,
        evaluate=evaluate,
    )
    if ground.region_fallback and region_fit is not None and not any(c.valid for c in out):
        # the region's fit grown within the region only: when a wall fills most of the view,
        # every candidate grown onto it is a compromise between the floor and the wall,
        # which the normal check rejects, while the floor still fills the region
        local = evaluate(grow(region_fit, trusted & samples.region), "region-only")
        out.append(needs_parallax(local, plane, ground, tolerance_px))
    if ground.nearest_fallback and region_fit is not None and not any(c.valid for c in out):
        # the nearest floor alone, not grown: with the wall's foot inside the region, the
        # region's own fit is a compromise too, while the lower half is still floor. Only a
        # region fit that explains that half clearly worse than its own fit is one: a fit of
        # half the region alone is poorly conditioned, and of a wall filling the view its
        # normal can pass for the floor's
        near = nearest_floor(samples)
        nearest = fit_alone(samples, near, plane, threshold_px=threshold_px)
        if nearest is not None:
            matrix, own = nearest
            compromise = median(samples.residual(region_fit)[0][near])
            if compromise >= NEAREST_FACTOR * own:
                found = evaluate(matrix, "nearest")
                out.append(needs_parallax(found, plane, ground, tolerance_px))
    return out


NEAREST_SHARE = 0.5
"""The nearest floor: this lower share of the ground region's samples, by row.

The rival is told from the ground there (core/rival.py), and a fit of it alone is the last
candidate (``ground.nearest_fallback``). Driving at a wall whose foot is inside the region,
the wall's samples there and the floor's near the foot fit the wall's motion: over the
whole region the wall's residual fell below the rival's bound from a floor share of about
24 %, and every fit of the whole region is a compromise of both planes (docs/method.md)."""


NEAREST_FACTOR = 2.0
"""The nearest floor's own fit is a candidate only where the region's fit explains the
nearest floor at least this many times worse (median residuals). Chosen on the rendered wall
drive and the synthetic approach of tests/test_core_nearest_fallback.py: where the fit
helped, the region's was 5.6 to 6.9 times worse; on a wall filling the view 1.0 to 1.2
times, and there a fit of half the region once had a normal that passed for the floor's.
The held-out wall drives are the report (docs/method.md)."""


def nearest_floor(samples: Samples) -> BoolArray:
    """Return the trusted samples of the ground region's lower half (NEAREST_SHARE), or of the
    whole region when that half has fewer than 8: the floor just ahead of the robot."""
    region = samples.trusted & samples.region
    rows = samples.src[:, 1]
    lower = region & (rows >= np.quantile(rows[samples.region], 1.0 - NEAREST_SHARE))
    return lower if int(lower.sum()) >= 8 else region


def fit_alone(
    samples: Samples, chosen: BoolArray, plane: PlaneParams, *, threshold_px: float
) -> tuple[F64, float] | None:
    """Return a robust fit of the chosen samples alone and its median residual on them (None:
    no fit)."""
    src, dst = samples.src[chosen], samples.dst[chosen]
    fit = fit_planar_motion(src, dst, plane, threshold_px=threshold_px)
    if fit is None:
        return None
    return fit.matrix, median(planar_residual(fit.matrix, src, dst)[0])


def needs_parallax(
    found: Candidate, plane: PlaneParams, ground: GroundParams, tolerance_px: float
) -> Candidate:
    """Return the candidate, not valid without translational parallax in the region.

    Under a turn on the spot nothing tells the floor from a wall.
    """
    scale = tolerance_px / plane.tolerance_px if plane.tolerance_px > 0 else 1.0
    if found.valid and found.region_parallax_px < ground.min_parallax_px * scale:
        return dataclasses.replace(found, valid=False, reason="no parallax in the ground region")
    return found


def _sequential(
    samples: Samples,
    *,
    plane: PlaneParams,
    tolerance_px: float,
    threshold_px: float,
    count: int,
    evaluate: Callable[[F64, str], Candidate],
) -> list[Candidate]:
    """Return robust fits one after another on the trusted samples the previous ones left."""
    out: list[Candidate] = []
    left = samples.trusted.copy()
    for _ in range(count):
        if int(left.sum()) < 8:
            break
        fit = fit_planar_motion(
            samples.src[left], samples.dst[left], plane, threshold_px=threshold_px
        )
        if fit is None:
            break
        out.append(evaluate(fit.matrix, "sequential"))
        inl = inliers_of(
            fit.matrix, samples, tolerance_px=tolerance_px, tolerance_rel=plane.tolerance_rel
        )
        if int((inl & left).sum()) < 8:
            break
        left &= ~inl
    return out


def best_candidate(found: list[Candidate], ground: GroundParams) -> Candidate | None:
    """Return the best valid candidate, however little it is supported (None: none valid)."""
    valid = [c for c in found if c.valid]
    if not valid:
        return None
    if not ground.use_region:
        return max(valid, key=lambda c: (c.agrees_with_prior, c.inlier_share))

    def key(c: Candidate) -> tuple[float, float]:
        bonus = ground.continuity_bonus if c.agrees_with_prior else 0.0
        if ground.tie_break == "residual":
            return (round((c.region_support + bonus) / TIE_SUPPORT_STEP), -c.region_residual_px)
        return (c.region_support + bonus, c.inlier_share)

    return max(valid, key=key)


def choose(found: list[Candidate], ground: GroundParams) -> Candidate | None:
    """Return the ground among the candidates: the best of those the region supports, or None.

    The candidates are ranked as by :func:`best_candidate` (supports within TIE_SUPPORT_STEP
    of each other are equal; ``ground.tie_break`` decides between them), but only among
    those that :func:`supported` accepts: a candidate that ranks first by the continuity
    bonus and is then too poorly supported does not hide one that is supported enough.
    """
    return best_candidate([c for c in found if supported(c, ground) is not None], ground)


def supported(best: Candidate | None, ground: GroundParams) -> Candidate | None:
    """Return the best valid candidate when the ground region supports it enough, else None."""
    if best is None or not ground.use_region:
        return best
    if best.region_support >= ground.min_region_support:
        return best
    # without evidence in the region (textureless floor) the ground continues the prior
    if best.region_samples < MIN_REGION_SAMPLES and best.agrees_with_prior:
        return best
    return None
