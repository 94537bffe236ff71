"""Servos that step toward their targets as the arm's controller steps them.

The Pioneer Arm's controller moves each joint one tick every ``speed_ms`` milliseconds
toward its target, and never jumps; positions are whole ticks, clamped to the joint's own
[min, max]. The bank is advanced to a time, so it runs as well in virtual as in wall time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hgtool.arm_model import Vector
from hgtool.joints import JointParams, deg_to_ticks, ticks_to_deg


@dataclass
class Servo:
    joint: JointParams
    speed_ms: float
    position: int
    target: int
    next_step: float = 0.0  # when the next tick may be taken (s)
    # something in the way (a gripped object): the positions it lets the servo reach
    # (low, high), however far on the target lies; the servo stalls against it
    blocked: tuple[int, int] | None = None

    def advance(self, t: float) -> None:
        if self.blocked is not None:
            low, high = self.blocked
            if not low <= self.target <= high and self.position == min(max(self.target, low), high):
                self.next_step = max(self.next_step, t)
                return  # stalled against it
        if self.position == self.target:
            self.next_step = max(self.next_step, t)
            return
        if t < self.next_step:
            return
        period = self.speed_ms / 1000.0
        steps = math.floor((t - self.next_step) / period) + 1
        gap = self.target - self.position
        taken = min(steps, abs(gap))
        self.position += taken if gap > 0 else -taken
        self.next_step += taken * period
        if self.blocked is not None:
            self.position = min(max(self.position, self.blocked[0]), self.blocked[1])


class ServoBank:
    """All the arm's servos; angles in degrees, positions in ticks."""

    def __init__(self, joints: Sequence[JointParams], speeds_ms: Sequence[float],
                 start_deg: Vector, t0: float = 0.0) -> None:
        self.servos = [
            Servo(j, s, deg_to_ticks(d, j), deg_to_ticks(d, j), t0)
            for j, s, d in zip(joints, speeds_ms, start_deg, strict=True)
        ]
        self.t = t0
        # the angles of the positions last asked for: a tick asks for them several times
        # (the camera's pose, the arm's state, the truth) and the servos step far less often
        self._radians: tuple[tuple[int, ...], np.ndarray] | None = None

    def advance(self, t: float) -> None:
        """Step every servo up to time ``t`` (s)."""
        for servo in self.servos:
            servo.advance(t)
        self.t = max(self.t, t)

    def set_target_ticks(self, index: int, ticks: int) -> None:
        servo = self.servos[index]
        if servo.position == servo.target:  # idle: its first step is one period from now
            servo.next_step = self.t + servo.speed_ms / 1000.0
        servo.target = int(min(max(ticks, servo.joint.min), servo.joint.max))

    def set_targets_deg(self, degrees: Vector) -> None:
        # as Python floats: numpy scalars' arithmetic is slower, and gives the same ticks
        floats = degrees if isinstance(degrees, list) else np.asarray(degrees, dtype=float).tolist()
        for i, deg in enumerate(floats):
            self.set_target_ticks(i, deg_to_ticks(deg, self.servos[i].joint))

    def set_speed_ms(self, index: int, speed_ms: float) -> None:
        self.servos[index].speed_ms = speed_ms

    def stop(self) -> None:
        """Hold every joint where it is now."""
        for servo in self.servos:
            servo.target = servo.position

    def jump_to_deg(self, degrees: Vector) -> None:
        """Put the joints at ``degrees`` at once (a reset between simulated runs)."""
        for servo, deg in zip(self.servos, degrees, strict=False):
            servo.position = servo.target = deg_to_ticks(deg, servo.joint)
            servo.next_step = self.t

    @property
    def ticks(self) -> list[int]:
        return [s.position for s in self.servos]

    @property
    def degrees(self) -> list[float]:
        return [ticks_to_deg(s.position, s.joint) for s in self.servos]

    def radians(self) -> np.ndarray:
        """The joints' angles in radians (read-only: shared until a servo steps)."""
        ticks = tuple(s.position for s in self.servos)
        if self._radians is None or self._radians[0] != ticks:
            rad = np.radians(self.degrees)
            rad.flags.writeable = False
            self._radians = (ticks, rad)
        return self._radians[1]

    @property
    def moving(self) -> list[bool]:
        return [s.position != s.target for s in self.servos]
