"""Quality benchmark: dominant-plane IoU, turn direction and closed-loop collision-free rates.

Renders scenes with the simulator's renderer along scripted trajectories (obstacle left,
right and ahead, a corridor, a turning robot, low and high cameras), runs the core pipeline
per setting (each flow back end with each motion model, the defaults, and the paper's exact
method), scores the dominant plane against the renderer's ground-truth floor masks, checks
the turn direction where the right answer is clear, and runs seeded closed-loop trials on
the sample maps without errors and with the paper's 20 % motion and plane errors.

Run from the repository root::

    python benchmarks/quality.py --out docs          # the full run (20-60 minutes)
    python benchmarks/quality.py --quick --out /tmp/q  # smoke test (seconds)

Writes ``benchmarks.md`` (the quality section) and ``benchmarks-quality.png`` (quality versus
speed) into ``--out``, and ``benchmarks-quality.json`` with every number.
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import math
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vpcli.config import PipelineParams  # noqa: E402
from vpcli.core.camera import CameraIntrinsics  # noqa: E402
from vpcli.core.metrics import score_frame  # noqa: E402
from vpcli.core.pipeline import Pipeline  # noqa: E402
from vpcli.core.records import Status  # noqa: E402
from vpcli.sim.appearance import Appearance, LaneMark, Light  # noqa: E402
from vpcli.sim.loop import SimParams, sim_pipeline_params  # noqa: E402
from vpcli.sim.maps import (  # noqa: E402
    CameraParams,
    EnvMap,
    MovingBox,
    Pose,
    clearance_map,
    load_map,
)
from vpcli.sim.render import Renderer, camera_intrinsics  # noqa: E402
from vpcli.sim.textures import TextureSpec  # noqa: E402
from vpcli.sim.trials import run_trial, summarise  # noqa: E402

MPP = 0.05
SIZE_M = 10.0
SAMPLE_MAPS = ("room", "corridor", "hall")

PAPER_TOML = ROOT / "docs" / "paper.toml"
"""The paper's exact method as a config file (``vpcli analyze --config docs/paper.toml``)."""


def paper_overrides() -> dict[str, object]:
    """Return the overrides of docs/paper.toml as ``{"section.key": value}``."""
    import tomllib

    data = tomllib.loads(PAPER_TOML.read_text(encoding="utf-8"))
    return {f"{sec}.{key}": value for sec, table in data.items() for key, value in table.items()}


PREVIOUS_DEFAULTS: dict[str, object] = {
    "plane.tolerance_px": 0.5,
    "plane.tolerance_rel": 0.1,
    "plane.fill_unseen": False,
}
"""The defaults before this benchmark chose them (for the before/after rows)."""

FLOWS: dict[str, dict[str, object]] = {
    "dis-medium": {"flow.method": "dis", "flow.dis_preset": "medium"},
    "dis-fast": {"flow.method": "dis", "flow.dis_preset": "fast"},
    "farneback": {"flow.method": "farneback"},
    "lk": {"flow.method": "lk"},
}
MODELS = ("homography", "affine")

TURN_MIN_OBSTACLE = 0.01
"""A frame's turn is scored when the obstacle covers at least this share of the image..."""
TURN_MIN_SIDE = 0.9
"""...and at least this share of the obstacle's pixels lies in one half of the image."""


TRUTH_DEFAULT = "floor = every pixel whose ray meets the floor first; walls, boxes, sky not"
WALL_FAIL_IOU = 0.5
"""The drive towards a wall: the floor is lost at the first frame with IoU below this."""


@dataclass(frozen=True)
class Scene:
    """A rendered sequence: frames, truth masks and, per frame, the clear turn (if any)."""

    name: str
    description: str
    images: list[np.ndarray]
    masks: list[np.ndarray]
    turns: list[int]
    """Per frame: -1 the right answer is a right turn (R < 0), +1 a left turn, 0 unclear."""
    truth: str = TRUTH_DEFAULT
    """What the truth masks cover in this scene."""
    step_m: str = "0.04"
    """The step per frame (frames are 0.1 s apart: 10 Hz)."""
    floor_fraction: list[float] = field(default_factory=list)
    """Per frame: the share of the view that is floor in the truth."""
    sky_fraction: list[float] = field(default_factory=list)
    mover_fraction: list[float] = field(default_factory=list)
    intrinsics: CameraIntrinsics | None = None
    """The rendering camera's pinhole intrinsics (what ``--camera`` would give)."""
    new: bool = False
    """One of the scenes added with issue 9 (the others are the first seven)."""
    held_out: bool = False
    """Rendered to check a choice made on another scene: listed, not in the means."""


@dataclass(frozen=True)
class SceneSpec:
    """How to build one scene: obstacles, camera, trajectory."""

    name: str
    description: str
    boxes: tuple[tuple[float, float, float, float], ...] = ()
    """Obstacles (x0, y0, x1, y1) in metres, world frame (y to the robot's left at start)."""
    camera: CameraParams = field(default_factory=CameraParams)
    start: Pose = field(default_factory=lambda: Pose(2.0, 5.0, 0.0))
    step_m: float = 0.04
    turn_rad: float = 0.0
    seed: int = 0
    sample_map: str = ""
    size_m: tuple[float, float] = (SIZE_M, SIZE_M)
    """Map extent (x, y) in metres."""
    mpp: float = MPP
    obstacle_height_m: float = 1.0
    appearance: Appearance = field(default_factory=Appearance)
    open_border: bool = False
    vehicle: MovingBox | None = None
    """A moving box whose pose is given relative to the robot's (x ahead, y left, heading):
    it drives at the robot's speed."""
    approach_m: tuple[float, float] | None = None
    """Drive straight at the first box: distance from the camera to its near face at the
    first and the last frame, spaced geometrically (smaller steps near the wall)."""
    score_turns: bool = True
    truth: str = TRUTH_DEFAULT
    new: bool = False
    held_out: bool = False
    """Rendered to check a choice made on another scene: listed, not in the means."""


STREET_CAMERA = CameraParams(height_m=1.2, pitch_deg=8.0, focal_px=300.0)
"""A car's camera: 1.2 m high, pitched 8 degrees, about 56 x 44 degrees field of view."""
ASPHALT = TextureSpec(105.0, 22.0, (1.5, 4.0, 10.0, 30.0), (0.3, 0.45, 0.35, 0.3))
PLAIN_ASPHALT = TextureSpec(105.0, 4.0, (3.0, 30.0), (0.4, 0.6))
"""Asphalt with little texture: 4 gray levels of contrast, no fine grain."""
FACADE = TextureSpec(125.0, 40.0, (8.0, 25.0, 80.0, 200.0), (0.25, 0.35, 0.35, 0.35))
"""Facades: structure from 8 cm to 2 m (no fine grain that would alias far away)."""
FLAT_SKY = TextureSpec(215.0, 0.0, (6.0,), (1.0,))
"""A textureless sky: one gray level."""
LANES = (
    LaneMark(y_m=8.0, width_m=0.12, dash_m=2.0, gap_m=3.12),  # dashed centre line
    LaneMark(y_m=4.6, width_m=0.15),  # solid edge lines
    LaneMark(y_m=11.4, width_m=0.15),
)
"""Lane marks of a 6.8 m road along x at y 4.6-11.4 m (dash cycle 5.12 m, a divisor of the
floor texture's 20.48 m period, so the dashes repeat seamlessly)."""
STREET_SIZE = (100.0, 16.0)
STREET_MPP = 0.2
STREET_FACADES = ((0.0, 0.0, 100.0, 2.6), (0.0, 13.4, 100.0, 16.0))
"""Facades 10.8 m apart along the street, parallel to the motion; the street is open at
its far end (``open_border``), so the floor and the sky go on to infinity."""
STREET_TRUTH = (
    "floor = road, lane marks and pavement up to the facades and the horizon; facades and sky not"
)


def street(
    name: str,
    description: str,
    boxes: tuple[tuple[float, float, float, float], ...] = (),
    **changes: Any,
) -> SceneSpec:
    """Return a street scene: the street's camera, size and start, open to the horizon."""
    settings: dict[str, Any] = {
        "camera": STREET_CAMERA,
        "start": Pose(5.0, 6.3, 0.0),
        "step_m": 0.25,
        "size_m": STREET_SIZE,
        "mpp": STREET_MPP,
        "open_border": True,
        "score_turns": False,
        "truth": STREET_TRUTH,
        "new": True,
    }
    return SceneSpec(name, description, boxes, **{**settings, **changes})


GLOSSY_LIGHTS = tuple(Light(x, y, 2.5) for x in (2.0, 4.0, 6.0, 8.0) for y in (2.5, 5.5))
"""Ceiling lights 2.5 m up over the 10 m room, mirrored by the glossy floor."""


def held_out_wall(
    name: str, camera: CameraParams, far_m: float, near_m: float, seed: int
) -> SceneSpec:
    """Return the wall drive at another camera and distances: held out, to check a choice."""
    return SceneSpec(
        name,
        f"the wall drive with a camera {camera.height_m:g} m high, pitched "
        f"{camera.pitch_deg:g} deg, focal {camera.focal_px:g} px, from {far_m:g} m to "
        f"{near_m:g} m",
        ((6.0, 0.0, 6.4, 10.0),),
        camera=camera,
        start=Pose(2.0, 3.8, 0.0),
        approach_m=(far_m, near_m),
        seed=seed,
        score_turns=False,
        new=True,
        held_out=True,
    )


SPECS: tuple[SceneSpec, ...] = (
    SceneSpec("left", "box ahead-left, driving straight", ((4.2, 5.25, 4.8, 6.0),), seed=1),
    SceneSpec("right", "box ahead-right, driving straight", ((4.2, 4.0, 4.8, 4.75),), seed=2),
    SceneSpec("ahead", "box straight ahead", ((4.6, 4.7, 5.2, 5.3),), seed=3),
    SceneSpec(
        "corridor",
        "1.4 m corridor, driving along it",
        ((0.0, 5.7, 10.0, 10.0), (0.0, 0.0, 10.0, 4.3)),
        seed=4,
    ),
    SceneSpec(
        "turning",
        "sample map room, arcing left (0.04 m, 0.03 rad a frame)",
        sample_map="room",
        start=Pose(1.2, 1.2, 0.6),
        turn_rad=0.03,
        seed=5,
    ),
    SceneSpec(
        "low-camera",
        "camera 0.25 m high, pitched 20 deg (far walls at the top); box left",
        ((4.0, 5.2, 4.6, 5.9),),
        camera=CameraParams(height_m=0.25, pitch_deg=20.0),
        seed=6,
    ),
    SceneSpec(
        "high-camera",
        "camera 0.8 m high, pitched 40 deg; box right",
        ((3.4, 4.1, 4.0, 4.75),),
        camera=CameraParams(height_m=0.8, pitch_deg=40.0),
        seed=7,
    ),
    street(
        "street-sky",
        "street between 12 m facades, open to a textureless sky at infinity; 0.25 m a frame",
        STREET_FACADES,
        seed=8,
        obstacle_height_m=12.0,
        appearance=Appearance(floor=ASPHALT, wall=FACADE, sky=FLAT_SKY, lane_marks=LANES),
    ),
    street(
        "facades",
        "narrow street, 15 m facades 5 m apart either side, parallel to the motion",
        ((0.0, 0.0, 100.0, 5.5), (0.0, 10.5, 100.0, 16.0)),
        camera=replace(STREET_CAMERA, pitch_deg=5.0),
        start=Pose(5.0, 8.0, 0.0),
        seed=9,
        obstacle_height_m=15.0,
        appearance=Appearance(floor=ASPHALT, wall=FACADE, sky=FLAT_SKY),
    ),
    street(
        "plain-road",
        "open road with little texture (contrast 4 gray levels) and lane marks; sky",
        seed=10,
        appearance=Appearance(floor=PLAIN_ASPHALT, sky=FLAT_SKY, lane_marks=LANES),
        truth="floor = road and lane marks up to the horizon; sky not",
    ),
    street(
        "vehicle-ahead",
        "a 4.2 x 1.8 x 1.5 m vehicle 8 m ahead in the lane, driving at the camera's speed",
        step_m=0.3,
        seed=11,
        appearance=Appearance(floor=ASPHALT, sky=FLAT_SKY, lane_marks=LANES),
        vehicle=MovingBox(8.0 + 2.1, 0.0, 0.0),
        truth="floor = road and lane marks; the vehicle (RenderedFrame.mover_mask) and sky not",
    ),
    street(
        "large-steps",
        "the street at 0.6 m a frame (6 m/s at 10 Hz): floor flow 13-28 px at row 160, "
        "31-51 px at row 200, 58-82 px at the bottom row",
        STREET_FACADES,
        step_m=0.6,
        seed=12,
        obstacle_height_m=12.0,
        appearance=Appearance(floor=ASPHALT, wall=FACADE, sky=FLAT_SKY, lane_marks=LANES),
    ),
    SceneSpec(
        "wall-drive",
        "drive straight at a wall across the view, from 2 m to 0.39 m "
        "(the wall's share of the view 13 % to 90 %)",
        ((6.0, 0.0, 6.4, 10.0),),
        start=Pose(2.0, 3.8, 0.0),
        approach_m=(2.0, 0.39),
        seed=13,
        score_turns=False,
        new=True,
    ),
    held_out_wall(
        "wall-drive-low", CameraParams(height_m=0.25, pitch_deg=15.0, focal_px=260.0), 2.5, 0.35, 21
    ),
    held_out_wall(
        "wall-drive-high", CameraParams(height_m=0.6, pitch_deg=40.0, focal_px=320.0), 1.8, 0.45, 22
    ),
    SceneSpec(
        "low-wide-glossy",
        "camera 0.12 m high, focal 150 px, barrel k1 -0.08 (about 100 deg wide), over a "
        "glossy floor mirroring 8 ceiling lights; 3.5 m walls, box ahead-left",
        ((3.6, 5.3, 4.2, 6.1),),
        camera=CameraParams(height_m=0.12, pitch_deg=6.0, focal_px=150.0, distortion_k1=-0.08),
        start=Pose(1.5, 4.6, 0.0),
        step_m=0.03,
        seed=14,
        obstacle_height_m=3.5,
        appearance=Appearance(
            floor=TextureSpec(125.0, 22.0, (1.5, 4.0, 10.0, 30.0), (0.3, 0.45, 0.35, 0.3)),
            lights=GLOSSY_LIGHTS,
            gloss=0.85,
        ),
        truth="floor = the floor including its highlights (they are reflections on it); "
        "walls and the box not",
        new=True,
    ),
)


def _grid(
    boxes: Sequence[tuple[float, float, float, float]],
    size_m: tuple[float, float] = (SIZE_M, SIZE_M),
    mpp: float = MPP,
) -> np.ndarray:
    """Return an occupancy grid (row 0 = top = high y) of the open rectangle with boxes."""
    n = round(size_m[1] / mpp)
    occ = np.zeros((n, round(size_m[0] / mpp)), bool)
    for x0, y0, x1, y1 in boxes:
        c0, c1 = round(x0 / mpp), round(x1 / mpp)
        r0, r1 = n - round(y1 / mpp), n - round(y0 / mpp)
        occ[max(r0, 0) : r1, max(c0, 0) : c1] = True
    return occ


def build_env(spec: SceneSpec, *, with_boxes: bool = True) -> EnvMap:
    """Return the scene's map (without its boxes when ``with_boxes`` is False)."""
    if spec.sample_map:
        env = load_map(ROOT / "sample_data" / "maps" / f"{spec.sample_map}.png")
        return replace(env, texture_seed=spec.seed)
    return EnvMap(
        name=spec.name,
        occupied=_grid(spec.boxes if with_boxes else (), spec.size_m, spec.mpp),
        metres_per_pixel=spec.mpp,
        start=spec.start,
        camera=spec.camera,
        obstacle_height_m=spec.obstacle_height_m,
        texture_seed=spec.seed,
        appearance=spec.appearance,
        open_border=spec.open_border,
    )


def approach_poses(spec: SceneSpec, frames: int) -> list[Pose]:
    """Return the poses of a drive along +x at the first box, geometrically spaced."""
    assert spec.approach_m is not None
    far, near = spec.approach_m
    face_x = spec.boxes[0][0] - spec.camera.forward_offset_m
    ratios = [1.0] if frames < 2 else [k / (frames - 1) for k in range(frames)]
    return [Pose(face_x - far * (near / far) ** r, spec.start.y_m, 0.0) for r in ratios]


def vehicle_at(spec: SceneSpec, pose: Pose) -> tuple[MovingBox, ...]:
    """Return the scene's vehicle in the world frame at a robot pose (none if it has none)."""
    v = spec.vehicle
    if v is None:
        return ()
    c, s_ = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
    return (
        replace(
            v,
            x_m=pose.x_m + v.x_m * c - v.y_m * s_,
            y_m=pose.y_m + v.x_m * s_ + v.y_m * c,
            heading_rad=pose.heading_rad + v.heading_rad,
        ),
    )


def render_scene(spec: SceneSpec, frames: int) -> Scene:
    """Render the scripted trajectory; derive each frame's clear turn from the boxes' pixels."""
    env = build_env(spec)
    renderer = Renderer(env)
    scored = spec.boxes and spec.score_turns
    empty = Renderer(build_env(spec, with_boxes=False)) if scored else None
    pose = spec.start if not spec.sample_map else env.start
    planned = approach_poses(spec, frames) if spec.approach_m else []
    images, masks, turns = [], [], []
    floor_fraction, sky_fraction, mover_fraction = [], [], []
    for k in range(frames):
        if planned:
            pose = planned[k]
        frame = renderer.render(pose, vehicle_at(spec, pose))
        images.append(frame.image)
        masks.append(frame.floor_mask)
        floor_fraction.append(float(np.mean(frame.floor_mask > 0)))
        sky_fraction.append(
            float(np.mean(frame.sky_mask > 0)) if frame.sky_mask is not None else 0.0
        )
        mover_fraction.append(
            float(np.mean(frame.mover_mask > 0)) if frame.mover_mask is not None else 0.0
        )
        turn = 0
        if empty is not None:
            box = (empty.render(pose).floor_mask > 0) & (frame.floor_mask == 0)
            n = int(box.sum())
            if n >= TURN_MIN_OBSTACLE * box.size:
                half = box.shape[1] // 2
                left = int(box[:, :half].sum())
                if left >= TURN_MIN_SIDE * n:
                    turn = -1  # obstacle on the left: turn right
                elif n - left >= TURN_MIN_SIDE * n:
                    turn = 1
        turns.append(turn)
        mid = pose.heading_rad + spec.turn_rad / 2
        pose = Pose(
            pose.x_m + spec.step_m * math.cos(mid),
            pose.y_m + spec.step_m * math.sin(mid),
            pose.heading_rad + spec.turn_rad,
        )
    step = "0.04" if spec.sample_map else f"{spec.step_m:g}"
    if planned and len(planned) > 1:
        steps = [b.x_m - a.x_m for a, b in itertools.pairwise(planned)]
        step = f"{steps[0]:.3f} to {steps[-1]:.3f}"
    return Scene(
        spec.name,
        spec.description,
        images,
        masks,
        turns,
        truth=spec.truth,
        step_m=step,
        floor_fraction=floor_fraction,
        sky_fraction=sky_fraction,
        mover_fraction=mover_fraction,
        intrinsics=camera_intrinsics(renderer.camera),
        new=spec.new,
        held_out=spec.held_out,
    )


@dataclass
class SceneResult:
    """Scores of one setting on one scene."""

    scene: str
    mean_iou: float
    min_iou: float
    frames: int
    no_plane: int
    turn_frames: int
    turn_right: int
    seconds: float
    step_s: list[float] = field(default_factory=list)
    """Time of each analysed step (median-based frames/s resists a shared machine's bursts)."""
    iou_frames: list[int] = field(default_factory=list)
    ious: list[float] = field(default_factory=list)
    """Per analysed frame (``iou_frames``): the IoU of the plane against the truth."""


def run_setting(params: PipelineParams, scene: Scene, *, intrinsics: bool = False) -> SceneResult:
    """Run the pipeline over a scene; score IoU per frame and the turn where it is clear.

    ``intrinsics``: give the pipeline the rendering camera's intrinsics, as ``--camera``.
    """
    pipeline = Pipeline(params, layers=True, intrinsics=scene.intrinsics if intrinsics else None)
    ious: list[float] = []
    iou_frames: list[int] = []
    no_plane = turn_frames = turn_right = 0
    elapsed = 0.0
    steps: list[float] = []
    for k, image in enumerate(scene.images):
        t0 = time.perf_counter()
        result = pipeline.step(image, frame_index=k, timestamp_ns=k * 100_000_000)
        dt = time.perf_counter() - t0
        elapsed += dt
        if result is None:
            continue
        steps.append(dt)
        assert result.layers is not None
        truth = scene.masks[k]
        if pipeline.rectifier is not None:  # the plane is in the rectified frame
            truth = pipeline.rectifier.apply_mask(truth)
        score = score_frame(result.layers.dominant_plane, truth, frame_index=k, timestamp_ns=k)
        ious.append(score.iou)
        iou_frames.append(k)
        no_plane += result.status is Status.NO_PLANE
        if scene.turns[k]:
            turn_frames += 1
            r = result.command.rotation_rad
            turn_right += result.status is Status.OK and r * scene.turns[k] > 0
    return SceneResult(
        scene=scene.name,
        mean_iou=float(np.mean(ious)) if ious else 0.0,
        min_iou=float(np.min(ious)) if ious else 0.0,
        frames=len(ious),
        no_plane=no_plane,
        turn_frames=turn_frames,
        turn_right=turn_right,
        seconds=elapsed,
        step_s=steps,
        iou_frames=iou_frames,
        ious=ious,
    )


WITH_INTRINSICS = "intrinsics"
"""Not a parameter: a setting with this key set runs with the rendering camera's intrinsics."""
WITH_INTRINSICS_SETTING = "defaults + intrinsics (--camera)"


def settings() -> dict[str, dict[str, object]]:
    """Return the settings compared: defaults, each model x flow, the paper's method."""
    out: dict[str, dict[str, object]] = {"defaults": {}}
    out["previous defaults (0.5 px + 0.1 |u|, no fill_unseen)"] = dict(PREVIOUS_DEFAULTS)
    out["defaults without fill_unseen"] = {"plane.fill_unseen": False}
    out["defaults + backward flow"] = {"flow.direction": "backward"}
    out["defaults + backward, no fill_unseen"] = {
        "flow.direction": "backward",
        "plane.fill_unseen": False,
    }
    out["defaults at scale 1"] = {"frames.scale": 1.0}
    out[WITH_INTRINSICS_SETTING] = {WITH_INTRINSICS: True}
    for model in MODELS:
        for flow, overrides in FLOWS.items():
            out[f"{model} + {flow}"] = {**overrides, "plane.model": model}
    for seed in FIT_SEEDS:
        out[f"defaults, plane.seed {seed}"] = {"plane.seed": seed}
        out[f"defaults + intrinsics, plane.seed {seed}"] = {
            "plane.seed": seed,
            WITH_INTRINSICS: True,
        }
    out["paper (docs/paper.toml)"] = paper_overrides()
    return out


FIT_SEEDS = (1, 2, 3)
"""The robust fit's other seeds measured as settings of their own (the defaults' is 0): one
pair at the edge of a decision can go the other way, and with it the pairs after it."""


def closed_loop(
    maps: Sequence[str], *, trials: int, steps: int, error: float, seed: int = 1
) -> list[dict[str, Any]]:
    """Collision-free rates of seeded trials per sample map, without errors and with them.

    Trials start from the map's start pose jittered by up to 0.3 m and 15 degrees, as in
    ``benchmarks/sim_rates.py``; the pipeline runs with the simulator's parameters
    (``vpcli simulate``'s defaults).
    """
    params = sim_pipeline_params()
    rows = []
    for name in maps:
        env = load_map(ROOT / "sample_data" / "maps" / f"{name}.png")
        renderer = Renderer(env)
        clearance = clearance_map(env)
        for err in (0.0, error):
            sim = SimParams(steps=steps, motion_error=err, plane_error=err)
            results = [
                run_trial(
                    env,
                    sim,
                    params,
                    i,
                    seed=seed,
                    start_jitter_m=0.3,
                    heading_jitter_rad=math.radians(15.0),
                    renderer=renderer,
                    clearance=clearance,
                )[0]
                for i in range(trials)
            ]
            summary = summarise(results)
            summary.update(
                {
                    "map": name,
                    "error": err,
                    "collided_trials": [r.trial for r in results if r.collided],
                }
            )
            rows.append(summary)
            print(
                f"closed loop {name} error {err:.0%}: "
                f"{summary['collision_free']}/{trials} collision-free",
                flush=True,
            )
    return rows


def draw_chart(points: Sequence[tuple[str, float, float, float]]) -> Figure:
    """Return the chart: mean IoU (dot) down to the worst scene's IoU (bar) against frames/s."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import LogLocator, MultipleLocator, NullFormatter, ScalarFormatter

    fig = Figure(figsize=(11, 5.8), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    palette = colormaps["tab20"]
    colours = [palette((2 * i) % 20 + (2 * i) // 20 % 2) for i in range(len(points))]
    handles = []
    for i, (name, mean_iou, worst, fps) in enumerate(points):
        ax.vlines(fps, worst, mean_iou, color=colours[i], lw=2, zorder=2)
        ax.plot([fps], [mean_iou], "o", ms=8, color=colours[i], zorder=3)
        ax.plot([fps], [worst], "_", ms=10, mew=2, color=colours[i], zorder=3)
        ax.annotate(
            str(i + 1),
            (fps, mean_iou),
            xytext=(5, 4),
            textcoords="offset points",
            fontsize=8,
            color=colours[i],
        )
        handles.append(Line2D([], [], color=colours[i], marker="o", lw=2, label=f"{i + 1}  {name}"))
    ax.axhline(0.92, color="#2e7d32", lw=1, ls="--", zorder=1)
    ax.axhline(0.85, color="#e65100", lw=1, ls=":", zorder=1)
    handles += [
        Line2D([], [], color="#2e7d32", ls="--", label="target for the mean IoU (issue 9), 0.92"),
        Line2D([], [], color="#e65100", ls=":", label="target for the worst scene (issue 9), 0.85"),
    ]
    ax.set_xscale("log")
    speeds = [fps for *_, fps in points if fps > 0]
    if speeds:  # at least a factor of 3 wide: differences of a few % are the machine's noise
        low, high = min(speeds), max(speeds)
        pad = max(1.0, (3.0 * low / high) ** 0.5)
        ax.set_xlim(low / pad, high * pad)
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 4.0, 5.0, 7.0)))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylim(0.0, 1.0)
    ax.yaxis.set_major_locator(MultipleLocator(0.1))
    ax.grid(True, which="both", color="#e4e4e4", lw=0.7)
    ax.set_axisbelow(True)
    ax.set_xlabel("pipeline speed (frames per second, log scale; core pipeline only)")
    ax.set_ylabel("IoU of the floor (dominant plane) against the truth")
    ax.set_title(
        "Quality versus speed: dot = mean IoU over the scenes, bar down to the worst scene"
    )
    ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
        fontsize=8,
    )
    return fig


def machine() -> str:
    """Return a one-line description of this machine."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (
        f"{cpu}, {os.cpu_count()} logical cores (shared with other jobs; load average "
        f"{load} at the end of the run), "
        f"{platform.system()} {platform.release()}, Python {platform.python_version()}, "
        f"OpenCV {cv2.__version__}, numpy {np.__version__}"
    )


def wall_measure(result: SceneResult, scene: Scene) -> dict[str, Any]:
    """Where the floor is lost on a drive towards a wall: the first frame with IoU < 0.5.

    Returns the frame, the floor's and the wall's share of the view there, and the smallest
    floor share at which the IoU was still >= 0.5 before it (``held_to``; the smallest
    floor share of the drive when the IoU never fell below 0.5, with ``lost`` False).
    """
    held = None
    for k, iou in zip(result.iou_frames, result.ious, strict=True):
        floor = scene.floor_fraction[k]
        if iou < WALL_FAIL_IOU:
            return {
                "lost": True,
                "frame": k,
                "floor_fraction": floor,
                "wall_fraction": 1.0 - floor - scene.sky_fraction[k],
                "iou": iou,
                "held_to_floor_fraction": held,
            }
        held = floor if held is None else min(held, floor)
    return {
        "lost": False,
        "frame": None,
        "floor_fraction": None,
        "wall_fraction": None,
        "iou": None,
        "held_to_floor_fraction": held,
    }


def evaluate_settings(
    scenes: Sequence[Scene],
    table: dict[str, dict[str, object]],
    *,
    base: PipelineParams | None = None,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Run every setting over every scene; return one row per setting."""
    rows = []
    for name, overrides in table.items():
        given = {k: v for k, v in overrides.items() if k != WITH_INTRINSICS}
        params = (base or PipelineParams()).with_overrides(given)
        known = bool(overrides.get(WITH_INTRINSICS, False))
        per_scene = [run_setting(params, s, intrinsics=known) for s in scenes]
        step_s = [t for r in per_scene for t in r.step_s]
        median_s = float(np.median(step_s)) if step_s else 0.0
        judged = [r for r, s in zip(per_scene, scenes, strict=True) if not s.held_out]
        turn_frames = sum(r.turn_frames for r in judged)
        old = [r.mean_iou for r, s in zip(per_scene, scenes, strict=True) if not s.new]
        new = [
            r.mean_iou for r, s in zip(per_scene, scenes, strict=True) if s.new and not s.held_out
        ]
        row = {
            "setting": name,
            "overrides": dict(overrides),
            "mean_iou": float(np.mean([r.mean_iou for r in judged])),
            "mean_iou_first7": float(np.mean(old)) if old else None,
            "mean_iou_new": float(np.mean(new)) if new else None,
            "wall_drive": {
                s.name: wall_measure(r, s)
                for r, s in zip(per_scene, scenes, strict=True)
                if s.name.startswith("wall-drive")
            },
            "worst_scene_iou": min(r.mean_iou for r in judged),
            "worst_scene": min(judged, key=lambda r: r.mean_iou).scene,
            "fps": 1.0 / median_s if median_s > 0 else 0.0,
            "turn_frames": turn_frames,
            "turn_right": sum(r.turn_right for r in judged),
            "turn_accuracy": (
                sum(r.turn_right for r in judged) / turn_frames if turn_frames else 0.0
            ),
            "no_plane_frames": sum(r.no_plane for r in judged),
            "scenes": {
                r.scene: {k: v for k, v in r.__dict__.items() if k != "step_s"} for r in per_scene
            },
        }
        rows.append(row)
        log(
            f"{name:60s} mean IoU {row['mean_iou']:.3f} worst {row['worst_scene_iou']:.3f} "
            f"({row['worst_scene']}) turn {row['turn_accuracy']:.1%} of {turn_frames} "
            f"{row['fps']:.0f} frames/s"
        )
    return rows


def _cell(text: str) -> str:
    """Escape the pipes of a Markdown table cell."""
    return text.replace("|", "\\|")


def markdown(
    rows: Sequence[dict[str, Any]],
    scenes: Sequence[Scene],
    loop_rows: Sequence[dict[str, Any]],
    *,
    command: str,
    note: str = "",
    frames: int,
    trials: int,
    steps: int,
) -> str:
    """Return the quality section of docs/benchmarks.md."""
    today = datetime.date.today().isoformat()
    out = [
        "# Benchmarks",
        "",
        "Speed and memory: [benchmarks-speed.md](benchmarks-speed.md). Start-up time: "
        "[benchmarks-startup.md](benchmarks-startup.md). What each piece of the ground "
        "finder is worth, one switched off at a time: "
        "[benchmarks-ablation.md](benchmarks-ablation.md). Closed-loop collision-free rates "
        "(50 seeded trials of 500 steps per map, 20 % errors): "
        "[simulate.md](simulate.md#closed-loop-at-500-steps-with-the-current-defaults). "
        "This page: quality.",
        "",
        "## Quality of the dominant plane, turn direction, closed loop",
        "",
        f"Produced by `{command}` on {today}; machine: {machine()}.{note}",
        "",
        f"Scenes rendered by the simulator's renderer (`vpcli/sim/render.py`, 320x240, "
        f"focal 300 px unless said) along scripted trajectories, {frames} frames each, "
        "10 frames/s, scored against the renderer's exact floor masks (IoU of the floor "
        "class, `vpcli/core/metrics.py`, truth resized to processing resolution). The "
        "first seven are the scenes the defaults were chosen on; the others (marked new) "
        "came with issue 9 (real footage: streets, a vehicle ahead, a low wide-angle camera). "
        "The scenes marked held out are in no mean, total or worst scene: they were rendered "
        "on 2026-12-24 after the rival's distinctness test was chosen on wall-drive, to check "
        "that choice at two other cameras:",
        "",
        "| scene | what | step per frame, m | truth covers |",
        "|---|---|---|---|",
    ]
    out += [
        f"| {s.name}{' (new)' if s.new else ''}{' (held out)' if s.held_out else ''} | "
        f"{s.description} | {s.step_m} | {s.truth} |"
        for s in scenes
    ]
    out += [
        "",
        "Turn direction: a frame counts where the right answer is clear, i.e. the boxes "
        f"(pixels that are floor in the same view without the boxes) cover at least "
        f"{TURN_MIN_OBSTACLE:.0%} of the image and at least {TURN_MIN_SIDE:.0%} of them lie in "
        "one half: box on the left, the right answer is R < 0 (turn right), and vice versa. "
        "A frame without a plane (T = R = 0) counts as wrong.",
        "",
        "Frames/s: the core pipeline alone (`Pipeline.step` on in-memory frames at 320x240, "
        "OpenCV's own threading), 1 / the median time of a step over every scene, so the "
        "bursts of other jobs on the shared machine weigh less; not decoding or writing. "
        "The machine was heavily shared during the run: read frames/s as rough ratios.",
        "",
        f"Intrinsics ('{WITH_INTRINSICS_SETTING}'): the rendering camera's, as `--camera` "
        "gives them, with its distortion k1 as the fifth number; the pipeline then rectifies "
        "the frames of the distorted low-wide-glossy camera, and that scene's truth is "
        "rectified the same way before scoring ([inputs.md](inputs.md), lens distortion). "
        "Until 2026-12-23 the coefficients were ignored: 0.914 on that scene with the pinhole "
        "K on the bent frames. Rectified, its first ten pairs found no ground until "
        "2026-12-24 (0.649): no candidate explained 30 % of the region's trusted samples "
        "(`ground.min_region_support`), their median residual to every candidate was 1-2 px, "
        "and without a previous ground there was no prediction to prewarp with. Such pairs "
        "are now measured again, prewarped by their best candidate (`flow.remeasure`, "
        "[method.md](method.md#finding-the-ground)). Rendered through a pinhole lens the same "
        "scene scores 0.79, with or without K.",
        "",
        "### Quality versus speed",
        "",
        "Mean IoU is over all the scenes of the run, old and new, but the held-out ones; "
        "the next two columns split it into the first seven scenes and the new ones. "
        "The settings named `plane.seed S` are the defaults with the robust fit's other "
        "draws (the defaults' seed is 0): how far one setting's figures move between draws.",
        "",
        "| setting | mean IoU | first 7 | new | worst scene (IoU) | turn right | "
        "frames w/o plane | frames/s |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def _opt(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    for r in rows:
        out.append(
            f"| {_cell(r['setting'])} | {r['mean_iou']:.3f} | {_opt(r['mean_iou_first7'])} | "
            f"{_opt(r['mean_iou_new'])} | {r['worst_scene']} "
            f"({r['worst_scene_iou']:.3f}) | {r['turn_right']}/{r['turn_frames']} "
            f"({r['turn_accuracy']:.1%}) | {r['no_plane_frames']} | {r['fps']:.0f} |"
        )
    out += [
        "",
        "![quality versus speed](benchmarks-quality.png)",
        "",
        "### Mean IoU per scene",
        "",
        "| setting | " + " | ".join(s.name for s in scenes) + " |",
        "|---|" + "---|" * len(scenes),
    ]
    for r in rows:
        cells = " | ".join(f"{r['scenes'][s.name]['mean_iou']:.3f}" for s in scenes)
        out.append(f"| {_cell(r['setting'])} | {cells} |")
    walls = [s for s in scenes if s.name.startswith("wall-drive")]
    for wall in walls:
        fl = wall.floor_fraction
        out += [
            "",
            f"### Drive towards a wall ({wall.name})",
            "",
            f"The camera drives straight at a wall across the whole view; the floor's share "
            f"of the view falls from {fl[0]:.0%} to {fl[-1]:.0%} (the wall's rises from "
            f"{1 - fl[0] - wall.sky_fraction[0]:.0%} to {1 - fl[-1] - wall.sky_fraction[-1]:.0%}). "
            f"The floor is lost at the first frame whose IoU falls below {WALL_FAIL_IOU}; "
            "'held to' is the smallest floor share at which the IoU was still at least "
            f"{WALL_FAIL_IOU} before that. The target of issue 9: the floor stays the plane "
            "until it covers under 15 % of the view.",
            "",
            "| setting | floor lost at: floor share (wall share), frame | held to floor share |",
            "|---|---|---|",
        ]
        for r in rows:
            m = r["wall_drive"][wall.name]
            held = m["held_to_floor_fraction"]
            held_s = "-" if held is None else f"{held:.0%}"
            if m["lost"]:
                lost = f"{m['floor_fraction']:.0%} ({m['wall_fraction']:.0%}), frame {m['frame']}"
            else:
                lost = f"not lost (IoU >= {WALL_FAIL_IOU} down to {fl[-1]:.0%} floor)"
            out.append(f"| {_cell(r['setting'])} | {lost} | {held_s} |")
    out += EXPLORATION.splitlines()
    if loop_rows:
        out += [
            "",
            "### Closed loop: collision-free trials",
            "",
            f"{trials} seeded trials per sample map and error setting, {steps} steps "
            "(0.1 s) each, start pose jittered by up to 0.3 m and 15 degrees, the pipeline "
            "with `vpcli simulate`'s parameters; errors: each step's T and R multiplied by "
            "1 + U(-e, e) and a random fraction e of the plane's pixels flipped (the paper's "
            "Fig. 9-11).",
            "",
            "| map | errors (motion, plane) | collision-free | mean distance m | min clearance m |",
            "|---|---|---|---|---|",
        ]
        for r in loop_rows:
            out.append(
                f"| {r['map']} | {r['error']:.0%}, {r['error']:.0%} | "
                f"{r['collision_free']}/{r['trials']} ({r['collision_free_rate']:.0%}) | "
                f"{r['mean_distance_m']:.1f} | {r['min_clearance_m']:.3f} |"
            )
    return "\n".join(out) + "\n"


EXPLORATION = """
### How the defaults were chosen

Explored with the same scenes (40 frames each) on 2026-12-12, one change at a time over
the then defaults (DIS medium, homography, forward flow, 0.5 px + 0.1 |u|, clean 2,
scale 0.5); mean IoU / worst scene / turn right:

| change | mean IoU | worst scene | turn right |
|---|---|---|---|
| none (the previous defaults) | 0.903 | 0.805 | 91.0 % |
| repulsive weight 2, 4, 8, 16; attractive weight 0 | 0.903 | 0.805 | 87-89 % |
| backward flow (t to t-1) | 0.933 | 0.872 | 92.9 % |
| backward + tolerance 0.3 px | 0.944 | 0.891 | 93.6 % |
| backward + 0.3 px + 0.15 \\|u\\| | 0.940 | 0.887 | 96.8 % |
| backward + 0.3 px + 0.2 \\|u\\| | 0.936 | 0.886 | 96.8 % |
| backward + 0.4 px + 0.15 \\|u\\| | 0.934 | 0.879 | 95.5 % |
| backward + 0.3 px + RANSAC threshold ratio 1.0 | 0.941 | 0.886 | 95.5 % |
| approx. backward (*) + RANSAC threshold ratio 1.0 | 0.924 | 0.852 | 94.2 % |
| approx. backward (*) + clean_px 4 / sigma 6 / sigma 24 | 0.929 | 0.86 | 91.7-92.9 % |
| approx. backward (*) + scale 1 | 0.946 | 0.885 | 95.5 % (51 frames/s) |
| 0.3 px + 0.15 \\|u\\| (forward, the new default) | 0.921 | 0.841 | 93.6 % |
| ... + fill_unseen | 0.937 | 0.888 | 96.8 % |
| ... + RANSAC 1.0 / 0.2 \\|u\\| / sigma 24 / clean 4 | 0.919-0.927 | 0.83-0.86 | 91.7-95.5 % |

(*) measured with a first prototype of backward flow (the t to t-1 flow negated and used as
forward flow), before the exact version in `vpcli/core/refine.py`.

Backward flow and `fill_unseen` both remove the false obstacle band along the bottom edge
(pixels whose floor leaves the image, so their flow cannot be measured). `fill_unseen` is
on by default since 2026-12-12 (issue 5). Before that the closed loop, as the simulator
was tuned (repulsive weight 12), relied on that band as a constant forward push: with
`fill_unseen` on, the robot's rotations saturated at Rm and it drifted in an open room
(`tests/test_sim_loop.py` failed). The simulator's repulsive weight is now 3, so the
forward push comes from the attractive term -u-hat, as in the paper (screened on the
corridor with 20 % errors, 10 trials x 300 steps: weight 1 0/3 (3 trials), 2 5/10,
3 10/10, 4 10/10, 6 4/10; 50 trials: 3 49/50, 4 46/50; a larger Rm, 0.05 or 0.1, made
the robot spin on the spot, 0.2-0.7 m in 30 s, so it stays 0.025). Backward flow moves
the band to the top edge, where it pushes the robot backwards; it stays off. The
tolerance change does not reach the closed loop (the simulator sets its own tolerance).
"""


def keep_realdata_section(doc: Path, text: str) -> str:
    """Return the new page with the old one's real-footage section (realdata.py's) and the
    notes written after it, from its start marker to the end of the page."""
    start, end = "<!-- realdata:start", "<!-- realdata:end -->"
    old = doc.read_text(encoding="utf-8") if doc.exists() else ""
    if start not in old or end not in old:
        return text
    kept = old[old.index(start) :].rstrip("\n")
    return text.rstrip("\n") + "\n\n" + kept + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write its files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs"))
    ap.add_argument("--quick", action="store_true", help="tiny run for the test suite")
    ap.add_argument("--frames", type=int, default=40, help="frames per scene")
    ap.add_argument("--trials", type=int, default=50, help="closed-loop trials per map")
    ap.add_argument("--steps", type=int, default=150, help="steps per closed-loop trial")
    ap.add_argument("--error", type=float, default=0.2)
    ap.add_argument("--no-loop", action="store_true", help="skip the closed-loop trials")
    ap.add_argument(
        "--loop-from",
        type=Path,
        nargs="*",
        default=None,
        help="read closed-loop rows from JSON files (lists of rows) instead of running them",
    )
    ap.add_argument("--scenes", nargs="*", default=None, help="scene names (default: all)")
    ap.add_argument(
        "--settings", nargs="*", default=None, help="setting names (default: all), e.g. defaults"
    )
    ap.add_argument(
        "--chart-only",
        action="store_true",
        help="redraw benchmarks-quality.png from the benchmarks-quality.json in --out",
    )
    args = ap.parse_args(argv)
    if args.chart_only:
        saved = json.loads((args.out / "benchmarks-quality.json").read_text(encoding="utf-8"))
        points = [
            (r["setting"], r["mean_iou"], r["worst_scene_iou"], r["fps"]) for r in saved["settings"]
        ]
        draw_chart(points).savefig(args.out / "benchmarks-quality.png")
        return 0
    specs = [s for s in SPECS if args.scenes is None or s.name in args.scenes]
    frames, trials, steps, maps = args.frames, args.trials, args.steps, list(SAMPLE_MAPS)
    table = settings()
    if args.settings is not None:
        unknown = set(args.settings) - set(table)
        if unknown:
            ap.error(f"unknown settings {sorted(unknown)}; known: {sorted(table)}")
        table = {k: v for k, v in table.items() if k in args.settings}
    if args.quick:
        quick = specs[:2] + [s for s in specs if s.name == "wall-drive"]
        specs, frames, trials, steps, maps = quick, 6, 2, 20, maps[:1]
        table = {k: v for k, v in table.items() if k in ("defaults", "homography + lk")}
        table["paper"] = paper_overrides()
    scenes = [render_scene(s, frames) for s in specs]
    rows = evaluate_settings(scenes, table)
    if args.loop_from:
        loop_rows = [r for p in args.loop_from for r in json.loads(p.read_text())]
        trials = int(loop_rows[0]["trials"]) if loop_rows else trials
    elif args.no_loop:
        loop_rows = []
    else:
        loop_rows = closed_loop(maps, trials=trials, steps=steps, error=args.error)
    given = argv if argv is not None else sys.argv[1:]
    command = "python benchmarks/quality.py " + shlex.join(given)
    args.out.mkdir(parents=True, exist_ok=True)
    note = ""
    if args.loop_from:
        note = (
            " The closed-loop rows by this script's closed_loop() with the same "
            "arguments, run as one process per map and merged with --loop-from, which "
            "gives the same numbers as running without it."
        )
    text = markdown(
        rows,
        scenes,
        loop_rows,
        command=command.strip(),
        note=note,
        frames=frames,
        trials=trials,
        steps=steps,
    )
    doc = args.out / "benchmarks.md"
    text = keep_realdata_section(doc, text)
    doc.write_text(text, encoding="utf-8")
    chart = draw_chart(
        [(r["setting"], r["mean_iou"], r["worst_scene_iou"], r["fps"]) for r in rows]
    )
    chart.savefig(args.out / "benchmarks-quality.png")
    (args.out / "benchmarks-quality.json").write_text(
        json.dumps({"settings": rows, "closed_loop": loop_rows}, indent=2) + "\n",
        encoding="utf-8",
    )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
