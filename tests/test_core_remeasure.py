"""A pair without a ground and without a prediction is measured again (flow.remeasure)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tests.test_benchmarks_quality import load_benchmark
from vpcli.config import PipelineParams
from vpcli.core import Pipeline, Status

ROOT = Path(__file__).resolve().parents[1]
# the 320x240 scenes processed at 160x120, where the first pairs find no ground unwarped
AT_160 = {"frames.min_width_px": 160}
ON = PipelineParams().with_overrides({**AT_160, "flow.remeasure": True})
OFF = PipelineParams().with_overrides({**AT_160, "flow.remeasure": False})


def _quality() -> Any:
    """benchmarks/quality.py, whose scenes these are."""
    return load_benchmark()


def _run(
    params: PipelineParams, name: str, frames: int, *, intrinsics: bool
) -> tuple[list[tuple[Status, float]], Pipeline]:
    """Return (status, IoU with the rendered floor) per pair of a quality scene; the pipeline."""
    q = _quality()
    spec = next(s for s in q.SPECS if s.name == name)
    scene = q.render_scene(spec, frames)
    pipeline = Pipeline(params, layers=True, intrinsics=scene.intrinsics if intrinsics else None)
    out = []
    for k, image in enumerate(scene.images):
        r = pipeline.step(image, frame_index=k, timestamp_ns=k * 100_000_000)
        if r is None:
            continue
        assert r.layers is not None
        plane = r.layers.dominant_plane > 0
        truth = scene.masks[k]
        if pipeline.rectifier is not None:
            truth = pipeline.rectifier.apply_mask(truth)
        h, w = plane.shape
        truth = cv2.resize(truth, (w, h), interpolation=cv2.INTER_NEAREST) > 0
        iou = float((plane & truth).sum()) / max(1, int((plane | truth).sum()))
        out.append((r.status, iou))
    return out, pipeline


def test_the_first_pairs_of_a_low_wide_camera_find_the_floor_when_measured_again() -> None:
    # rectified, the glossy floor's first pairs move up to 12 px and their flow fits no
    # candidate well enough: without a previous ground there is nothing to prewarp with
    off, _ = _run(OFF, "low-wide-glossy", 6, intrinsics=True)
    assert all(s is Status.NO_PLANE for s, _ in off)
    on, pipeline = _run(ON, "low-wide-glossy", 6, intrinsics=True)
    assert all(s is Status.OK for s, _ in on)
    assert float(np.mean([iou for _, iou in on])) > 0.6
    assert pipeline._misses == 0  # the second measurement's ground is the prior


def test_a_second_measurement_that_fails_too_counts_one_miss() -> None:
    # no candidate can be supported well enough: measured twice, lost once a pair
    params = ON.with_overrides({"ground.min_region_support": 0.999})
    found, pipeline = _run(params, "low-wide-glossy", 5, intrinsics=True)
    assert [s for s, _ in found] == [Status.NO_PLANE] * 4
    assert pipeline._misses == 4


def test_where_the_ground_is_found_measuring_again_changes_nothing() -> None:
    on, _ = _run(ON, "left", 8, intrinsics=False)
    off, _ = _run(OFF, "left", 8, intrinsics=False)
    assert all(s is Status.OK for s, _ in off)
    assert on == off


def test_a_turn_on_the_spot_stays_without_a_ground_when_measured_again() -> None:
    # the simulator's robot turns on the spot before the pillar (T = 0): no parallax, so
    # no ground with intrinsics; the flow warped by a guess would agree with the guess
    from vpcli.sim.loop import SimParams, run, sim_pipeline_params
    from vpcli.sim.maps import Pose, load_map

    env = load_map(ROOT / "sample_data" / "maps" / "pillar_corridor.png")

    def statuses(remeasure: bool) -> list[tuple[str, float]]:
        # without ground.rival_first the robot turns on the spot from the first pair here;
        # with it, it drives 9 cm nearer first, and the pure turns' pairs from there on are
        # called plane, the whole view (also without it from 5.2 m: docs/simulate.md)
        params = sim_pipeline_params().with_overrides(
            {"flow.remeasure": remeasure, "ground.rival_first": False}
        )
        steps = run(
            env,
            SimParams(steps=6),
            params,
            rng=np.random.default_rng(0),
            start=Pose(5.0, 1.775, 0.0),
        )
        return [
            (s.result.status.value, s.result.command.rotation_rad)
            for s in steps
            if s.result is not None
        ]

    off = statuses(False)
    assert [s for s, _ in off].count("no_plane") >= 3
    assert statuses(True) == off


def test_a_guess_that_sends_pixels_far_or_to_infinity_is_not_warped_by() -> None:
    from vpcli.core.flow import keeps_corners_near

    shape = (120, 160)
    shift = np.array([[1.0, 0.0, 10.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert keeps_corners_near(np.eye(3), shape, 1.0)
    assert keeps_corners_near(shift, shape, 20.0)
    assert not keeps_corners_near(shift, shape, 5.0)
    # a vanishing line across the image (row 60): the rows below it go behind the camera
    crossing = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0 / 60.0, 1.0]])
    assert not keeps_corners_near(crossing, shape, 1e9)
    assert not keeps_corners_near(np.full((3, 3), np.nan), shape, 1e9)
