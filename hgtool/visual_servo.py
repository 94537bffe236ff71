"""The hand-written baseline: a proportional visual servo through the teleoperation mapping.

Each frame the detected object's offset from the image centre becomes a stick deflection,
``gain`` per 100 px (image right → stick right, image up → stick forward), clipped to
``max_deflection``, and goes through the same mapping the person's stick goes through.
No learning, no history: what a learned policy must beat to have learnt anything a line
of code does not already do. Its gain is the rig file's (``[baseline]``), never tuned on
the places it is tested at.
"""

from __future__ import annotations

import math

import numpy as np

from hgtool.drivers.base import JoystickState
from hgtool.guidance.mapping import JointMapping, PlanarMapping
from hgtool.guidance.vision import Target
from hgtool.log.writer import Item
from hgtool.rig import BaselineCfg


def servo_stick(target: Target, gain: float, max_deflection: float) -> tuple[float, float]:
    """The stick deflection for the target's offset (:func:`servo_xy`); none when the
    object is not seen."""
    if not target.detected:
        return (0.0, 0.0)
    return servo_xy((target.offset_u, target.offset_v), gain, max_deflection)


def servo_xy(offset_px: tuple[float, float], gain: float,
             max_deflection: float) -> tuple[float, float]:
    """The stick deflection for an offset (du, dv px): (gain·du/100, −gain·dv/100), scaled
    down to ``max_deflection`` as a vector."""
    x, y = gain * offset_px[0] / 100.0, -gain * offset_px[1] / 100.0
    norm = math.hypot(x, y)
    if norm > max_deflection:
        x, y = x * max_deflection / norm, y * max_deflection / norm
    return (x, y)


class VisualServo:
    """A controller of the loop (see :class:`hgtool.loop.Controller`)."""

    name = "visual servo"

    def __init__(self, mapping: PlanarMapping | JointMapping, cfg: BaselineCfg) -> None:
        self.mapping, self.cfg = mapping, cfg
        self.outbox: list[Item] = []
        self.steps = 0

    def reset(self, q: np.ndarray) -> None:
        self.mapping.reset(q)
        self.steps = 0

    def step(self, target: Target, stick: JoystickState, dt: float, t_ns: int) -> np.ndarray:
        x, y = servo_stick(target, self.cfg.gain, self.cfg.max_deflection)
        self.steps += 1
        return self.mapping.step(JoystickState(x=x, y=y), dt)
