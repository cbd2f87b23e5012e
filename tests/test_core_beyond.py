"""Obstacle patches beyond the ground (core/beyond.py): reflections become ground, obstacles not."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vpcli.config import PipelineParams
from vpcli.core import Pipeline
from vpcli.core.beyond import group_medians, label_beyond, relative_residual
from vpcli.sim.appearance import Appearance, Light, TextureSpec
from vpcli.sim.maps import CameraParams, EnvMap, Pose
from vpcli.sim.render import Renderer

H, W = 60, 80
CUT = 10
"""Rows beyond the synthetic ground's horizon."""


def _planar() -> tuple[np.ndarray, np.ndarray]:
    """Return a planar flow (ux, uy): an expansion from a point above the image, 1-4 px."""
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    scale = 0.05
    return scale * (xs - W / 2), scale * (ys + 20.0)


def _scene(factor: float, *, across: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Return (plane, flow): ground everywhere below CUT but a 10x10 patch moving at
    ``factor`` times the ground's flow there (``across``: mostly across it)."""
    ux, uy = _planar()
    flow = np.stack([ux, uy], axis=-1)
    patch = (slice(30, 40), slice(35, 45))
    if across:
        # 30 % slower along the planar flow, and twice that across it
        along = 0.7 * np.stack([ux[patch], uy[patch]], axis=-1)
        flow[patch] = along + 0.6 * np.stack([-uy[patch], ux[patch]], axis=-1)
    else:
        flow[patch] *= factor
    plane = np.full((H, W), 255, np.uint8)
    plane[:CUT] = 0
    plane[patch] = 0
    return plane, flow


def _label(plane: np.ndarray, flow: np.ndarray, share: float = 0.9) -> np.ndarray:
    ux, uy = _planar()
    return label_beyond(plane, flow, ux, uy, cut_rows=CUT, share=share, rel_min=0.1, rel_max=0.95)


def test_the_relative_residual_along_and_across_the_planar_flow() -> None:
    ux, uy = _planar()
    flow = np.stack([ux, uy], axis=-1)
    assert np.allclose(relative_residual(flow * 1.5, ux, uy)[0], 0.5, atol=1e-5)
    assert np.allclose(relative_residual(flow * 0.25, ux, uy)[0], -0.75, atol=1e-5)
    assert np.allclose(relative_residual(np.zeros_like(flow), ux, uy)[0], -1.0, atol=1e-5)
    assert np.allclose(relative_residual(flow * 0.5, ux, uy)[1], 0.0, atol=1e-5)
    turned = np.stack([-uy, ux], axis=-1)  # the planar flow turned by 90 deg
    assert np.allclose(relative_residual(turned + flow, ux, uy)[1], 1.0, atol=1e-5)
    assert all(np.isnan(part).all() for part in relative_residual(flow, ux * 0, uy * 0))


@pytest.mark.parametrize("factor", [0.3, 0.5, 0.8])
def test_an_enclosed_patch_moving_slower_than_the_ground_is_ground(factor: float) -> None:
    plane, flow = _scene(factor)
    out = _label(plane, flow)
    assert (out[30:40, 35:45] == 255).all()
    assert (out[:CUT] == 0).all()  # beyond the horizon: never changed


@pytest.mark.parametrize("factor", [1.3, 2.0, 0.0, 0.02])
def test_a_patch_nearer_than_the_ground_or_not_moving_stays_obstacle(factor: float) -> None:
    """Faster: it stands on the ground. Still: far away, or moving with the camera."""
    plane, flow = _scene(factor)
    assert (_label(plane, flow)[30:40, 35:45] == 0).all()


def test_a_patch_whose_residual_runs_across_the_planar_flow_stays_obstacle() -> None:
    plane, flow = _scene(1.0, across=True)
    assert (_label(plane, flow)[30:40, 35:45] == 0).all()


def test_a_patch_reaching_the_horizon_is_not_enclosed() -> None:
    """A drop-off beyond the floor's edge reaches the far side of the view: not ground."""
    plane, flow = _scene(0.5)
    plane[:CUT] = 255  # the plane before the cut: the rows beyond the horizon count as obstacle
    plane[CUT:40, 35:45] = 0  # the patch now reaches the cut rows
    ux, uy = _planar()
    flow[CUT:40, 35:45] = 0.5 * np.stack([ux, uy], axis=-1)[CUT:40, 35:45]
    out = _label(plane, flow)
    assert (out[CUT:40, 35:45] == 0).all()
    assert (out[:CUT] == 255).all()  # left for the cut
    assert (_label(plane, flow, share=0.6)[CUT:40, 35:45] == 255).all()  # a laxer share


def _glossy_room() -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Render a low camera driving over a glossy floor under ceiling lights, a box ahead-right.

    Returns per frame the image, the floor truth and the box's pixels.
    """
    occ = np.zeros((160, 160), bool)  # 8 m square at 0.05 m a pixel
    occ[70:84, 52:64] = True  # a box 2.6-3.2 m along x, 3.8-4.5 m along y (row 0 = top)
    camera = CameraParams(height_m=0.15, pitch_deg=8.0, focal_px=160.0)
    lights = tuple(Light(x, y, 2.4) for x in (2.0, 3.5, 5.0) for y in (3.0, 5.0))
    appearance = Appearance(
        floor=TextureSpec(120.0, 24.0, (1.5, 4.0, 10.0, 30.0), (0.3, 0.45, 0.35, 0.3)),
        lights=lights,
        gloss=0.85,
    )

    def env(occupied: np.ndarray) -> EnvMap:
        return EnvMap(
            name="glossy",
            occupied=occupied,
            metres_per_pixel=0.05,
            start=Pose(1.0, 4.6, 0.0),
            camera=camera,
            obstacle_height_m=1.0,
            texture_seed=21,
            appearance=appearance,
        )

    renderer, empty = Renderer(env(occ)), Renderer(env(np.zeros_like(occ)))
    images, floors, boxes = [], [], []
    for k in range(14):
        pose = Pose(1.0 + 0.03 * k, 4.6, 0.0)
        frame = renderer.render(pose)
        images.append(frame.image)
        floors.append(frame.floor_mask > 0)
        boxes.append((empty.render(pose).floor_mask > 0) & (frame.floor_mask == 0))
    return images, floors, boxes


def _marked(params: PipelineParams, images: list, masks: list) -> float:
    """Return the share of the masks' pixels marked plane over the pairs after the first 4."""
    pipeline = Pipeline(params, layers=True)
    hit = total = 0
    for k, image in enumerate(images):
        r = pipeline.step(image, frame_index=k, timestamp_ns=k * 100_000_000)
        if r is None or k < 5:
            continue
        assert r.layers is not None
        plane = r.layers.dominant_plane > 0
        mask = cv2.resize(masks[k].astype(np.uint8), plane.shape[::-1], cv2.INTER_NEAREST) > 0
        hit += int(plane[mask].sum())
        total += int(mask.sum())
    return hit / max(total, 1)


def test_highlights_on_a_glossy_floor_become_ground_and_the_box_stays_obstacle() -> None:
    images, floors, boxes = _glossy_room()
    # at 160x120; processed at 240x180 the floor is 97 % plane, but the band of the box's
    # foot (the pixels it hides of the floor) is 58 % plane with and without the step
    on = PipelineParams().with_overrides({"frames.min_width_px": 160})
    off = on.with_overrides({"plane.beyond_share": 0.0})
    floor_on, floor_off = _marked(on, images, floors), _marked(off, images, floors)
    box_on, box_off = _marked(on, images, boxes), _marked(off, images, boxes)
    assert floor_on > floor_off + 0.05, (floor_on, floor_off)
    assert box_on < box_off + 0.02, (box_on, box_off)
    assert box_on < 0.2


def random_groups(
    rng: np.random.Generator, most_labels: int, least: int, most: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return labels, float32 values (a tenth NaN) and the label count of a random grouping."""
    n = int(rng.integers(1, most_labels))
    labels = rng.integers(0, n, int(rng.integers(least, most)))
    values = rng.normal(size=len(labels)).astype(np.float32)
    values[rng.random(len(values)) < 0.1] = np.nan
    return labels, values, n


def test_group_medians_are_numpys_medians_per_label() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        labels, values, n = random_groups(rng, 20, 0, 300)
        medians, counts = group_medians(labels, values, n)
        for k in range(n):
            mine = values[(labels == k) & np.isfinite(values)]
            assert counts[k] == len(mine)
            if len(mine):
                assert medians[k] == pytest.approx(float(np.median(mine)), abs=1e-6)
            else:
                assert np.isnan(medians[k])


def test_group_medians_of_few_labels_are_those_of_the_sorted_path_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from vpcli.core import beyond

    rng = np.random.default_rng(3)
    for _ in range(40):
        labels, values, n = random_groups(rng, 6, 1, 400)
        few, few_counts = group_medians(labels, values, n)
        monkeypatch.setattr(beyond, "FEW_GROUPS", 0)
        many, many_counts = group_medians(labels, values, n)
        monkeypatch.setattr(beyond, "FEW_GROUPS", 8)
        assert few.tobytes() == many.tobytes()
        assert np.array_equal(few_counts, many_counts)
