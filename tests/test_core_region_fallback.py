"""The region's own fit as the ground when every grown candidate fails (ground.region_fallback)."""

from __future__ import annotations

from tests.synthetic import floor_scores, wall_approach
from vpcli.config import PipelineParams
from vpcli.core import Status
from vpcli.sim.maps import Pose

# processed at 160x120 and grown onto every sample (not ground.rival_first), where the
# grown candidates near the wall are compromises; with rival_first the floor is held one
# pair longer, to where the region's own fit is no longer the floor (IoU 0.44); the nearest
# floor's fit (ground.nearest_fallback, tests/test_core_nearest_fallback.py) is off
AT_160 = {
    "frames.min_width_px": 160,
    "ground.rival_first": False,
    "ground.nearest_fallback": False,
}
ON = PipelineParams().with_overrides({**AT_160, "ground.region_fallback": True})
OFF = PipelineParams().with_overrides({**AT_160, "ground.region_fallback": False})


def _run(params: PipelineParams, poses: list[Pose]) -> list[tuple[Status, float]]:
    """Return (status, IoU of the plane with the rendered floor) per pair, with intrinsics."""
    return [(status, iou) for status, _, iou in floor_scores(params, poses, intrinsics=True)]


def test_near_a_wall_the_regions_own_fit_is_the_floor() -> None:
    poses = wall_approach(2.0, 0.35, 40)
    on, off = _run(ON, poses), _run(OFF, poses)
    lost = next(k for k, (s, _) in enumerate(off) if s is Status.NO_PLANE)
    # until then a grown candidate is valid and the fallback is not tried: the same results
    assert lost >= 20
    assert on[:lost] == off[:lost]
    # then the grown candidates are compromises with the wall, rejected by the normal check,
    # while the floor still fills the ground region: its own fit is the floor
    assert all(s is Status.NO_PLANE for s, _ in off[lost:])
    status, iou = on[lost]
    assert status is Status.OK and iou > 0.8
    assert sum(s is Status.OK for s, _ in on[lost:]) > 1


def test_a_turn_on_the_spot_has_no_ground_with_the_fallback_too() -> None:
    """Without translation nothing tells the floor from the wall: still no_plane."""
    poses = [Pose(3.0, 5.0, 0.03 * k) for k in range(8)]
    on = _run(ON, poses)
    off = _run(OFF, poses)
    assert [s for s, _ in on] == [s for s, _ in off]
    assert sum(s is Status.NO_PLANE for s, _ in on) >= 3
