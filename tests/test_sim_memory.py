"""The robot's side memory: feet of obstacles on rendered truth, its motion, what it refuses."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from vpcli.sim.maps import CameraParams, EnvMap, Pose
from vpcli.sim.memory import SideMemory
from vpcli.sim.render import Renderer, camera_intrinsics, floor_row_px


def memory_for(
    camera: CameraParams, *, margin_m: float = 0.08, steps: int = 150, distance_m: float = 1.5
) -> SideMemory:
    """Return a side memory for a rendered camera at full resolution (robot radius 0.2 m)."""
    return SideMemory(
        camera,
        camera_intrinsics(camera),
        radius_m=0.2,
        margin_m=margin_m,
        steps=steps,
        range_m=1.0,
        distance_m=distance_m,
    )


def pillar_map(ahead_m: float, left_m: float, **camera: float) -> EnvMap:
    """Return an open map with a 0.4 m square pillar whose near face is ``ahead_m`` ahead of
    the start and whose centre is ``left_m`` to its left."""
    mpp = 0.02
    occ = np.zeros((400, 400), bool)
    x0, y0 = 4.0, 4.0  # the start
    col0 = round((x0 + ahead_m) / mpp)
    row_c = round((8.0 - (y0 + left_m)) / mpp)  # rows count down from the top edge
    occ[row_c - 10 : row_c + 10, col0 : col0 + 20] = True
    return EnvMap(
        name="pillar",
        occupied=occ,
        metres_per_pixel=mpp,
        start=Pose(x0, y0, 0.0),
        camera=CameraParams(**camera),  # type: ignore[arg-type]
    )


@pytest.mark.parametrize(
    ("pitch_deg", "ahead_m", "left_m"),
    [(28.0, 0.5, 0.0), (28.0, 0.7, 0.15), (28.0, 0.9, -0.2), (15.0, 0.7, 0.15), (15.0, 0.9, -0.2)],
)
def test_the_feet_of_a_rendered_pillar_lie_on_its_near_face(
    ahead_m: float, left_m: float, pitch_deg: float
) -> None:
    env = pillar_map(ahead_m, left_m, pitch_deg=pitch_deg)
    frame = Renderer(env).render(env.start)
    memory = memory_for(env.camera)
    feet = memory.feet(frame.floor_mask)
    assert len(feet) > 10
    # most lie on the near face (x = ahead, |y - left| <= 0.2, a map pixel more or less)
    on_face = (np.abs(feet[:, 0] - ahead_m) < 0.02) & (np.abs(feet[:, 1] - left_m) < 0.22)
    assert on_face.mean() > 0.8
    # the others lie on floor the pillar hides: the pitched camera sees its vertical
    # edges slanted, so a column beside its foot meets its face higher up, and that ray
    # meets the floor behind the pillar; none lies on free floor in view
    for foot in feet[~on_face]:
        ray = np.linspace(0.0, 1.0, 400)[:, None] * foot[None, :]
        x, y = ray[:, 0], ray[:, 1]
        hidden = (x > ahead_m - 0.02) & (x < ahead_m + 0.42) & (np.abs(y - left_m) < 0.22)
        assert hidden.any()


def forward_motion(camera: CameraParams, gain: float) -> np.ndarray:
    """Return a homography that moves every pixel away from the image centre by ``gain``
    times its offset: the expansion of a forward motion, |û| = gain * the offset."""
    cx, cy = (camera.width_px - 1) / 2.0, (camera.height_px - 1) / 2.0
    s = 1.0 + gain
    return np.array([[s, 0.0, (1.0 - s) * cx], [0.0, s, (1.0 - s) * cy], [0.0, 0.0, 1.0]])


def test_the_climb_follows_the_tolerance_over_the_planar_flow() -> None:
    from vpcli.sim.memory import GroundTest

    camera = CameraParams()
    test = GroundTest(
        matrix=forward_motion(camera, 0.05),
        tolerance_px=0.6,
        tolerance_rel=0.05,
        least_flow_px=1.2,
    )
    cx, cy = (camera.width_px - 1) / 2.0, (camera.height_px - 1) / 2.0
    # 40 px below the centre: |û| = 2 px; 100 px: 5 px; 10 px: 0.5 px, below the least flow
    pixels = np.array([[cx, cy + 40.0], [cx, cy + 100.0], [cx + 10.0, cy]])
    np.testing.assert_allclose(
        test.climb(pixels), [0.05 + 0.6 / 2.0, 0.05 + 0.6 / 5.0, 0.05 + 0.6 / 1.2], rtol=1e-5
    )


def test_feet_are_taken_nearer_along_their_rays_by_the_climb() -> None:
    from vpcli.sim.memory import GroundTest

    camera = CameraParams(forward_offset_m=0.1)
    memory = memory_for(camera)
    plane = np.full((camera.height_px, camera.width_px), 255, np.uint8)
    plane[: camera.height_px - 60, 100:220] = 0  # an obstacle down to row 179
    test = GroundTest(
        matrix=forward_motion(camera, 0.05), tolerance_px=0.6, tolerance_rel=0.05, least_flow_px=0.6
    )
    seen = memory.feet(plane)
    nearer = memory.feet(plane, test=test)
    assert len(seen) == len(nearer) > 100
    # the same rays from the camera, shortened by 1 + r at each foot's pixel
    pixels = memory.foot_pixels(plane)
    assert len(pixels) == len(seen) and (np.abs(pixels[:, 1] - 179.0) <= 7.0).all()
    factor = 1.0 / (1.0 + test.climb(pixels))
    ahead = seen[:, 0] - camera.forward_offset_m
    np.testing.assert_allclose(nearer[:, 0] - camera.forward_offset_m, ahead * factor, rtol=1e-9)
    np.testing.assert_allclose(nearer[:, 1], seen[:, 1] * factor, rtol=1e-9)
    assert (factor < 0.9).all() and (factor > 0.7).all()


def test_no_feet_on_open_floor_with_a_fifth_of_the_plane_flipped() -> None:
    # at the simulator's processing size (160 x 120: a 7 x 7 box), where the few pixels of
    # a corner would fill a reflected box often enough to be taken for an obstacle
    camera = CameraParams(width_px=160, height_px=120, focal_px=150.0)
    memory = memory_for(camera)
    rng = np.random.default_rng(0)
    for _ in range(3000):  # a reflected border finds about 8 in 3000
        plane = np.full((camera.height_px, camera.width_px), 255, np.uint8)
        plane[rng.random(plane.shape) < 0.2] = 0
        assert len(memory.feet(plane)) == 0


def test_an_obstacle_across_the_bottom_rows_stands_at_the_nearest_floor_in_view() -> None:
    camera = CameraParams()
    memory = memory_for(camera)
    plane = np.zeros((camera.height_px, camera.width_px), np.uint8)
    feet = memory.feet(plane)
    nearest = camera.height_m / math.tan(
        math.radians(camera.pitch_deg) + math.atan((camera.height_px - 1) / 2 / camera.focal_px)
    )
    assert len(feet) >= camera.width_px - 2  # not the corners: outside counts as floor
    assert feet[:, 0].min() == pytest.approx(nearest, abs=0.01)


def test_what_the_camera_sees() -> None:
    camera = CameraParams()
    memory = memory_for(camera)
    inside = np.array([[0.5, 0.0], [0.8, 0.3], [0.4, -0.15]])
    outside = np.array([[0.0, 0.3], [0.2, 0.0], [0.5, 0.5], [-0.5, 0.0], [1.5, 0.0]])
    assert memory.in_view(inside).all()
    assert not memory.in_view(outside).any()


def test_feet_follow_the_lens_of_the_plane_images() -> None:
    """A rectifying pipeline's plane images are pinhole: the camera's k1 is not applied twice."""
    bent = CameraParams(focal_px=150.0, distortion_k1=-0.08)
    pinhole = replace(bent, distortion_k1=0.0)
    row = floor_row_px(pinhole, 0.3)  # the floor 0.3 m ahead of the camera, pinhole image
    column = bent.width_px - 20.0  # near a corner, where the lens bends most
    pixel = np.array([[column, row]])
    rectified = SideMemory(
        bent,
        camera_intrinsics(bent).undistorted(),
        radius_m=0.2,
        margin_m=0.08,
        steps=150,
        range_m=1.0,
    )
    expected = SideMemory(
        pinhole, camera_intrinsics(pinhole), radius_m=0.2, margin_m=0.08, steps=150, range_m=1.0
    ).to_floor(pixel)
    np.testing.assert_allclose(rectified.to_floor(pixel), expected, atol=1e-9)
    assert rectified.in_view(expected).all()
    # the same pixel of a bent (unrectified) plane image sees another floor point
    bent_memory = memory_for(bent)
    assert np.abs(bent_memory.to_floor(pixel) - expected).max() > 0.01


def test_the_points_move_with_the_robot() -> None:
    memory = memory_for(CameraParams())
    memory.remember(np.array([[0.5, 0.0], [0.0, 0.5]]))
    memory.move(0.1, 0.0)
    np.testing.assert_allclose(memory.points, [[0.4, 0.0], [-0.1, 0.5]], atol=1e-12)
    memory.move(0.0, math.pi / 2)  # a quarter turn to the left: ahead is now on the right
    np.testing.assert_allclose(memory.points, [[0.0, -0.4], [0.5, 0.1]], atol=1e-12)
    assert memory.ages.tolist() == [2, 2]


def test_points_are_forgotten_after_their_steps() -> None:
    memory = memory_for(CameraParams(), steps=3)
    memory.remember(np.array([[0.0, 0.5]]))
    for _ in range(3):
        memory.move(0.0, 0.0)
    assert len(memory.points) == 1
    memory.move(0.0, 0.0)
    assert len(memory.points) == 0


def test_points_are_forgotten_after_the_distance_driven_not_a_turn_on_the_spot() -> None:
    memory = memory_for(CameraParams(), steps=1000, distance_m=0.3)
    memory.remember(np.array([[0.0, 0.4]]))  # beside the robot, on its left
    for _ in range(200):
        memory.move(0.0, 0.01)  # two radians on the spot: still remembered
    assert len(memory.points) == 1 and memory.ages.tolist() == [200]
    for _ in range(6):
        memory.move(0.05, 0.0)
    assert len(memory.points) == 1  # 0.30 m driven
    memory.move(0.05, 0.0)
    assert len(memory.points) == 0


def test_a_view_of_free_floor_forgets_what_it_shows_and_keeps_the_rest() -> None:
    camera = CameraParams()
    memory = memory_for(camera)
    memory.remember(np.array([[0.6, 0.0], [0.0, 0.3]]), ages=np.array([5, 5]))
    memory.observe(np.full((camera.height_px, camera.width_px), 255, np.uint8))
    np.testing.assert_allclose(memory.points, [[0.0, 0.3]])


def test_a_step_towards_a_remembered_foot_is_refused_and_one_away_is_not() -> None:
    memory = memory_for(CameraParams())  # reach 0.28 m
    memory.remember(np.array([[0.1, -0.27]]))
    assert memory.blocking_side(0.05, 0.0) == -1  # comes to 0.275 m: on the right
    assert memory.blocking_side(0.0, 0.025) is None  # a turn on the spot
    memory.points = np.array([[0.1, 0.27]])
    assert memory.blocking_side(0.05, 0.0) == 1
    memory.points = np.array([[-0.02, 0.26]])  # within reach, beside and behind: moving
    assert memory.blocking_side(0.05, 0.0) is None  # away from it is free
    memory.points = np.array([[0.1, 0.4]])  # passes it 0.4 m off
    assert memory.blocking_side(0.05, 0.0) is None


def test_the_policy_turns_away_from_a_refused_step() -> None:
    from vpcli.sim.loop import SimParams, sim_pipeline_params
    from vpcli.sim.policy import RobotPolicy, Step

    control = sim_pipeline_params().control
    policy = RobotPolicy(SimParams(), control)
    step = policy.refuse(Step(0.05, 0.01, 0.2), side=1)
    assert (step.translation_m, step.rotation_rad) == (0.0, -control.max_rotation_rad)
    assert policy.refuse(step, side=-1).rotation_rad == control.max_rotation_rad
    assert policy.turning


def test_to_world_turns_and_shifts_by_the_pose() -> None:
    from vpcli.sim.memory import to_world

    points = np.array([[1.0, 0.0], [0.0, 0.5]])
    world = to_world(points, 2.0, 3.0, math.pi / 2)  # facing +y: ahead is +y, left is -x
    np.testing.assert_allclose(world, [[2.0, 4.0], [1.5, 3.0]], atol=1e-12)


def test_the_loop_remembers_the_pillar_ahead_where_it_stands() -> None:
    # pillar_corridor's pillar covers x 5.8-6.25 m, y 1.55-2.0 m; the robot starts 0.8 m
    # before its near face, facing it, and drives at it without errors
    from pathlib import Path

    from vpcli.sim.loop import SimParams, run, sim_pipeline_params
    from vpcli.sim.maps import load_map

    root = Path(__file__).resolve().parents[1]
    env = load_map(root / "sample_data" / "maps" / "pillar_corridor.png")
    steps = list(
        run(
            env,
            SimParams(steps=5),
            sim_pipeline_params(),
            rng=np.random.default_rng(0),
            start=Pose(5.0, 1.775, 0.0),
        )
    )
    assert all(s.remembered_m is not None for s in steps) and not any(s.refused for s in steps)
    last = steps[-1].remembered_m
    assert last is not None and len(last) > 20
    # the feet come from the detected plane, which reaches up the pillar's base (its foot
    # moves like the floor within the tolerance, and the flow carries the floor's motion up
    # the face): taken nearer by the test's climb, they lie 0-15 cm beyond the face
    assert (last[:, 0] > 5.78).all()  # none in the free floor before the pillar
    near = (last[:, 0] < 6.1) & (last[:, 1] > 1.5) & (last[:, 1] < 2.05)
    assert near.mean() > 0.8
    in_front = last[(last[:, 1] > 1.5) & (last[:, 1] < 2.05), 0]
    assert np.median(in_front) < 5.87
    # without the climb the same feet lie 9-24 cm beyond it
    plain = SimParams(steps=5, memory_climb=False)
    rng = np.random.default_rng(0)
    unclimbed = list(run(env, plain, sim_pipeline_params(), rng=rng, start=Pose(5.0, 1.775, 0.0)))
    far = unclimbed[-1].remembered_m
    assert far is not None
    beyond = far[(far[:, 1] > 1.5) & (far[:, 1] < 2.05), 0]
    assert np.median(beyond) > np.median(in_front) + 0.05
    off = SimParams(steps=2, memory=False)
    rng = np.random.default_rng(0)
    assert all(s.remembered_m is None for s in run(env, off, sim_pipeline_params(), rng=rng))


def test_the_rows_beyond_the_horizon_cut_show_no_feet_and_no_free_floor() -> None:
    # the pipeline sets the rows beyond the ground's horizon to not-plane; they are not an
    # obstacle standing there (without the cut they gave a line of feet across free floor)
    camera = CameraParams(width_px=160, height_px=120, focal_px=150.0)
    memory = memory_for(camera)
    rng = np.random.default_rng(1)
    plane = np.full((120, 160), 255, np.uint8)
    plane[:70] = 0  # cut at row 70, about 0.7 m ahead
    plane[rng.random(plane.shape) < 0.2] ^= 255  # the plane error
    assert len(memory.feet(plane)) > 100  # the line
    assert len(memory.feet(plane, cut_rows=70)) == 0
    far = memory.to_floor(np.array([[80.0, 60.0]]))  # a point seen in the cut rows
    assert memory.in_view(far).all() and not memory.in_view(far, from_row=70).any()
    memory.remember(far)
    memory.observe(np.full((120, 160), 255, np.uint8), cut_rows=70)
    assert len(memory.points) == 1  # not seen: kept


def test_a_pair_after_a_turn_on_the_spot_does_not_clear_the_memory() -> None:
    # 0.45 m before the pillar the robot turns on the spot from the first pair; the pairs
    # of the pure turns have no parallax, and some are still called plane in the whole view
    # (every planar motion explains a turn): learnt from, they forgot the pillar
    from pathlib import Path

    from vpcli.sim.loop import SimParams, run, sim_pipeline_params
    from vpcli.sim.maps import load_map

    root = Path(__file__).resolve().parents[1]
    env = load_map(root / "sample_data" / "maps" / "pillar_corridor.png")

    def remembered(after_spot_turns: bool) -> list[tuple[float, int]]:
        """Return (T of the step before the pair, points remembered) per pair."""
        sim = SimParams(steps=6, memory_after_spot_turns=after_spot_turns)
        start = Pose(5.3, 1.775, 0.0)
        rng = np.random.default_rng(0)
        steps = list(run(env, sim, sim_pipeline_params(), rng=rng, start=start))
        out = []
        for before, s in itertools.pairwise(steps):
            assert s.remembered_m is not None
            out.append((before.record.translation_m, len(s.remembered_m)))
        return out

    kept, learnt = remembered(False), remembered(True)
    # the first step drives (the start step), the next four turn on the spot
    assert [t == 0.0 for t, _ in kept] == [False, True, True, True, True]
    assert [t for t, _ in learnt] == [t for t, _ in kept]
    seen = kept[0][1]
    assert seen > 20 and learnt[0][1] == seen  # the pillar's feet, seen at the first pair
    assert [n for _, n in kept] == [seen] * 5
    assert min(n for _, n in learnt[1:]) == 0
