"""The robot: a disc of given radius moved by a displacement T and a rotation R per step."""

from __future__ import annotations

import math

from vpcli.sim.maps import Clearance, Pose


def move(pose: Pose, translation_m: float, rotation_rad: float) -> Pose:
    """Return the pose after one step: T along the mean heading of the step, then R added.

    The robot drives an arc approximated by its chord: it moves T metres along
    heading + R/2 and ends with heading + R (R counter-clockwise positive, REP 103).
    """
    mid = pose.heading_rad + 0.5 * rotation_rad
    heading = math.remainder(pose.heading_rad + rotation_rad, 2.0 * math.pi)
    return Pose(
        pose.x_m + translation_m * math.cos(mid),
        pose.y_m + translation_m * math.sin(mid),
        heading,
    )


def first_contact(start: Pose, end: Pose, clearance: Clearance, *, radius_m: float) -> Pose | None:
    """Return the first pose along the straight move start -> end where the disc touches an
    obstacle or the map border, or None when the whole move is free.

    The move is checked at sub-steps no longer than half a map pixel.
    """
    length = math.hypot(end.x_m - start.x_m, end.y_m - start.y_m)
    n = max(1, math.ceil(length / (0.5 * clearance.metres_per_pixel)))
    for i in range(1, n + 1):
        f = i / n
        x = start.x_m + f * (end.x_m - start.x_m)
        y = start.y_m + f * (end.y_m - start.y_m)
        if clearance.at(x, y) < radius_m:
            return Pose(x, y, end.heading_rad)
    return None
