"""Servo ticks ↔ joint angles, as the Pioneer Arm's controller counts them.

One unsigned byte a joint: ``deg = sign * 90 / ticksPer90 * (ticks - center)`` and back,
clamped to the joint's own [min, max] (ARIA and Player's conversion; ``sign`` is -1 for
joints 1-3 there).
"""

from __future__ import annotations

import math
from typing import Protocol


class JointParams(Protocol):
    """A joint's tick conversion (read-only: the rig file's joints and ARM_INFO's fit)."""

    @property
    def center(self) -> int: ...
    @property
    def ticks_per_90(self) -> int: ...
    @property
    def min(self) -> int: ...
    @property
    def max(self) -> int: ...
    @property
    def sign(self) -> int: ...


def ticks_to_deg(ticks: float, joint: JointParams) -> float:
    return joint.sign * 90.0 / joint.ticks_per_90 * (ticks - joint.center)


def deg_to_ticks(deg: float, joint: JointParams) -> int:
    ticks = joint.center + joint.sign * round(joint.ticks_per_90 * deg / 90.0)
    return int(min(max(ticks, joint.min), joint.max))


def limits_deg(joint: JointParams) -> tuple[float, float]:
    """The joint's angle range (lowest, highest) in degrees."""
    a, b = ticks_to_deg(joint.min, joint), ticks_to_deg(joint.max, joint)
    return (min(a, b), max(a, b))


def tick_rad(joint: JointParams) -> float:
    """One tick of the joint, in radians: the finest step the controller can command."""
    return math.radians(90.0 / joint.ticks_per_90)
