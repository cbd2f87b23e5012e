"""The nearest floor's own fit as the ground when every other candidate fails.

``ground.nearest_fallback``: with intrinsics, driving at a wall whose foot is inside the
ground region, every grown candidate and the region's own fit are compromises of floor and
wall, which the normal check rejects; the region's lower half is still floor.
"""

from __future__ import annotations

from tests.synthetic import floor_scores, wall_approach
from vpcli.config import PipelineParams
from vpcli.core import Status
from vpcli.sim.maps import Pose

ON = PipelineParams()
OFF = PipelineParams().with_overrides({"ground.nearest_fallback": False})


def _run(params: PipelineParams, poses: list[Pose]) -> list[tuple[Status, float]]:
    """Return (status, IoU of the plane with the rendered floor) per pair, with intrinsics."""
    return [(status, iou) for status, _, iou in floor_scores(params, poses, intrinsics=True)]


def test_near_a_wall_the_nearest_floor_is_the_ground() -> None:
    assert ON.ground.nearest_fallback  # on by default
    poses = wall_approach(2.0, 0.35, 40)
    on, off = _run(ON, poses), _run(OFF, poses)
    lost = next(k for k, (s, _) in enumerate(off) if s is Status.NO_PLANE)
    # until then some candidate is valid and the nearest floor is not fitted: the same
    assert lost >= 20
    assert on[:lost] == off[:lost]
    # then every candidate is a compromise, rejected by the normal check: the nearest
    # floor's own fit is the floor
    status, iou = on[lost]
    assert status is Status.OK and iou > 0.8


def test_a_turn_on_the_spot_has_no_ground_with_the_nearest_floor_too() -> None:
    """Without translation nothing tells the floor from the wall: still no_plane."""
    poses = [Pose(3.0, 5.0, 0.03 * k) for k in range(8)]
    on, off = _run(ON, poses), _run(OFF, poses)
    assert [s for s, _ in on] == [s for s, _ in off]
    assert sum(s is Status.NO_PLANE for s, _ in on) >= 3
