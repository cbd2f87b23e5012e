"""The simulated robot's policy: the pipeline's command of a frame pair to the step's (T, R).

Beside the control law (``vpcli.core.control``) the robot keeps what one frame cannot:
the last command (for the fallback), how many steps in a row it has turned on the spot
(for the probes, forward and back), whether its last step was such a turn (a spot turn keeps its
direction) and a running reference of the force's size (``control.force_speed_gain``);
``refuse`` turns away instead of a step the side memory (``vpcli.sim.memory``) refuses.
See docs/simulate.md, "The loop".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from vpcli.config import ControlParams, SimParams
from vpcli.core.control import ForceReference, governed, motion_command, spot_turn
from vpcli.core.records import MotionCommand, Status


@dataclass(frozen=True)
class Step:
    """The command the robot runs from one pose, before the motion error."""

    translation_m: float
    rotation_rad: float
    theta_rad: float


class RobotPolicy:
    """Turn the pipeline's status and command of each pair into the robot's (T, R)."""

    def __init__(self, sim: SimParams, control: ControlParams) -> None:
        """Start before the first frame: the start step drives ``sim.start_translation_m``."""
        self.sim = sim
        self.control = control
        self.last = Step(sim.start_translation_m, 0.0, 0.0)
        self.reference = ForceReference()
        self.spot_steps = 0  # steps in a row turning on the spot (no command, or the law's)
        self.turning = False  # the last step turned on the spot
        self.released = False  # turned on the spot long enough: only a force behind turns
        self.probing_back = False  # this step is a probe back (runs even without allow_reverse)

    def start(self) -> Step:
        """Return the first step, before the pipeline has a pair."""
        self.spot_steps, self.turning = 0, False
        return self._done(Step(self.sim.start_translation_m, 0.0, 0.0), turning=False)

    def step(self, status: Status, command: MotionCommand) -> Step:
        """Return the step for a pair's status and command."""
        if status is Status.OK:
            return self._command(command)
        if self.sim.fallback == "keep":
            return self._done(self.last, turning=False)
        # rotate: turn on the spot in the direction of the last turn; every few steps a
        # probe creeps (forward, then back), since a pure rotation shows no ground (no parallax)
        rm = math.copysign(self.control.max_rotation_rad, self.last.rotation_rad or 1.0)
        return self._done(Step(self._probe(0.0), rm, self.last.theta_rad), turning=True)

    def _command(self, command: MotionCommand) -> Step:
        """Return the step for an ok pair: the law, governed, a kept turn, a probe."""
        tm = self.control.max_translation_m
        self.reference = self.reference.update(command, self.last.translation_m, tm)
        control = self.control
        if self.released and spot_turn(command, control):
            # after a long turn on the spot a force to the side is mostly the robot's own
            # turn seen in the floor: the law up to 90 degrees lets the turn end (T > 0)
            control = replace(control, spot_turn_deg=max(90.0, control.spot_turn_deg))
            command = motion_command(command.force_x, command.force_y, control)
        elif not spot_turn(command, control):
            self.released = False
        cmd = governed(command, self.reference, control)
        rotation = cmd.rotation_rad
        spot = spot_turn(cmd, control)
        if spot and self.sim.keep_spot_turn and self.turning and self.last.rotation_rad:
            # already turning on the spot and the force is still behind: go on the same way
            # (the lateral sign of a force straight behind is mostly noise)
            rotation = math.copysign(self.control.max_rotation_rad, self.last.rotation_rad)
        if not spot:
            self.spot_steps = 0
            return self._done(Step(cmd.translation_m, rotation, cmd.theta_rad), turning=False)
        return self._done(Step(self._probe(0.0), rotation, cmd.theta_rad), turning=True)

    def refuse(self, step: Step, side: int) -> Step:
        """Return the step that replaces one the side memory refused: a turn on the spot away
        from the remembered obstacle on ``side`` (1 left, -1 right)."""
        return self._done(
            Step(0.0, -side * self.control.max_rotation_rad, step.theta_rad), turning=True
        )

    def _probe(self, translation_m: float) -> float:
        """Count a step on the spot; return the creep of a probe step, else ``translation_m``.

        With ``sim.fallback_probe_back`` every second probe of a run on the spot moves back
        by the same creep, so a long turn does not creep into what it turns away from.
        """
        self.spot_steps += 1
        if self.spot_steps >= self.sim.spot_turn_steps:
            self.released = True
        every = self.sim.fallback_probe_every
        if self.spot_steps % every == 0:
            creep = self.sim.fallback_creep * self.control.max_translation_m
            if self.sim.fallback_probe_back and (self.spot_steps // every) % 2 == 0:
                self.probing_back = True
                return -creep
            return creep
        return translation_m

    def _done(self, step: Step, *, turning: bool) -> Step:
        """Clip a reverse (unless allowed, or a probe back), remember the step and return it."""
        back, self.probing_back = self.probing_back, False
        if not (self.sim.allow_reverse or back) and step.translation_m < 0:
            step = Step(0.0, step.rotation_rad, step.theta_rad)
        self.last, self.turning = step, turning
        return step
