"""The simulated person: watches the camera view, holds the stick, feels the force.

Perception: the person sees where the object is in the image (its true projection, since a
person does not see through our detector), with Gaussian noise of ``perception_noise_px``,
and acts on what they saw ``reaction_s`` ago (visual reaction time, about 0.2 s).

Decision: aim the stick where the object is (right of centre → right, above → forward),
proportional to the seen offset (``visual_gain`` per 100 px, capped at ``max_deflection``),
and let go once it looks centred (within ``settle_px``). Without guidance the person first
hesitates, choosing a direction (``hesitation_s``); with guidance the force tells the
direction, so they start ``haptic_reaction_s`` after first feeling it (touch is answered
faster than sight, about 0.13 s) unless their hesitation ends sooner.

Practice: hesitation and gain move from their first-trial to their final values with a
time constant of ``practice_trials`` trials (the paper's operators were faster in their
last 10 trials, with and without guidance).

Hand and stick: a mass–spring–damper in stick units, the hand a spring of stiffness
``hand_stiffness`` toward the intended deflection, so the guidance force (``force_gain`` ×
the commanded fraction) physically moves the stick; ``motor_noise`` is a slow tremor
(Ornstein–Uhlenbeck, 0.2 s). The stick stops at ±1.

The defaults are placeholders chosen to give centring times of the paper's order (2–3 s);
the force-free ones are to be fitted to the paper's unguided row (Table I).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from hgtool.rig import OperatorCfg

_SUBSTEP_S = 0.002
_TREMOR_TAU_S = 0.2


class SimOperator:
    def __init__(self, cfg: OperatorCfg, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.trials_done = 0
        self.px = self.py = self.vx = self.vy = 0.0
        self.nx = self.ny = 0.0  # tremor
        self.percepts: deque[tuple[float, tuple[float, float] | None]] = deque()
        self.active = False
        self.guided = False
        self.t_start = 0.0
        self.t_onset = math.inf
        self.t_felt = math.inf
        self.gain = cfg.visual_gain
        self.buttons: tuple[str, ...] = ()  # the buttons the hand holds down

    def _practised(self, first: float, final: float) -> float:
        return final + (first - final) * math.exp(-self.trials_done / self.cfg.practice_trials)

    def start_trial(self, t: float, guided: bool) -> None:
        cfg = self.cfg
        self.active, self.guided, self.t_start = True, guided, t
        jitter = max(0.0, 1.0 + 0.2 * float(self.rng.standard_normal()))
        hesitation = self._practised(cfg.hesitation_s, cfg.hesitation_final_s) * jitter
        self.t_onset = t + hesitation
        self.t_felt = math.inf
        self.gain = self._practised(cfg.visual_gain, cfg.visual_gain_final)
        self.percepts.clear()

    def end_trial(self) -> None:
        """The trial is over: the person lets go of the stick."""
        self.active = False
        self.trials_done += 1

    def see(self, t: float, offset_px: tuple[float, float] | None) -> None:
        """What the camera view shows at time ``t``: the object's offset, or None if out of view."""
        if offset_px is not None and self.cfg.perception_noise_px > 0:
            n = self.rng.standard_normal(2) * self.cfg.perception_noise_px
            offset_px = (offset_px[0] + float(n[0]), offset_px[1] + float(n[1]))
        self.percepts.append((t, offset_px))

    def _percept(self, t: float) -> tuple[float, float] | None:
        """The latest percept old enough to be acted on at ``t``."""
        ready = t - self.cfg.reaction_s
        while len(self.percepts) > 1 and self.percepts[1][0] <= ready:
            self.percepts.popleft()
        if not self.percepts or self.percepts[0][0] > ready:
            return None
        return self.percepts[0][1]

    def intent(self, t: float) -> tuple[float, float]:
        """Where the person means to hold the stick at time ``t``."""
        if not self.active or t < min(self.t_onset, self.t_felt + self.cfg.haptic_reaction_s):
            return (0.0, 0.0)
        seen = self._percept(t)
        if seen is None:
            return (0.0, 0.0)
        du, dv = seen
        if abs(du) <= self.cfg.settle_px and abs(dv) <= self.cfg.settle_px:
            return (0.0, 0.0)
        # right of centre → push right; above centre (v < 0) → push forward
        ix, iy = self.gain * du / 100.0, -self.gain * dv / 100.0
        norm = math.hypot(ix, iy)
        if norm > self.cfg.max_deflection:
            ix, iy = ix * self.cfg.max_deflection / norm, iy * self.cfg.max_deflection / norm
        return (ix, iy)

    def advance(self, t0: float, t1: float, force: tuple[float, float]) -> None:
        """Move hand and stick from ``t0`` to ``t1`` under the force (fractions of maximum)."""
        if t1 <= t0:
            return
        cfg = self.cfg
        fx, fy = force
        if self.guided and self.active and math.hypot(fx, fy) > 0 and self.t_felt == math.inf:
            self.t_felt = t0
        ix, iy = self.intent(t0)
        if self.active and cfg.motor_noise > 0:
            a = math.exp(-(t1 - t0) / _TREMOR_TAU_S)
            n = self.rng.standard_normal(2) * cfg.motor_noise * math.sqrt(1 - a * a)
            self.nx, self.ny = a * self.nx + float(n[0]), a * self.ny + float(n[1])
            if ix or iy:
                ix, iy = ix + self.nx, iy + self.ny
        k, c, m, g = cfg.hand_stiffness, cfg.damping, cfg.mass, cfg.force_gain
        if not self.active:
            k = k * 0.5  # the stick returns to rest on its own, more slowly
        px, py, vx, vy = self.px, self.py, self.vx, self.vy
        steps = max(1, math.ceil((t1 - t0) / _SUBSTEP_S))
        h = (t1 - t0) / steps
        for _ in range(steps):
            vx += h * (k * (ix - px) - c * vx + g * fx) / m
            vy += h * (k * (iy - py) - c * vy + g * fy) / m
            px += h * vx
            py += h * vy
            if abs(px) > 1.0:
                px, vx = math.copysign(1.0, px), 0.0
            if abs(py) > 1.0:
                py, vy = math.copysign(1.0, py), 0.0
        self.px, self.py, self.vx, self.vy = px, py, vx, vy

    @property
    def stick(self) -> tuple[float, float]:
        return (self.px, self.py)
