"""Refinements beyond the paper: backward flow turned forward, unseen rows filled."""

from __future__ import annotations

import numpy as np
import pytest

from tests.synthetic import forward_pair
from vpcli.config import PipelineParams
from vpcli.core import Pipeline, Status
from vpcli.core.records import PlaneFit
from vpcli.core.refine import fill_unseen, to_forward


def test_to_forward_negates_the_planar_flow_and_inverts_the_matrix() -> None:
    matrix = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, -3.0], [0.0, 0.0, 1.0]])
    fit = PlaneFit(matrix=matrix, model="homography", inlier_fraction=0.9)
    ux = np.full((2, 3), 2.0, np.float32)
    uy = np.full((2, 3), -3.0, np.float32)
    fx, fy, g = to_forward(ux, uy, fit)
    assert (fx == -2).all() and (fy == 3).all()
    np.testing.assert_allclose(g.matrix @ matrix, np.eye(3), atol=1e-12)
    assert g.inlier_fraction == 0.9


def test_fill_unseen_marks_rows_leaving_the_image_only() -> None:
    plane = np.zeros((10, 8), np.uint8)
    uy = np.full((10, 1), 2.5, np.float32)  # everything moves down 2.5 px
    out = fill_unseen(plane, uy)
    assert (out[6:] == 255).all()  # y + 2.5 > 9 - 1 (the margin) from row 6 on
    assert (out[:6] == 0).all()


@pytest.mark.parametrize("fill", [False, True], ids=["no-fill", "fill-unseen"])
@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_options_keep_the_turn_signs_on_a_synthetic_pair(direction: str, fill: bool) -> None:
    """Every combination turns away from the obstacle; fill_unseen decides the edge rows.

    The floor moves down 3 px a frame: measured forward, its bottom rows leave the image
    (no match in t); measured backward, its top rows have no source in t-1. Those rows are
    obstacle without fill_unseen and plane with it.
    """
    left = (slice(30, 210), slice(0, 90))
    a, b = forward_pair(obstacle=left)
    overrides = {
        "frames.scale": 1.0,
        "flow.direction": direction,
        "plane.fill_unseen": fill,
        # the untrusted edge rows, enclosed by the floor inside the image, would be ground
        "confidence.enclosed_share": 0.0,
    }
    params = PipelineParams().with_overrides(overrides)
    assert (params.flow.direction, params.plane.fill_unseen) == (direction, fill)
    pipeline = Pipeline(params, layers=True)
    assert pipeline.step(a, frame_index=0, timestamp_ns=0) is None
    result = pipeline.step(b, frame_index=1, timestamp_ns=1)
    assert result is not None and result.status is Status.OK
    assert result.command.rotation_rad < 0  # obstacle left: turn right
    assert result.fit is not None and result.command.translation_m > 0
    assert result.layers is not None
    plane = result.layers.dominant_plane
    unseen = plane[-3:] if direction == "forward" else plane[:3]
    if fill:
        assert (unseen == 255).all()
    else:
        assert (unseen == 255).mean() < 0.5
