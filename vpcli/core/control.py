"""The control law: the angle of the control force and the motion command (eq. 8-9)."""

from __future__ import annotations

import math

from vpcli.config import ControlParams
from vpcli.core.records import MotionCommand

STOP = MotionCommand(0.0, 0.0, 0.0, 0.0, 0.0)


def force_angle_rad(force_x: float, force_y: float) -> float:
    """Return theta: the angle from the robot's front (image up, -y) to the force, CCW positive.

    A force pointing to the left of the image (-x) gives a positive theta (a left turn).
    """
    if force_x == 0.0 and force_y == 0.0:
        return 0.0
    return math.atan2(-force_x, -force_y)


def motion_command(force_x: float, force_y: float, params: ControlParams) -> MotionCommand:
    """Return T = Tm cos(theta) and R = Rm sin(theta) for a control force."""
    theta = force_angle_rad(force_x, force_y)
    if force_x == 0.0 and force_y == 0.0:
        return STOP
    return MotionCommand(
        force_x=force_x,
        force_y=force_y,
        theta_rad=theta,
        translation_m=params.max_translation_m * math.cos(theta),
        rotation_rad=params.max_rotation_rad * math.sin(theta),
    )
