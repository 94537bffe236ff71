"""Servo ticks ↔ joint angles, as the Pioneer Arm's controller counts them.

One unsigned byte a joint: ``deg = sign * 90 / ticksPer90 * (ticks - center)`` and back,
clamped to the joint's own [min, max] (ARIA and Player's conversion; ``sign`` is -1 for
joints 1-3 there). A Feetech servo counts the same way in its own steps (4096 a turn,
1024 per 90°, centred at ``steps_center``): :func:`servo_params` gives each joint's
conversion for the rig's arm protocol, so limits and the simulated servos follow it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from hgtool.rig import ArmCfg, JointCfg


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


STS3215_STEPS_S = 3000.0  # an STS3215 unloaded: about 0.22 s / 60°


@dataclass(frozen=True)
class StepJoint:
    """A Feetech servo's conversion, in its steps, for the functions above."""

    center: int
    min: int
    max: int
    sign: int
    ticks_per_90: int = 1024  # 4096 steps a turn
    speed_ms: float = 1000.0 / STS3215_STEPS_S


def servo_params(arm: ArmCfg) -> list[JointCfg | StepJoint]:
    """Each joint's tick conversion as the rig's arm counts: the P2OS fields of the joint
    table, or for ``protocol = "feetech"`` its steps (the calibrated range, else the whole
    turn)."""
    if arm.protocol != "feetech":
        return list(arm.joints)
    return [StepJoint(j.steps_center, 0 if j.steps_min is None else j.steps_min,
                      4095 if j.steps_max is None else j.steps_max, j.sign) for j in arm.joints]
