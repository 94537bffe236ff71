"""Servo ticks ↔ joint angles, as the Pioneer Arm's controller counts them.

One unsigned byte a joint: ``deg = sign * 90 / ticksPer90 * (ticks - center)`` and back,
clamped to the joint's own [min, max] (ARIA and Player's conversion; ``sign`` is -1 for
joints 1-3 there).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class JointParams(Protocol):
    center: int
    ticks_per_90: int
    min: int
    max: int
    sign: int


def ticks_to_deg(ticks: float, joint: JointParams) -> float:
    return joint.sign * 90.0 / joint.ticks_per_90 * (ticks - joint.center)


def deg_to_ticks(deg: float, joint: JointParams) -> int:
    ticks = joint.center + joint.sign * round(joint.ticks_per_90 * deg / 90.0)
    return int(min(max(ticks, joint.min), joint.max))


def limits_deg(joint: JointParams) -> tuple[float, float]:
    """The joint's angle range (lowest, highest) in degrees."""
    a, b = ticks_to_deg(joint.min, joint), ticks_to_deg(joint.max, joint)
    return (min(a, b), max(a, b))


def measured_step(positions: np.ndarray) -> np.ndarray:
    """Each joint's position resolution, as the arm's own reports show it: the median gap
    between neighbouring distinct positions it was measured at (one tick for a servo that
    reports ticks). ``positions``: (samples, joints); 0 for a joint that never moved."""
    steps = []
    for column in np.asarray(positions, dtype=float).T:
        gaps = np.diff(np.unique(np.round(column[np.isfinite(column)], 9)))
        steps.append(float(np.median(gaps)) if gaps.size else 0.0)
    return np.array(steps)
