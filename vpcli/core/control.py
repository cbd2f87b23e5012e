"""The control law: the angle of the control force and the motion command (eq. 8-9)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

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


def spot_turn(command: MotionCommand, params: ControlParams) -> bool:
    """Return True if the command is a turn on the spot: |theta| above ``spot_turn_deg``."""
    if command.force_x == 0.0 and command.force_y == 0.0:
        return False
    return _behind(command.theta_rad, params)


def _behind(theta_rad: float, params: ControlParams) -> bool:
    """Return True if the force points further back than ``spot_turn_deg``: turn on the spot."""
    return abs(theta_rad) > math.radians(params.spot_turn_deg)


def motion_command(force_x: float, force_y: float, params: ControlParams) -> MotionCommand:
    """Return T = Tm cos(theta), R = Rm sin(theta); beyond ``spot_turn_deg`` a turn on the spot.

    With |theta| above ``params.spot_turn_deg`` (the force points further back than that)
    T = 0 and R = Rm towards the force, with the sign of theta.
    """
    theta = force_angle_rad(force_x, force_y)
    if force_x == 0.0 and force_y == 0.0:
        return STOP
    if _behind(theta, params):
        translation, rotation = 0.0, math.copysign(params.max_rotation_rad, theta)
    else:
        translation = params.max_translation_m * math.cos(theta)
        rotation = params.max_rotation_rad * math.sin(theta)
    return MotionCommand(
        force_x=force_x,
        force_y=force_y,
        theta_rad=theta,
        translation_m=translation,
        rotation_rad=rotation,
    )


REFERENCE_RATE = 0.1
"""Weight of the newest full step in the running reference of the force's size."""


@dataclass(frozen=True)
class ForceReference:
    """A running measure of the control force's size after full forward steps, in flow px.

    The force is in flow pixels of the processed image per frame, so its size depends on
    the resolution, the frame rate and the camera; its size after a step of Tm on the
    robot's own run does not, as a reference.
    """

    size: float = 0.0

    def update(
        self, command: MotionCommand, last_translation_m: float, tm: float
    ) -> ForceReference:
        """Return the reference after a frame whose pair followed a step of ``last_translation_m``.

        Only pairs after a full step (at least 0.9 Tm) count.
        """
        if tm <= 0 or last_translation_m < 0.9 * tm:
            return self
        norm = math.hypot(command.force_x, command.force_y)
        if norm == 0.0:
            return self
        if self.size == 0.0:
            return ForceReference(norm)
        return ForceReference((1.0 - REFERENCE_RATE) * self.size + REFERENCE_RATE * norm)


def governed(
    command: MotionCommand, reference: ForceReference, params: ControlParams
) -> MotionCommand:
    """Return the command with T scaled by min(1, gain |force| / reference) (gain 0: unchanged).

    A force of almost nothing (after the robot stood or turned on the spot) has an angle
    of noise: it no longer drives at full speed.
    """
    gain = params.force_speed_gain
    if gain <= 0.0 or reference.size <= 0.0:
        return command
    norm = math.hypot(command.force_x, command.force_y)
    scale = min(1.0, gain * norm / reference.size)
    return replace(command, translation_m=command.translation_m * scale)
