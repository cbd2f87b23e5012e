"""The corner check of benchmarks/realdata.py on a rendered pair of known motion."""

from __future__ import annotations

from dataclasses import replace
from types import ModuleType

import cv2
import numpy as np
import pytest

from tests.conftest import ROOT, load_script


@pytest.fixture(scope="module")
def realdata() -> ModuleType:
    """Return benchmarks/realdata.py as a module."""
    return load_script(ROOT / "benchmarks" / "realdata.py", "realdata_benchmark")


def textured(shape: tuple[int, int], seed: int = 0) -> np.ndarray:
    """Return a blurred random texture with corners everywhere."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (shape[0] // 8, shape[1] // 8)).astype(np.uint8)
    big = cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return cv2.GaussianBlur(big, (0, 0), 1.5)


FULL = np.array([[1.04, 0.01, -9.0], [0.005, 1.05, -6.0], [2e-5, 4e-5, 1.0]])
"""A forward-moving camera's ground motion at full resolution (about 6-20 px)."""


def processed_motion(full: np.ndarray, factor: float) -> np.ndarray:
    """Return a full-resolution motion at the size cv2.resize makes by 1/factor."""
    shift = 0.5 / factor - 0.5  # pixel centres
    to = np.array([[1 / factor, 0, shift], [0, 1 / factor, shift], [0, 0, 1]])
    return to @ full @ np.linalg.inv(to)


def test_the_corners_of_a_pair_fit_its_own_motion_and_not_another(realdata: ModuleType) -> None:
    prev = textured((360, 480))
    cur = cv2.warpPerspective(prev, FULL, (480, 360), flags=cv2.INTER_LINEAR)
    area = np.zeros_like(prev)
    area[40:320, 40:440] = 255
    start, end = realdata.track_corners(prev, cur, area)
    assert len(start) >= 50
    inside = (start[:, 0] >= 40) & (start[:, 0] < 440) & (start[:, 1] >= 40) & (start[:, 1] < 320)
    assert inside.all()
    kw = {"full_shape": (360, 480), "shape": (180, 240), "tolerance_px": 0.5, "tolerance_rel": 0.1}
    right = realdata.corners_fit(start, end, processed_motion(FULL, 2.0), **kw)
    assert right.mean() > 0.95
    # the same motion read at full resolution, or no motion: the corners disagree
    assert realdata.corners_fit(start, end, FULL, **kw).mean() < 0.3
    assert realdata.corners_fit(start, end, np.eye(3), **kw).mean() < 0.1


def test_corners_lost_on_the_way_back_are_dropped(realdata: ModuleType) -> None:
    prev = textured((240, 320), seed=1)
    cur = textured((240, 320), seed=2)  # no motion relates them
    area = np.full_like(prev, 255)
    start, _ = realdata.track_corners(prev, cur, area)
    kept, _ = realdata.track_corners(prev, cv2.warpPerspective(prev, FULL, (320, 240)), area)
    assert len(start) < 0.2 * len(kept)


def test_a_pair_without_a_ground_explains_none_of_its_corners(realdata: ModuleType) -> None:
    from vpcli.config import PipelineParams
    from vpcli.core.control import STOP
    from vpcli.core.pipeline import Pipeline
    from vpcli.core.records import FrameResult, PlaneFit, Status

    prev = textured((240, 320))
    cur = cv2.warpPerspective(prev, FULL, (320, 240))
    acc = realdata.ClipResult("dashcam")
    result = FrameResult(0, 0, Status.NO_PLANE, 0.0, STOP, 0.0)
    area = np.full_like(prev, 255)
    pipeline = Pipeline(PipelineParams())
    realdata.score_corners(acc, result, (prev, cur), area, pipeline, (120, 160))
    assert acc.measures["corners_fit"] == [0.0]
    realdata.score_corners(acc, result, (prev, prev), np.zeros_like(prev), pipeline, (120, 160))
    assert acc.measures["corners_fit"] == [0.0]  # no corners: no value
    fit = PlaneFit(processed_motion(FULL, 2.0), "homography", 1.0)
    realdata.score_corners(acc, replace(result, fit=fit), (prev, cur), area, pipeline, (120, 160))
    assert acc.measures["corners_fit"][0] == 0.0 and acc.measures["corners_fit"][1] > 0.9
