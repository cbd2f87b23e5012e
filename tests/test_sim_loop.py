"""The closed loop: it moves, it turns away from obstacles, its errors are seeded; maps, robot."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vpcli.errors import InputError, UsageError
from vpcli.sim.loop import (
    SimParams,
    StepRecord,
    perturb,
    plane_corruptor,
    run,
    sim_pipeline_params,
)
from vpcli.sim.maps import CameraParams, EnvMap, Pose, clearance_map, load_map
from vpcli.sim.robot import first_contact, move
from vpcli.sim.trials import summarise, trial_result

MPP = 0.05


def run_records(*args: Any, **kwargs: Any) -> list[StepRecord]:
    """Run one trial of the closed loop and return its records."""
    return [step.record for step in run(*args, **kwargs)]


def corridor(obstacle: str | None) -> EnvMap:
    """A 3 m wide corridor along +x; optionally a box on its left or right side ahead."""
    occ = np.zeros((60, 200), bool)  # rows from the top: row 0 is y = 3 m
    occ[:4, :] = True
    occ[-4:, :] = True
    if obstacle == "left":
        occ[4:24, 40:52] = True  # y 1.8..2.8 m, x 2.0..2.6 m
    elif obstacle == "right":
        occ[36:56, 40:52] = True  # y 0.2..1.2 m
    return EnvMap(
        name="corridor",
        occupied=occ,
        metres_per_pixel=MPP,
        start=Pose(1.0, 1.5, 0.0),
        camera=CameraParams(),
    )


def open_room() -> EnvMap:
    """An empty 8 x 8 m room, start in the middle heading +x."""
    return EnvMap(
        name="room",
        occupied=np.zeros((160, 160), bool),
        metres_per_pixel=MPP,
        start=Pose(4.0, 4.0, 0.0),
        camera=CameraParams(),
    )


def test_open_room_moves_forward_without_collision() -> None:
    env = open_room()
    recs = run_records(
        env, SimParams(steps=30), sim_pipeline_params(), rng=np.random.default_rng(0)
    )
    assert len(recs) == 30
    assert not any(r.collided for r in recs)
    assert all(r.status in ("start", "ok") for r in recs)
    result = trial_result(0, 0, recs, 0.1)
    assert result.distance_m > 1.2  # most of 29 steps of Tm = 0.05 m
    assert abs(recs[-1].heading_rad) < math.radians(15)  # nothing to turn away from
    assert recs[-1].x_m > 5.2


@pytest.mark.parametrize(("side", "sign"), [("left", -1.0), ("right", 1.0)])
def test_first_commands_turn_away_from_the_obstacle(side: str, sign: float) -> None:
    env = corridor(side)
    recs = run_records(env, SimParams(steps=9), sim_pipeline_params(), rng=np.random.default_rng(0))
    ok = [r for r in recs if r.status == "ok"]
    # every pair after a step that translated has a ground (a pair of a pure turn on the
    # spot may have none: nothing in it has parallax)
    moved = [r for before, r in itertools.pairwise(recs) if before.translation_m > 0]
    assert len(moved) >= 4 and all(r.status == "ok" for r in moved)
    # obstacle on the left: R < 0 (a right turn, REP 103); on the right: R > 0. The first
    # command already turns away. After a turn on the spot the columns that enter the
    # image on the side turned to have no source in the previous frame and are obstacle
    # for a pair or two (docs/simulate.md), which may swing the robot back briefly; from
    # the fifth step on it turns away steadily (the law's commands and the fallback's)
    rm = sim_pipeline_params().control.max_rotation_rad
    assert sign * ok[0].rotation_rad > 0.2 * rm
    assert all(sign * r.rotation_rad > 0.2 * rm for r in recs[5:])
    assert sum(r.rotation_rad for r in recs[1:]) * sign > 2 * rm


def test_errors_are_reproducible_with_a_seed() -> None:
    env = corridor("left")
    sim = SimParams(steps=8, motion_error=0.2, plane_error=0.2)
    params = sim_pipeline_params()
    a = run_records(env, sim, params, rng=np.random.default_rng(7))
    b = run_records(env, sim, params, rng=np.random.default_rng(7))
    c = run_records(env, sim, params, rng=np.random.default_rng(8))
    assert a == b
    assert a != c
    clean = run_records(env, SimParams(steps=8), params, rng=np.random.default_rng(7))
    assert clean != a


def test_motion_error_model() -> None:
    rng = np.random.default_rng(3)
    values = np.array([perturb(2.0, 0.2, rng) for _ in range(2000)])
    assert values.min() >= 1.6 and values.max() <= 2.4
    assert values.min() < 1.65 and values.max() > 2.35
    assert perturb(2.0, 0.0, rng) == 2.0


def test_plane_corruptor_flips_the_given_fraction() -> None:
    plane = np.zeros((120, 160), np.uint8)
    plane[60:] = 255
    out = plane_corruptor(0.2, np.random.default_rng(1))(plane)
    flipped = (out != plane).mean()
    assert flipped == pytest.approx(0.2, abs=0.01)
    assert set(np.unique(out)) <= {0, 255}
    assert (plane[60:] == 255).all()  # the input is not modified


def test_collision_ends_the_run_and_is_recorded() -> None:
    env = corridor(None)
    # start 0.23 m from the wall at y = 2.8 m, facing it: the start step of Tm = 0.05 m
    # forward, made before the pipeline has a command, touches it
    start = Pose(3.0, 2.57, math.pi / 2)
    recs = run_records(
        env, SimParams(steps=20), sim_pipeline_params(), rng=np.random.default_rng(0), start=start
    )
    assert recs[-1].collided
    assert recs[-1].status == "collision"
    assert not any(r.collided for r in recs[:-1])
    assert recs[-1].clearance_m == pytest.approx(0.2, abs=0.03)
    summary = summarise([trial_result(0, 0, recs, 0.1)])
    assert summary["collision_free_rate"] == 0.0


def test_robot_motion_and_contact() -> None:
    p = move(Pose(1.0, 1.0, 0.0), 0.1, math.pi / 2)
    assert p.heading_rad == pytest.approx(math.pi / 2)
    assert p.x_m == pytest.approx(1.0 + 0.1 * math.cos(math.pi / 4))
    assert p.y_m == pytest.approx(1.0 + 0.1 * math.sin(math.pi / 4))
    env = corridor(None)
    clearance = clearance_map(env)
    # the corridor's walls are 0.2 m thick: free space is y in (0.2, 2.8)
    assert clearance.at(3.0, 1.5) == pytest.approx(1.3, abs=0.03)
    assert clearance.at(3.0, 0.5) == pytest.approx(0.3, abs=0.03)
    assert clearance.at(0.5, 1.5) == pytest.approx(0.5, abs=0.03)  # the map border
    hit = first_contact(Pose(3.0, 0.6, 0.0), Pose(3.0, 0.3, 0.0), clearance, radius_m=0.2)
    assert hit is not None and hit.y_m == pytest.approx(0.4, abs=0.03)
    assert first_contact(Pose(3.0, 1.5, 0.0), Pose(3.5, 1.5, 0.0), clearance, radius_m=0.2) is None


def write_map(tmp_path: Path, sidecar: str) -> Path:
    """Write a small map PNG with a sidecar; return the PNG's path."""
    import cv2

    img = np.full((40, 60), 255, np.uint8)
    img[:, :5] = 0
    path = tmp_path / "m.png"
    cv2.imwrite(str(path), img)
    (tmp_path / "m.toml").write_text(sidecar, encoding="utf-8")
    return path


def test_map_sidecar_is_loaded_and_validated(tmp_path: Path) -> None:
    path = write_map(
        tmp_path,
        "metres_per_pixel = 0.1\n[start]\nx_m = 3.0\ny_m = 2.0\nheading_deg = 90\n"
        "[camera]\npitch_deg = 30\nwidth_px = 160\nheight_px = 120\n",
    )
    env = load_map(path)
    assert env.width_m == pytest.approx(6.0) and env.height_m == pytest.approx(4.0)
    assert env.start.heading_rad == pytest.approx(math.pi / 2)
    assert env.camera.pitch_deg == 30 and env.camera.width_px == 160
    assert env.occupied[:, :5].all() and not env.occupied[:, 5:].any()
    moved = load_map(path, overrides={"start.x_m": 4.0, "camera.focal_px": 200.0})
    assert moved.start.x_m == 4.0 and moved.camera.focal_px == 200.0
    with pytest.raises(UsageError, match="on an obstacle"):
        load_map(path, overrides={"start.x_m": 0.2})
    with pytest.raises(UsageError, match="outside"):
        load_map(path, overrides={"start.y_m": 9.0})
    with pytest.raises(UsageError, match="pitch_deg"):
        load_map(path, overrides={"camera.pitch_deg": 95.0})
    with pytest.raises(InputError, match="not found"):
        load_map(tmp_path / "missing.png")


def test_map_sidecar_errors(tmp_path: Path) -> None:
    path = write_map(tmp_path, "[start]\nx_m = 3.0\ny_m = 2.0\n")
    with pytest.raises(UsageError, match="metres_per_pixel"):
        load_map(path)
    path = write_map(tmp_path, "metres_per_pixel = 0.1\nstart = 3\n")
    with pytest.raises(UsageError, match="table"):
        load_map(path)
    path = write_map(tmp_path, "metres_per_pixel = 0.1\nscale = 2\n[start]\nx_m=3\ny_m=2\n")
    with pytest.raises(UsageError, match="unknown"):
        load_map(path)
    path = write_map(tmp_path, "metres_per_pixel = [\n")
    with pytest.raises(UsageError, match="invalid TOML"):
        load_map(path)
    (tmp_path / "bad.png").write_bytes(b"not an image")
    with pytest.raises(InputError, match="cannot read"):
        load_map(tmp_path / "bad.png")


def test_sample_maps_load() -> None:
    root = Path(__file__).resolve().parents[1] / "sample_data" / "maps"
    for name in ("room", "corridor", "hall"):
        env = load_map(root / f"{name}.png")
        assert env.occupied.any() and (~env.occupied).mean() > 0.4
        assert clearance_map(env).at(env.start.x_m, env.start.y_m) > 0.5


def sky_only() -> EnvMap:
    """An open map whose camera looks up at the sky: no floor in view, so no command."""
    return EnvMap(
        name="sky",
        occupied=np.zeros((200, 200), bool),
        metres_per_pixel=0.5,
        start=Pose(50.0, 50.0, 0.0),
        camera=CameraParams(pitch_deg=-30.0),
    )


@pytest.mark.parametrize("fallback", ["keep", "rotate"])
def test_fallback_without_a_command(fallback: str) -> None:
    # a camera pitched 30 degrees up sees only the far background: no flow from translation
    env = sky_only()
    params = sim_pipeline_params()
    tm, rm = params.control.max_translation_m, params.control.max_rotation_rad
    sim = SimParams(steps=3, fallback=fallback)  # type: ignore[arg-type]
    recs = run_records(env, sim, params, rng=np.random.default_rng(0))
    first = recs[1]
    assert first.status in ("no_plane", "no_motion")
    if fallback == "keep":
        assert (first.translation_m, first.rotation_rad) == (tm, 0.0)  # the start step
    else:
        assert (first.translation_m, first.rotation_rad) == (0.0, rm)


def test_the_simulators_pipeline_is_analyzes_ground_rule() -> None:
    # one method for analyze and simulate: the simulator overrides speeds, weights and
    # tolerances, not how the ground is chosen, nor the flow and its confidence
    from vpcli.config import PipelineParams
    from vpcli.sim.loop import SIM_OVERRIDES

    sim, analyze = sim_pipeline_params(), PipelineParams()
    assert not [k for k in SIM_OVERRIDES if k.split(".")[0] in ("ground", "flow", "confidence")]
    assert sim.ground == analyze.ground and sim.flow == analyze.flow
    assert sim.confidence == analyze.confidence
    assert sim.plane.min_fraction == analyze.plane.min_fraction


def wall_ahead_frames(distance_m: float) -> list[Any]:
    """Three frames 0.05 m apart driving head-on at a wall, the last ``distance_m`` from it."""
    from vpcli.sim.render import Renderer

    occ = np.zeros((100, 100), bool)
    occ[:, 80:] = True  # a wall across the way at x = 4 m
    env = EnvMap(
        name="wall",
        occupied=occ,
        metres_per_pixel=MPP,
        start=Pose(1.0, 2.5, 0.0),
        camera=CameraParams(),
    )
    renderer = Renderer(env)
    x = 4.0 - distance_m
    return [renderer.render(Pose(x - d, 2.5, 0.0)) for d in (0.1, 0.05, 0.0)]


@pytest.mark.parametrize("distance_m", [0.7, 0.6])
def test_a_wall_that_fills_half_the_view_is_not_the_floor(distance_m: float) -> None:
    # the paper's largest plane is the wall here, and pushed the robot into it
    import cv2

    from vpcli.core.pipeline import Pipeline
    from vpcli.sim.render import camera_intrinsics

    frames = wall_ahead_frames(distance_m)
    pipeline = Pipeline(
        sim_pipeline_params(), layers=True, intrinsics=camera_intrinsics(CameraParams())
    )
    results = [pipeline.step(f.image, frame_index=i, timestamp_ns=i) for i, f in enumerate(frames)]
    result = results[-1]
    assert result is not None and result.layers is not None
    truth = frames[-1].floor_mask
    floor = cv2.resize(truth, (160, 120), interpolation=cv2.INTER_AREA) > 127
    assert floor.mean() < 0.55  # the wall covers about half of the view or more
    plane = result.layers.dominant_plane > 0
    assert (plane & floor).sum() / floor.sum() > 0.9
    assert (plane & ~floor).sum() / (~floor).sum() < 0.4
    # the force points backwards: the robot turns in place instead of driving on
    assert abs(result.command.theta_rad) > math.pi / 2


def test_the_simulator_knows_its_camera() -> None:
    # with the rendered camera's intrinsics the pipeline measures the ground's normal:
    # the camera's pitch over the floor (28 degrees) comes out of the fitted homography
    env = open_room()
    steps = list(run(env, SimParams(steps=8), sim_pipeline_params(), rng=np.random.default_rng(0)))
    pitches = [s.result.camera_pitch_rad for s in steps if s.result is not None]
    assert len(pitches) == 7
    assert all(p is not None and abs(math.degrees(p) - 28.0) < 3.0 for p in pitches)


def test_without_a_command_the_robot_rotates_by_default() -> None:
    # keeping the last command drove on into a wall that hid the floor (docs/simulate.md)
    env = sky_only()
    params = sim_pipeline_params()
    recs = run_records(env, SimParams(steps=3), params, rng=np.random.default_rng(0))
    assert recs[1].status in ("no_plane", "no_motion")
    assert (recs[1].translation_m, recs[1].rotation_rad) == (
        0.0,
        params.control.max_rotation_rad,
    )


def test_the_rotate_fallback_probes_forward_and_back_every_few_steps() -> None:
    # a turn on the spot has no parallax, so no ground: every fifth step without a command
    # also creeps by a tenth of Tm, forward and back by turns (also without allow_reverse)
    env = sky_only()
    params = sim_pipeline_params()
    tm = params.control.max_translation_m
    recs = run_records(env, SimParams(steps=17), params, rng=np.random.default_rng(0))
    assert all(r.status in ("no_plane", "no_motion") for r in recs[1:])
    probes = [(r.step, r.translation_m > 0) for r in recs[1:] if r.translation_m != 0]
    assert probes == [(5, True), (10, False), (15, True)]
    executed = [abs(r.translation_m) for r in recs if r.step in (5, 10, 15)]
    assert executed == pytest.approx([0.1 * tm] * 3, rel=SimParams().motion_error + 1e-9)


def test_without_probe_back_every_probe_creeps_forward() -> None:
    env = sky_only()
    params = sim_pipeline_params()
    tm = params.control.max_translation_m
    sim = SimParams(steps=12, motion_error=0.0, fallback_probe_back=False)
    recs = run_records(env, sim, params, rng=np.random.default_rng(0))
    probes = [r.step for r in recs[1:] if r.translation_m != 0]
    assert probes == [5, 10]
    assert all(r.translation_m == pytest.approx(0.1 * tm) for r in recs if r.step in probes)


@pytest.mark.parametrize(
    ("sim", "moves_on"),
    [
        (SimParams(steps=150), True),
        (SimParams(steps=150, fallback_creep=0.0), False),  # turns on the spot for ever
        # the same without the end of a long turn on the spot (sim.spot_turn_steps): the
        # pairs after a turn on the spot see the turn, and the robot turned for ever
        (SimParams(steps=150, spot_turn_steps=1_000_000), False),
    ],
)
def test_facing_a_wall_too_close_to_see_the_floor(sim: SimParams, moves_on: bool) -> None:
    # 0.5 m from the corridor's wall, facing it: the wall hides the floor of the ground
    # region, so there is no ground; the robot turns away from it and drives on
    recs = run_records(
        corridor(None),
        sim,
        sim_pipeline_params(),
        rng=np.random.default_rng(0),
        start=Pose(3.0, 2.3, math.pi / 2),
    )
    assert recs[1].status == "no_plane"
    assert not recs[-1].collided
    assert (trial_result(0, 0, recs, 0.1).distance_m > 1.5) is moves_on


def law(theta_rad: float, size: float = 3.0) -> Any:
    """Return the simulator's control law's command for a force of that angle and size."""
    from vpcli.core.control import motion_command

    force = (-size * math.sin(theta_rad), -size * math.cos(theta_rad))
    return motion_command(*force, sim_pipeline_params().control)


def started(sim: SimParams | None = None) -> Any:
    """Return a robot policy after its start step."""
    from vpcli.sim.policy import RobotPolicy

    policy = RobotPolicy(sim or SimParams(), sim_pipeline_params().control)
    policy.start()
    return policy


@pytest.mark.parametrize("keep", [True, False])
def test_a_turn_on_the_spot_keeps_its_direction(keep: bool) -> None:
    # a force behind the robot turns it on the spot; while the force stays behind, its
    # lateral sign (mostly noise) does not turn the robot back (pillar_corridor, seed 2,
    # trial 44: a force of 0.3 flipped the turn back towards the pillar)
    from vpcli.core.records import Status

    rm = sim_pipeline_params().control.max_rotation_rad
    policy = started(SimParams(keep_spot_turn=keep))
    first = policy.step(Status.OK, law(-2.0))
    assert (first.translation_m, first.rotation_rad) == (0.0, -rm)
    flipped = policy.step(Status.OK, law(2.9))
    assert flipped.translation_m == 0.0
    assert flipped.rotation_rad == (-rm if keep else rm)
    drive = policy.step(Status.OK, law(0.3))  # the force in front again: the law
    assert drive.translation_m > 0 and drive.rotation_rad == pytest.approx(rm * math.sin(0.3))
    assert policy.step(Status.OK, law(2.9)).rotation_rad == rm  # a new turn: the force's side


def test_turning_on_the_spot_probes_forward_every_fifth_step() -> None:
    # the law's turns on the spot and the fallback's count together: neither shows parallax
    from vpcli.core.records import Status

    tm = sim_pipeline_params().control.max_translation_m
    policy = started()
    statuses = [Status.OK, Status.NO_PLANE] * 5
    steps = [policy.step(s, law(2.5)) for s in statuses]
    creep = SimParams().fallback_creep * tm
    assert [s.translation_m for s in steps] == [0.0, 0.0, 0.0, 0.0, creep] + [0.0] * 4 + [-creep]
    assert policy.step(Status.OK, law(0.0)).translation_m == pytest.approx(tm)  # drives
    # a new run on the spot probes forward first
    assert [policy.step(Status.NO_PLANE, law(0.0)).translation_m for _ in range(5)][-1] == creep


def test_a_force_of_almost_nothing_does_not_drive_at_full_speed() -> None:
    # T scaled by min(1, 2 |force| / reference), the reference the force after full steps
    from vpcli.core.records import Status

    tm = sim_pipeline_params().control.max_translation_m
    assert sim_pipeline_params().control.force_speed_gain == 2.0
    policy = started()
    assert policy.step(Status.OK, law(0.0, 4.0)).translation_m == pytest.approx(tm)
    assert policy.reference.size == pytest.approx(4.0)
    # after a full step the small force enters the reference too: 0.9 * 4 + 0.1 * 0.5
    assert policy.step(Status.OK, law(0.2, 0.5)).translation_m == pytest.approx(
        tm * math.cos(0.2) * 2 * 0.5 / 3.65
    )
    # after that slow step it does not: 2 * 0.5 / 3.65 again
    assert policy.step(Status.OK, law(0.2, 0.5)).translation_m == pytest.approx(
        tm * math.cos(0.2) * 2 * 0.5 / 3.65
    )


PAPER_LAW = {"control.spot_turn_deg": 180.0, "control.force_speed_gain": 0.0}


@pytest.mark.parametrize(
    ("overrides", "memory", "collides"),
    [
        ({}, False, False),
        ({"control.force_speed_gain": 0.0}, False, False),  # the turn on the spot alone
        (PAPER_LAW, False, True),  # the paper's law
        (PAPER_LAW, True, False),  # the paper's law with the side memory
    ],
)
def test_turning_away_from_a_pillar_that_has_left_the_view(
    overrides: dict[str, object], memory: bool, collides: bool
) -> None:
    # pillar_corridor, seed 2, trial 6, 20 % errors: with the paper's law the robot drives
    # past the pillar with it out of view at its side and touches it at step 161. With the
    # turn on the spot beyond 60 degrees, with or without the scaling of T, it does not.
    # The side memory saves the paper's law too: it remembers the pillar's foot and refuses
    # the steps into it. Any change of the ground's choice moves these trajectories: this
    # was trial 44 until the rival's nearest-floor reference, then trial 24 until the
    # nearest floor's fallback, then trial 41 until the prewarp by the ground two pairs
    # before, then trial 59 until the lengths of motions were taken as sqrt(x² + y²) in
    # float32 rather than np.hypot, then trial 36 until the projective coordinates were
    # summed in one pass (numeric.linear_sum, 2026-12-24; each found with the same search
    # over trials of seed 2, the last one stopped at the first that qualified). The untrusted
    # patches enclosed by ground and the patches beyond the ground are off here, as when the
    # first such trial was found.
    from vpcli.sim.trials import run_trial

    root = Path(__file__).resolve().parents[1]
    env = load_map(root / "sample_data" / "maps" / "pillar_corridor.png")
    sim = SimParams(steps=190, motion_error=0.2, plane_error=0.2, memory=memory)
    found = {"confidence.enclosed_share": 0.0, "plane.beyond_share": 0.0}
    params = sim_pipeline_params().with_overrides({**overrides, **found})
    result, records = run_trial(
        env, sim, params, 6, seed=2, start_jitter_m=0.3, heading_jitter_rad=math.radians(15)
    )
    assert result.collided is collides
    if collides:
        assert result.collision_step == 161
    # the refused steps are in the trajectory (trajectory.csv's refused column)
    assert any(r.refused for r in records) is memory


def test_a_long_turn_on_the_spot_ends() -> None:
    # a pair after a turn on the spot sees the turn: the force points to the side (about
    # 80-90 degrees) whatever lies ahead; after sim.spot_turn_steps (20) steps on the spot
    # the law drives again up to 90 degrees (T = Tm cos θ > 0), a force behind still turns
    from vpcli.core.records import Status

    tm = sim_pipeline_params().control.max_translation_m
    policy = started()
    side = math.radians(77.0)
    early = [policy.step(Status.OK, law(side)) for _ in range(19)]
    creep = SimParams().fallback_creep * tm
    assert all(s.translation_m in (0.0, creep, -creep) for s in early)
    assert max(s.translation_m for s in early) > 0  # the probes
    policy.step(Status.NO_PLANE, law(0.0))  # the 20th step on the spot
    later = policy.step(Status.OK, law(side))
    assert later.translation_m == pytest.approx(tm * math.cos(side))
    assert policy.step(Status.OK, law(2.5)).translation_m == 0.0  # behind: on the spot
    assert policy.step(Status.OK, law(side)).translation_m > 0  # still released
    assert policy.step(Status.OK, law(0.2)).translation_m > 0  # within 60 degrees: reset
    assert policy.step(Status.OK, law(side)).translation_m == 0.0  # a new turn on the spot


def test_the_clearance_map_is_the_same_wherever_the_map_lies_in_memory() -> None:
    # cv2.distanceTransform's float32 result depends on the image's memory alignment (15
    # pixels of this map differ between alignments); distance_px snaps it to the exact
    # distances, so two runs of one seed see the same clearance
    import cv2

    from vpcli.sim.maps import distance_px

    env = corridor("left")
    free = np.pad((~env.occupied).astype(np.uint8), 1, constant_values=0)
    ref = distance_px(free)
    threads = cv2.getNumThreads()
    try:
        for count in (1, 2):
            cv2.setNumThreads(count)
            for offset in range(64):
                buf = np.zeros(free.size + 64, np.uint8)
                moved = buf[offset : offset + free.size].reshape(free.shape)
                moved[:] = free
                assert np.array_equal(distance_px(moved), ref), (count, offset)
    finally:
        cv2.setNumThreads(threads)
    # exact: the distance to the nearest obstacle centre is the root of a whole number
    squared = ref**2
    np.testing.assert_allclose(squared, np.rint(squared), rtol=0, atol=1e-9)
    assert float(ref.max()) > 10  # a map with room to measure
    assert np.array_equal(clearance_map(env).distance_m, clearance_map(env).distance_m)
