"""The ground's rival (another planar motion in view) and the tie break among candidates."""

from __future__ import annotations

import math

import cv2
import numpy as np

from tests.synthetic import plane_motion, wall_env
from vpcli.config import PipelineParams
from vpcli.core import Pipeline, Status
from vpcli.core.ground import Candidate, Samples, choose, horizon_row, planar_residual
from vpcli.core.records import PlaneFit
from vpcli.core.rival import RivalFits, cede_to_rival
from vpcli.sim.maps import Pose
from vpcli.sim.render import Renderer

# processed at 160x120, where the wall near its foot passes the floor's tolerance test
PARAMS = PipelineParams().with_overrides({"frames.min_width_px": 160})
ON = PARAMS.with_overrides({"ground.rival": True})
OFF = PARAMS.with_overrides({"ground.rival": False})


def _wall_drive(frames: int = 12) -> list[tuple[np.ndarray, np.ndarray]]:
    """Render a drive straight at a wall across the view, from 1.2 m to 0.7 m (image, floor)."""
    renderer = Renderer(wall_env(4.0))
    out = []
    for k in range(frames):
        distance_m = 1.2 * (0.7 / 1.2) ** (k / (frames - 1))
        frame = renderer.render(Pose(5.0 - distance_m, 5.0, 0.0))
        out.append((frame.image, frame.floor_mask))
    return out


def _shares(params: PipelineParams, drive: list[tuple[np.ndarray, np.ndarray]]) -> list:
    """Return (wall share marked plane, floor share marked plane) per pair of the drive."""
    pipeline = Pipeline(params, layers=True)
    out = []
    for k, (image, floor) in enumerate(drive):
        r = pipeline.step(image, frame_index=k, timestamp_ns=k)
        if r is None:
            continue
        assert r.status is Status.OK and r.layers is not None
        plane = r.layers.dominant_plane > 0
        h, w = plane.shape
        truth = cv2.resize(floor, (w, h), interpolation=cv2.INTER_NEAREST) > 0
        out.append((float(plane[~truth].mean()), float(plane[truth].mean())))
    return out


def test_a_wall_ahead_that_moves_like_the_floor_is_ceded_to_the_rival() -> None:
    drive = _wall_drive()
    # the last four pairs: the wall covers 47 % to 54 % of the view
    with_rival = _shares(ON, drive)[-4:]
    without = _shares(OFF, drive)[-4:]
    # the wall near its foot passes the floor's tolerance test: without the rival most of it
    # is plane, with it a band near the foot is left
    assert all(wall > 0.55 for wall, _ in without)
    assert all(wall < 0.35 for wall, _ in with_rival)
    assert all(floor > 0.9 for _, floor in with_rival)


def _homography_samples(
    lower: np.ndarray, upper: np.ndarray, *, split_row: float = 60.0
) -> Samples:
    """Grid samples of a 160x120 frame: rows below ``split_row`` move by ``lower``."""
    ys, xs = np.mgrid[4:120:8, 4:160:8]
    src = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)
    pts = np.concatenate([src, np.ones((len(src), 1), np.float32)], axis=1)
    dst = np.empty_like(src)
    for matrix, sel in ((lower, src[:, 1] >= split_row), (upper, src[:, 1] < split_row)):
        m = pts[sel] @ matrix.T
        dst[sel] = m[:, :2] / m[:, 2:3]
    region = (src[:, 1] >= 0.65 * 120) & (src[:, 0] >= 32) & (src[:, 0] <= 128)
    return Samples(src, dst, np.ones(len(src), bool), region)


def _floor_homography(step: float, pitch_deg: float = 0.0) -> np.ndarray:
    """The homography of a floor 1 unit below a camera pitched down, moving forward (f 150)."""
    k = np.array([[150.0, 0, 79.5], [0, 150.0, 59.5], [0, 0, 1]])
    p = math.radians(pitch_deg)
    n = np.array([0.0, math.cos(p), math.sin(p)])  # the floor's normal in the camera frame
    t = -step * np.array([0.0, -math.sin(p), math.cos(p)])  # the scene moves towards it
    return plane_motion(k, t, n)


def _wall_homography(step: float, distance: float) -> np.ndarray:
    """The homography of a wall ``distance`` ahead, the camera moving at it by ``step``."""
    k = np.array([[150.0, 0, 79.5], [0, 150.0, 59.5], [0, 0, 1]])
    n = np.array([0.0, 0.0, 1.0]) / distance
    t = np.array([0.0, 0.0, -step])
    return plane_motion(k, t, n)


def _ground(matrix: np.ndarray, samples: Samples, *, horizon: bool = True) -> Candidate:
    """A ground candidate of the given motion, with its horizon from the homography."""
    row = horizon_row(matrix, column_px=79.5, centre_row_px=59.5) if horizon else None
    fit = PlaneFit(matrix=matrix, model="homography", inlier_fraction=1.0)
    region = samples.region & samples.trusted
    res, _ = planar_residual(matrix, samples.src[region], samples.dst[region])
    n = int(region.sum())
    median = float(np.median(res))
    return Candidate(fit, "region", 1.0, n, 1.0, False, row, None, None, True, "", median)


def test_the_rival_is_the_wall_above_the_region_and_not_the_far_floor() -> None:
    floor, wall = _floor_homography(0.2), _wall_homography(0.2, 6.0)
    with_wall = _homography_samples(floor, wall)
    rival = _rival_fits(with_wall).against(_ground(floor, with_wall))
    assert rival is not None
    upper = with_wall.src[:, 1] < 60
    residual, _ = planar_residual(rival, with_wall.src[upper], with_wall.dst[upper])
    assert float(residual.max()) < 0.3  # it moves the wall's samples as the wall does
    # the view above the region is floor too: the fit there is the ground again
    only_floor = _homography_samples(floor, floor)
    assert _rival_fits(only_floor).against(_ground(floor, only_floor)) is None
    # also when the ground's horizon is unknown: the fit explains the region as well
    unknown = _ground(floor, only_floor, horizon=False)
    assert _rival_fits(only_floor).against(unknown) is None
    # the far floor fitted apart explains the region worse, but it has the ground's horizon
    # (a camera pitched 30 deg down: the whole view is floor)
    near, far = _floor_homography(0.2, 30.0), _floor_homography(0.3, 30.0)
    apart = _homography_samples(near, far)
    assert _rival_fits(apart).against(_ground(near, apart)) is None


def test_the_rival_is_told_from_the_nearest_floors_own_motion_not_from_a_compromise() -> None:
    # driving at a wall whose foot is inside the ground region (rows 84 and 92 of it are
    # wall), the region's fit is a compromise of floor and wall: against its residual on the
    # region's lower half the wall is not clearly worse, against the floor's own fit there it is
    floor, wall = _floor_homography(0.1), _wall_homography(0.1, 3.0)
    samples = _homography_samples(floor, wall, split_row=96.0)
    region = samples.region & samples.trusted
    assert (samples.src[region, 1] < 96).any() and (samples.src[region, 1] > 96).any()
    matrix, _ = cv2.findHomography(samples.src[region], samples.dst[region], 0)
    compromise = _ground(matrix, samples)
    lower = region & (samples.src[:, 1] >= 100)
    mixed, _ = planar_residual(matrix, samples.src[lower], samples.dst[lower])
    walls, _ = planar_residual(wall, samples.src[lower], samples.dst[lower])
    assert float(np.median(walls)) < 2.0 * float(np.median(mixed))
    fits = _rival_fits(samples)
    rival = fits.against(compromise)
    assert rival is not None and np.array_equal(rival, fits.against(compromise))
    upper = samples.src[:, 1] < 60
    residual, _ = planar_residual(rival, samples.src[upper], samples.dst[upper])
    assert float(residual.max()) < 0.3  # the wall's motion


def test_driving_at_a_wall_the_floor_is_held_while_it_covers_15_to_20_percent(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # the rendered drive: the ground region holds the wall's foot, the ground is a compromise,
    # and the wall's motion explains the near floor within 3 times its residual there
    from tests.synthetic import floor_scores, wall_approach

    poses = wall_approach(2.0, 0.35, 40)

    def late() -> list[float]:
        scores = floor_scores(PipelineParams(), poses, intrinsics=False)
        return [iou for _, floor, iou in scores if 0.14 < floor < 0.2]

    held = late()
    assert len(held) >= 2 and min(held) >= 0.5
    # judged against the ground's own residual (the compromise's), the wall is the ground again
    import vpcli.core.rival as rival_module

    monkeypatch.setattr(rival_module.RivalFits, "_nearest_residual", lambda self: math.inf)
    assert max(late()) < 0.45


def _shift(dx: float) -> np.ndarray:
    """Return the homography of a shift by dx pixels to the right."""
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def _flows(shape: tuple[int, int], dx: float) -> tuple[np.ndarray, np.ndarray]:
    """Return constant planar flows (x, y) of dx pixels to the right."""
    return np.full(shape, dx, np.float32), np.zeros(shape, np.float32)


def test_the_rival_takes_only_large_patches_it_explains_clearly_better() -> None:
    shape = (120, 160)
    ground, rival = _flows(shape, 2.0), _shift(2.6)
    flow = np.zeros((*shape, 2), np.float32)
    flow[..., 0] = 2.0
    flow[:40, :80, 0] = 2.6  # a large patch moves like the rival (a sixth of the image)
    flow[95:115, 135:155, 0] = 2.6  # a small one too (2 % of the image)
    plane = np.full(shape, 255, np.uint8)  # both within the ground's tolerance, say
    out = cede_to_rival(plane, flow, ground, rival, None, ground=PARAMS.ground, tolerance_scale=1.0)
    assert (out[5:35, 5:75] == 0).all()
    assert (out[95:115, 135:155] == 255).all()  # under rival_min_area
    assert (out[60:, :] == 255).all()
    # untrusted pixels are not compared: the patch's flow there decides nothing
    trusted = np.ones(shape, bool)
    trusted[:40, :80] = False
    trusted[:40:2, :80:2] = True  # a quarter is trusted: too few to compare
    kept = cede_to_rival(
        plane, flow, ground, rival, trusted, ground=PARAMS.ground, tolerance_scale=1.0
    )
    assert (kept[5:35, 5:75] == 255).all()
    # where the ground barely moves nothing can be told
    still = _flows(shape, 0.2), _shift(0.8)
    slow = flow.copy()
    slow[..., 0] -= 1.8
    quiet = cede_to_rival(
        plane, slow, still[0], still[1], None, ground=PARAMS.ground, tolerance_scale=1.0
    )
    assert (quiet == 255).all()


def test_equal_support_goes_to_the_tighter_fit_on_the_region() -> None:
    fit = PlaneFit(matrix=np.eye(3), model="homography", inlier_fraction=1.0)

    def candidate(origin: str, support: float, share: float, residual: float) -> Candidate:
        return Candidate(
            fit, origin, support, 50, share, True, None, None, None, True, "", residual
        )

    # the prior also explains a wall ahead (more of the view), the region's own fit is tighter
    region = candidate("region", 1.0, 0.8, 0.1)
    prior = candidate("prior", 1.0, 1.0, 0.3)
    assert choose([region, prior], PARAMS.ground) is region
    share = PARAMS.ground.__class__(tie_break="share")
    assert choose([region, prior], share) is prior
    # a clearly better-supported candidate wins whatever its residual
    better = candidate("sequential", 1.0, 0.5, 0.5)
    worse = candidate("region", 0.8, 0.9, 0.05)
    assert choose([better, worse], PARAMS.ground) is better
    assert math.isinf(
        Candidate(fit, "x", 0, 0, 0, False, None, None, None, True).region_residual_px
    )


def test_at_twice_the_reference_width_the_rival_takes_the_same_patch() -> None:
    shape = (120, 160)
    flow = np.zeros((*shape, 2), np.float32)
    flow[..., 0] = 2.0
    flow[:40, :80, 0] = 2.6
    plane = np.full(shape, 255, np.uint8)
    ground, rival = _flows(shape, 2.0), _shift(2.6)
    once = cede_to_rival(
        plane, flow, ground, rival, None, ground=PARAMS.ground, tolerance_scale=1.0
    )

    def twice(a: np.ndarray) -> np.ndarray:
        return np.repeat(np.repeat(a, 2, axis=0), 2, axis=1)

    # the same scene at 320x240: every flow twice as long, compared on every second pixel
    big = cede_to_rival(
        twice(plane),
        twice(flow) * 2,
        (twice(ground[0]) * 2, twice(ground[1]) * 2),
        _shift(5.2),
        None,
        ground=PARAMS.ground,
        tolerance_scale=2.0,
    )
    assert big.shape == (240, 320)
    assert np.array_equal(big, twice(once))


def _rival_fits(samples: Samples) -> RivalFits:
    """The fits above the region of a 160x120 frame's samples, at the reference width."""
    return RivalFits(
        samples,
        plane=PARAMS.plane,
        threshold_px=0.3,
        tolerance_scale=1.0,
        shape=(120, 160),
        region_top=0.65,
        margin_px=PARAMS.ground.rival_margin_px,
    )


def test_the_fits_above_the_region_are_made_once_for_every_ground(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import vpcli.core.rival as rival_module

    calls = []
    real = rival_module.fit_planar_motion

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(rival_module, "fit_planar_motion", counted)
    floor, wall = _floor_homography(0.2), _wall_homography(0.2, 6.0)
    samples = _homography_samples(floor, wall)
    fits = _rival_fits(samples)
    first = fits.against(_ground(floor, samples))
    again = fits.against(_ground(floor, samples, horizon=False))
    assert first is not None and again is not None and np.array_equal(first, again)
    # the wall's fit, judged against two grounds; the nearest floor's own fit is not needed:
    # the wall is clearly worse than this ground there already
    assert len(calls) == 1
    # the samples the ground may grow onto: not the wall's, which the rival explains
    within = fits.apart_from(_ground(floor, samples), PARAMS.ground)
    assert within is not None
    upper = samples.src[:, 1] < 60
    assert within[~upper].all()
    # the wall's rows near the split move almost like the floor: neither is clearly better
    assert within[upper].mean() < 0.3
    # the view above the region is floor too: there is no rival, every sample may be grown on
    only_floor = _homography_samples(floor, floor)
    same = _rival_fits(only_floor)
    assert same.apart_from(_ground(floor, only_floor), PARAMS.ground) is None


def test_driving_at_a_wall_the_floor_does_not_grow_onto_it() -> None:
    # ground.rival_first: the region's fit, grown onto every sample it explains, takes the
    # wall's foot, then the wall, and becomes a compromise of both planes that calls the
    # whole view plane; grown only where the rival does not explain the flow better, it
    # stays the floor's, and the rival takes the wall
    from tests.synthetic import floor_scores, wall_approach

    poses = wall_approach(2.0, 0.35, 40)

    def ious(rival_first: bool) -> list[tuple[float, float]]:
        params = PipelineParams().with_overrides({"ground.rival_first": rival_first})
        return [(floor, iou) for _, floor, iou in floor_scores(params, poses, intrinsics=False)]

    on, off = ious(True), ious(False)
    late = [k for k, (floor, _) in enumerate(on) if 0.17 < floor < 0.30]
    assert len(late) >= 4
    # the floor covers 18-29 % of the view: held with it, lost to the compromise without
    # (IoU 0.25 at 18 %)
    assert all(on[k][1] > 0.7 for k in late)
    assert min(off[k][1] for k in late) < 0.3
    assert np.mean([iou for _, iou in on]) > np.mean([iou for _, iou in off]) + 0.04


def test_only_a_region_fit_that_explains_most_of_the_region_grows_apart() -> None:
    # a poor region fit (the dashcam every 3rd frame: 60-100 px motion, residuals of 1-5
    # px) lost most of its samples to any rival; below SETTLED_SUPPORT it grows as before
    from vpcli.core.ground import SETTLED_SUPPORT, candidates, nominal_camera

    floor, wall = _floor_homography(0.2), _wall_homography(0.2, 6.0)
    clean = _homography_samples(floor, wall)
    rng = np.random.default_rng(3)
    noisy_dst = clean.dst.copy()
    spoilt = clean.region & (rng.random(len(clean.src)) < 0.5)
    noisy_dst[spoilt] += rng.normal(0.0, 4.0, (int(spoilt.sum()), 2)).astype(np.float32)
    noisy = Samples(clean.src, noisy_dst, clean.trusted, clean.region)
    for samples, expected in ((clean, True), (noisy, False)):
        asked: list[float] = []

        def apart(raw: Candidate, asked: list[float] = asked) -> None:
            asked.append(raw.region_support)

        candidates(
            samples,
            plane=PARAMS.plane,
            ground=PARAMS.ground,
            tolerance_px=PARAMS.plane.tolerance_px,
            threshold_px=0.3,
            camera=nominal_camera((120, 160)),
            prior=None,
            has_intrinsics=False,
            apart=apart,  # type: ignore[arg-type]
        )
        assert bool(asked) is expected
        if expected:
            assert asked[0] >= SETTLED_SUPPORT
