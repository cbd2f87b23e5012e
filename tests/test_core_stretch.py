"""A ground without evidence in its region, whose horizon crosses the region, is not the ground."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.synthetic import plane_motion
from vpcli.config import PipelineParams
from vpcli.core.ground import Samples, _apply, candidates, horizon_row, nominal_camera, region_mask

SHAPE = (90, 240)  # OpenBot's 256x96 strip, processed at 240x90
REGION = PipelineParams().ground.region  # its top at 0.65 of the height: row 58.5


def floor_motion(horizon_px: float, step_m: float = 0.05, height_m: float = 0.1) -> np.ndarray:
    """Return the homography of a floor whose horizon is at this row, the camera moving ahead."""
    k = nominal_camera(SHAPE)
    f, cy = k[0, 0], k[1, 2]
    pitch = math.atan((horizon_px - cy) / f)
    normal = np.array([0.0, math.cos(pitch), -math.sin(pitch)])
    ahead = np.array([0.0, math.sin(pitch), math.cos(pitch)])
    return plane_motion(k, step_m * ahead, normal / height_m)


def _prior_candidate(prior: np.ndarray, trusted_in_region: int):  # type: ignore[no-untyped-def]
    """Return the prior's candidate on samples that follow it exactly, trusted outside the region
    and at ``trusted_in_region`` samples inside it."""
    h, w = SHAPE
    gx, gy = np.meshgrid(np.arange(4, w, 8, dtype=np.float32), np.arange(4, h, 8, dtype=np.float32))
    src = np.stack([gx.ravel(), gy.ravel()], axis=1)
    dst = _apply(prior, src)
    region = region_mask(src, SHAPE, REGION)
    trusted = ~region
    trusted[np.flatnonzero(region)[:trusted_in_region]] = True
    p = PipelineParams()
    found = candidates(
        Samples(src, dst, trusted, region),
        plane=p.plane,
        ground=p.ground,
        tolerance_px=p.plane.tolerance_px,
        threshold_px=0.5,
        camera=nominal_camera(SHAPE),
        prior=prior,
        has_intrinsics=False,
    )
    return next(c for c in found if c.origin == "prior")


@pytest.mark.parametrize("horizon_px", [62.0, 70.0, 85.0])
def test_without_evidence_a_horizon_across_the_region_is_no_ground(horizon_px: float) -> None:
    m = floor_motion(horizon_px)
    h, w = SHAPE
    assert horizon_row(m, column_px=(w - 1) / 2, centre_row_px=(h - 1) / 2) == pytest.approx(
        horizon_px, abs=0.5
    )
    # OpenBot at every 2nd frame: the prior's vanishing line at row 70 of 90, the flow
    # prewarped by it untrusted at every sample, and the prior continued itself for 30 pairs
    assert _prior_candidate(m, 0).reason == "horizon across the ground region, no evidence there"
    for n in (0, 2, 7):  # near the bottom, the region's samples beyond it rule it out first
        assert not _prior_candidate(m, n).valid


@pytest.mark.parametrize("horizon_px", [-40.0, 6.0, 30.0, 50.0])
def test_a_horizon_above_the_region_continues_without_evidence(horizon_px: float) -> None:
    c = _prior_candidate(floor_motion(horizon_px), 0)
    assert c.valid and c.region_samples == 0


def test_with_evidence_the_region_decides() -> None:
    c = _prior_candidate(floor_motion(70.0), 40)
    assert c.valid and c.region_samples == 40
