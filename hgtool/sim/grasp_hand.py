"""The simulated person's hand after the object is centred (``--task grasp``).

The person has just centred the object, so they know which way the stick moves the view
(the centring taught them); what is left is a routine a person follows by eye and by feel:

1. **align**: bring the object to where the jaws will come down (the grasp point the view
   shows between the jaws) with x and y, then square the jaws to its faces with the twist
   (turning first would swing the view: the camera turns about the jaws' axis);
2. **descend** with the throttle while it stays there; once the object is too close to
   see, straight down, until the arm stops (the fingertips at the table: they feel it);
3. **close** (one press of the grip button) and feel whether the jaws stopped on something
   (a gap left) or met (a miss: open, rise, align again);
4. **lift** to about 7 cm and hold; if the jaws snap shut (it slipped out), open, rise and
   start again.

Everything seen comes ``reaction_s`` late with ``perception_noise_px`` (and 2° on the
angle), everything felt ``haptic_reaction_s`` late, as for the centring person
(:mod:`hgtool.sim.operator`). The stick's x and y go through the same hand dynamics as
the centring person's (the force still acts on them); twist and throttle are set directly.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hgtool.rig import GraspCfg, OperatorCfg
from hgtool.sim.operator import delayed

ALIGN_PX, ALIGN_DEG = 10.0, 5.0  # close enough to go down
LIFT_TO_M = 0.07  # fingertips this high over the table: lifted far enough
GRIP_NOISE_DEG = 2.0


@dataclass(frozen=True)
class View:
    """What the eyes get at one moment: the object's offset from the grasp point (px, u
    right, v down) and how far the jaws are off square to it (deg, signed), or None when
    it is not in view."""

    offset_px: tuple[float, float] | None
    yaw_error_deg: float | None


@dataclass(frozen=True)
class Feel:
    """What the hand feels: the fingertips' height over the table (m) and the jaws' gap (m)."""

    tip_m: float
    gap_m: float


class GraspHand:
    def __init__(self, cfg: OperatorCfg, grasp: GraspCfg, rng: np.random.Generator,
                 grip_button: str, twist_sign: float,
                 aim: Callable[[tuple[float, float]], tuple[float, float]],
                 angle_noise_deg: float = GRIP_NOISE_DEG) -> None:
        """``twist_sign``: which way a positive twist turns the jaws (the person knows it
        from the view turning as they twist); ``aim``: the stick a practised person holds
        for an offset (px, u right, v down): the centring person's own
        (:meth:`hgtool.sim.operator.SimOperator.practised_intent`); ``angle_noise_deg``: how
        well the eye judges the jaws' squareness."""
        self.cfg, self.grasp, self.rng, self.aim = cfg, grasp, rng, aim
        self.angle_noise_deg = angle_noise_deg
        self.grip_button, self.twist_sign = grip_button, twist_sign
        self.active = False
        self._seen: deque[tuple[float, View]] = deque()
        self._felt: deque[tuple[float, Feel]] = deque()
        self.phase = "align"
        self.xy = (0.0, 0.0)
        self.twist = self.throttle = 0.0
        self.buttons: tuple[str, ...] = ()
        self._since = 0.0
        self._last_tip: tuple[float, float] | None = None  # (t, tip) when it last went down
        self._press_until = -1.0

    def start(self, t: float) -> None:
        self.active, self.phase, self._since = True, "align", t
        self._press_until, self._last_tip = -math.inf, None
        self._seen.clear()
        self._felt.clear()

    def stop(self) -> None:
        self.active = False
        self.xy, self.twist, self.throttle, self.buttons = (0.0, 0.0), 0.0, 0.0, ()

    def see(self, t: float, view: View) -> None:
        noise = self.rng.standard_normal(3)
        off = view.offset_px
        if off is not None:
            n = self.cfg.perception_noise_px
            off = (off[0] + n * float(noise[0]), off[1] + n * float(noise[1]))
        yaw = None if view.yaw_error_deg is None else \
            view.yaw_error_deg + self.angle_noise_deg * float(noise[2])
        self._seen.append((t, View(off, yaw)))

    def feel(self, t: float, feel: Feel) -> None:
        self._felt.append((t, feel))

    def _press(self, t: float) -> None:
        self._press_until = t + 0.1

    def _to(self, phase: str, t: float) -> None:
        self.phase, self._since = phase, t

    def update(self, t: float) -> None:
        """Decide the stick at ``t`` from what was seen and felt by then."""
        if not self.active:
            return
        cfg = self.cfg
        view = delayed(self._seen, t - cfg.reaction_s)
        feel = delayed(self._felt, t - cfg.haptic_reaction_s)
        self.buttons = (self.grip_button,) if t < self._press_until else ()
        if feel is None:
            return
        x = y = twist = throttle = 0.0
        in_phase = t - self._since
        if self.phase in ("align", "descend"):
            seen = view is not None and view.offset_px is not None
            if seen:
                assert view is not None and view.offset_px is not None
                u, v = view.offset_px
                x, y = self.aim((u, v))
                err = view.yaw_error_deg or 0.0
                # square the jaws once the object is under them: the camera turns about the
                # jaws' axis, so a turn then leaves the object where it is in the view
                if math.hypot(u, v) <= 2 * ALIGN_PX and abs(err) >= 1.0:
                    twist = max(-0.8, min(0.8, -self.twist_sign * err / 20.0))
                aligned = math.hypot(u, v) <= ALIGN_PX and abs(err) <= ALIGN_DEG
                if self.phase == "align" and aligned:
                    self._to("descend", t)
                    self._last_tip = (t, feel.tip_m)
                throttle = -0.7 if self.phase == "descend" and \
                    math.hypot(u, v) <= 2 * ALIGN_PX else 0.0
            elif self.phase == "descend":
                throttle = -0.7  # too close to see: straight down
            else:
                throttle = 0.7  # not in view: rise until it is
            if self.phase == "descend":
                assert self._last_tip is not None
                if feel.tip_m < self._last_tip[1] - 1e-4:
                    self._last_tip = (t, feel.tip_m)
                elif t - self._last_tip[0] >= 0.3 and throttle < 0:  # the arm stopped: the table
                    self._press(t)
                    self._to("close", t)
        elif self.phase == "close":
            if in_phase >= 0.2 + self.grasp.grip_rate_s:  # the jaws have done what they will
                if feel.gap_m > 0.003:
                    self._to("lift", t)
                else:
                    self._retry(t)
        elif self.phase == "lift":
            if feel.gap_m <= 0.001:  # it slipped out: the jaws snapped shut
                self._retry(t)
            else:
                throttle = 0.8 if feel.tip_m < LIFT_TO_M else 0.0
        elif self.phase == "retreat":
            throttle = 0.7
            if in_phase >= 1.0:
                self._to("align", t)
        self.xy, self.twist, self.throttle = (x, y), twist, throttle

    def _retry(self, t: float) -> None:
        self._press(t)  # open
        self._to("retreat", t)
