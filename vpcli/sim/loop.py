"""The closed loop: render the camera at the pose, run the core pipeline, move the robot.

Each step k: render frame k at pose k; ``Pipeline.step`` on it (as ``begin`` and
``finish``) gives the command of the pair (k-1, k); the robot policy turns it into (T, R),
which the side memory may refuse; the motion error perturbs them; the robot moves to pose
k+1 unless the move touches an obstacle, which ends the run.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from vpcli.config import PipelineParams
from vpcli.config import SimParams as SimParams
from vpcli.config import TrialParams as TrialParams
from vpcli.core.pipeline import PairStart, Pipeline, PlaneHook
from vpcli.core.records import FrameResult, ImageU8
from vpcli.sim.maps import Clearance, EnvMap, Pose, clearance_map
from vpcli.sim.memory import GroundTest, SideMemory, to_world
from vpcli.sim.policy import RobotPolicy
from vpcli.sim.render import RenderedFrame, Renderer, camera_intrinsics
from vpcli.sim.robot import first_contact, move

SIM_OVERRIDES: dict[str, object] = {
    "control.max_translation_m": 0.05,
    "control.max_rotation_rad": 0.025,
    "control.force_speed_gain": 2.0,
    "field.repulsive_weight": 3.0,
    "plane.tolerance_px": 0.3,
    "plane.tolerance_rel": 0.05,
    "frames.scale": 0.5,
    "frames.min_width_px": 160,
}
"""The simulator's own pipeline defaults over the analyze defaults (see docs/simulate.md)."""


def sim_pipeline_params(base: PipelineParams | None = None) -> PipelineParams:
    """Return the pipeline parameters the simulator uses by default."""
    return (base or PipelineParams()).with_overrides(SIM_OVERRIDES)


@dataclass(frozen=True)
class StepRecord:
    """One step of a run: the pose at frame ``step`` and the motion executed from it."""

    step: int
    time_s: float
    x_m: float
    y_m: float
    heading_rad: float
    translation_m: float
    rotation_rad: float
    theta_rad: float
    clearance_m: float
    collided: bool
    status: str
    refused: bool = False
    """The side memory refused the policy's step here: (T, R) is a turn on the spot instead."""


@dataclass(frozen=True)
class SimStep:
    """What one step produced: the record, the rendered frame and the pipeline's result."""

    record: StepRecord
    frame: RenderedFrame | None
    result: FrameResult | None
    remembered_m: npt.NDArray[np.float64] | None = None
    """The side memory's points at this step, world frame (N, 2: x, y in m); None without it."""

    @property
    def refused(self) -> bool:
        """The side memory refused the policy's step: the robot turned away on the spot instead."""
        return self.record.refused


def frame_timestamp_ns(frame_index: int, dt_s: float) -> int:
    """Return the timestamp of frame ``frame_index``: index times dt in whole nanoseconds."""
    return frame_index * round(dt_s * 1e9)


def plane_corruptor(fraction: float, rng: np.random.Generator) -> PlaneHook:
    """Return a plane hook that flips a random ``fraction`` of the plane image's pixels.

    Each pixel is flipped (255 <-> 0) independently with probability ``fraction``.
    """

    def hook(plane: ImageU8) -> ImageU8:
        flip = rng.random(plane.shape) < fraction
        out: ImageU8 = plane.copy()
        out[flip] = 255 - out[flip]
        return out

    return hook


def seeing(hook: PlaneHook | None, seen: list[ImageU8]) -> PlaneHook:
    """Return a plane hook that runs ``hook`` (if any) and appends the plane it returns."""

    def look(plane: ImageU8) -> ImageU8:
        out = hook(plane) if hook is not None else plane
        seen.append(out)
        return out

    return look


def ground_test(pair: PairStart, pipeline: Pipeline, width_px: int) -> GroundTest | None:
    """Return the plane test of a begun pair at its processed width (None: no ground)."""
    if pair.fit is None:
        return None
    scale = pipeline.tolerance_scale(width_px)
    params = pipeline.params
    return GroundTest(
        matrix=pair.fit.matrix,
        tolerance_px=params.plane.tolerance_px * scale,
        tolerance_rel=params.plane.tolerance_rel,
        least_flow_px=params.ground.min_parallax_px * scale,
    )


def side_memory(env: EnvMap, sim: SimParams, pipeline: Pipeline) -> SideMemory:
    """Return the robot's side memory for the map's camera at the pipeline's processing size."""
    intrinsics = pipeline.intrinsics or camera_intrinsics(env.camera)
    return SideMemory(
        env.camera,
        intrinsics,
        radius_m=sim.robot_radius_m,
        margin_m=sim.memory_margin_m,
        steps=sim.memory_steps,
        range_m=sim.memory_range_m,
        distance_m=sim.memory_distance_m,
    )


def perturb(value: float, error: float, rng: np.random.Generator) -> float:
    """Return value * (1 + U(-error, error)); the draw happens even when error is 0."""
    return value * (1.0 + error * (2.0 * float(rng.random()) - 1.0))


COLLISION = "collision"
"""The status of the last record of a trial that touched an obstacle."""


def step_record(
    step: int,
    dt_s: float,
    pose: Pose,
    clearance: Clearance,
    motion: tuple[float, float, float],
    status: str,
    *,
    refused: bool = False,
) -> StepRecord:
    """Return the record of the pose at frame ``step`` and the motion (T, R, θ) run from it."""
    translation_m, rotation_rad, theta_rad = motion
    return StepRecord(
        step,
        step * dt_s,
        pose.x_m,
        pose.y_m,
        pose.heading_rad,
        translation_m,
        rotation_rad,
        theta_rad,
        clearance.at(pose.x_m, pose.y_m),
        status == COLLISION,
        status,
        refused,
    )


def run(
    env: EnvMap,
    sim: SimParams,
    pipeline_params: PipelineParams,
    *,
    rng: np.random.Generator,
    start: Pose | None = None,
    renderer: Renderer | None = None,
    clearance: Clearance | None = None,
    layers: bool = False,
) -> Iterator[SimStep]:
    """Run one closed-loop trial; yield each step as it happens (the last may be a collision).

    Random draws: ``rng`` is split into a motion-error stream and a plane-error stream, so a
    seed fixes both. The yielded ``frame`` of the collision record is None.
    """
    sim.validate()
    params = pipeline_params.validate()
    renderer = renderer or Renderer(env)
    clearance = clearance or clearance_map(env)
    # the robot knows its own camera: with intrinsics the ground's normal must be near the
    # camera's down axis, so a wall that fills the view is not taken for the floor
    pipeline = Pipeline(params, layers=layers, intrinsics=camera_intrinsics(env.camera))
    motion_rng, plane_rng = rng.spawn(2)
    hook = plane_corruptor(sim.plane_error, plane_rng) if sim.plane_error > 0 else None
    memory = side_memory(env, sim, pipeline) if sim.memory else None
    seen: list[ImageU8] = []  # the plane the potential was made of (after the plane error)
    plane_hook = hook if memory is None else seeing(hook, seen)
    pose = start or env.start
    policy = RobotPolicy(sim, params.control)
    translated = True  # the step before this frame's pair moved the robot (as commanded)
    for k in range(sim.steps):
        frame = renderer.render(pose)
        seen.clear()
        # Pipeline.step, in its two halves: the side memory needs the pair's horizon cut
        pair = pipeline.begin(
            frame.image, frame_index=k, timestamp_ns=frame_timestamp_ns(k, sim.dt_s)
        )
        result = None if pair is None else pipeline.finish(pair, plane_hook)
        if result is None:
            status, cmd = "start", policy.start()
        else:
            status, cmd = result.status.value, policy.step(result.status, result.command)
        remembered, side = None, None
        if memory is not None:
            if seen and pair is not None and (translated or sim.memory_after_spot_turns):
                test = ground_test(pair, pipeline, seen[-1].shape[1]) if sim.memory_climb else None
                memory.observe(seen[-1], cut_rows=pair.cut_rows, test=test)
            side = memory.blocking_side(cmd.translation_m, cmd.rotation_rad)
            if side is not None:
                cmd = policy.refuse(cmd, side)
            remembered = to_world(memory.points, pose.x_m, pose.y_m, pose.heading_rad)
            memory.move(cmd.translation_m, cmd.rotation_rad)  # as commanded: no odometry
        t_cmd, r_cmd, theta = cmd.translation_m, cmd.rotation_rad, cmd.theta_rad
        translated = t_cmd != 0.0
        t_exec = perturb(t_cmd, sim.motion_error, motion_rng)
        r_exec = perturb(r_cmd, sim.motion_error, motion_rng)
        record = step_record(
            k, sim.dt_s, pose, clearance, (t_exec, r_exec, theta), status, refused=side is not None
        )
        yield SimStep(
            record=record,
            frame=frame,
            result=result,
            remembered_m=remembered,
        )
        nxt = move(pose, t_exec, r_exec)
        contact = first_contact(pose, nxt, clearance, radius_m=sim.robot_radius_m)
        if contact is not None:
            record = step_record(k + 1, sim.dt_s, contact, clearance, (0.0, 0.0, 0.0), COLLISION)
            yield SimStep(record=record, frame=None, result=None)
            return
        pose = nxt
