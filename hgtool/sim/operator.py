"""The simulated person: watches the view, holds the stick, feels the force, and works out
which way to push. docs/operator-model.md says what it models and where each number comes
from; this is the summary.

**Perception.** The person sees where the object truly projects (not through hgtool's
detector), with Gaussian noise of ``perception_noise_px``, and acts on what they saw
``reaction_s`` ago; they feel the stick's force ``haptic_reaction_s`` after it is rendered.

**The mapping problem** (the paper: "the operator has to decide where to move the arm").
The camera rides on the arm, so for a newcomer it is a guess whether pushing the stick
toward the side of the view the object is on brings it to the centre (the camera goes to
the object) or takes it away (the object goes with the stick). Per stick axis the person
holds a belief ``b`` in [-1, 1]: +1 sure of the first, -1 sure of the second, 0 no idea.
Offsets are in the stick's frame, ``o = (du, -dv)``: right and up of the centre positive.

**Evidence.** Two channels move the belief:

- *Eyes*: while the stick is deflected beyond the mapping's deadzone, the person sees the
  object move in the view; motion toward the centre while pushing toward the object
  supports +1. ``evidence_px`` of such motion during a deliberate push (a quarter of the
  stick's travel) is one whole unit (unsure to sure); during a slighter push, in
  proportion.
- *Touch*: a felt force says which way to push, and the person believes it as far as they
  trust it (``trust`` per axis, starting at ``force_trust``): a force component ``f`` gives
  ``trust · min(1, |f| / force_direction) / force_decision_s`` per second toward the side
  it points to. Once the eyes have gathered a whole unit against what the force says on
  an axis, the person stops listening to it there for the rest of the trial.

The force has no other way in: the person does not know whether a trial is guided. A zero
force tells nothing (and the person is then exactly the unguided one); a wrong one
misleads until the eyes overrule it. The force also pushes the stick physically (below).

**Decision.** The person moves an axis once ``|b|`` reaches a bound that falls from 1 at the
trial's first frame to 0 after ``decision_s`` (±``decision_jitter``, per trial): an urgency
bound. With no evidence at all, they then try a guess (their prior's side, or a coin).

**Action.** Aim the stick proportionally to the seen offset (``visual_gain`` per 100 px, on
the side the belief says), boldly when sure and tentatively when not (a share
``tentative`` of the gain at b = 0), capped at ``max_deflection``; let go within
``settle_px`` of the centre.

**Practice.** At a trial's end the next trial's starting belief moves by ``practice_rate``
toward the belief the person ended with, and their trust in the force toward how much of
what it said the eyes confirmed (delta rule, one rate for both).

**Hand and stick.** A mass-spring-damper in stick units: the hand is a spring
(``hand_stiffness``) toward the intended deflection, so the force (``force_gain`` × the
rendered fraction) physically moves the stick, and a relaxed hand most of all;
``motor_noise`` is a slow tremor (Ornstein-Uhlenbeck, 0.2 s). The stick stops at ±1.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from hgtool.rig import OperatorCfg

_SUBSTEP_S = 0.002
_TREMOR_TAU_S = 0.2
# Evidence adds up beyond certainty (the belief is its clip to [-1, 1]), so that noise in
# the last few frames cannot undo what was seen clearly; capped, so that a change of the
# mapping could still be learnt within a trial.
_EVIDENCE_MAX = 4.0
# A push of a quarter of the stick's travel beyond its deadzone is a deliberate one: what
# the eyes see then counts in full, after a slighter push in proportion (the likelihood
# ratio of the two mappings grows with the push).
_DELIBERATE = 0.25
Offset = tuple[float, float]


T = TypeVar("T")


def delayed(line: deque[tuple[float, T]], t: float) -> T | None:
    """The newest entry of a time-ordered delay line at or before ``t`` (older ones dropped)."""
    while len(line) > 1 and line[1][0] <= t:
        line.popleft()
    if not line or line[0][0] > t:
        return None
    return line[0][1]


def practised_intents(cfg: OperatorCfg, offsets_px: np.ndarray) -> np.ndarray:
    """:meth:`SimOperator.practised_intent` for many views at once: offsets (N, 2; px from
    the image centre, u right, v down) → sticks (N, 2), the same numbers to the bit (the
    same operations in the same order, the norm by ``math.hypot``). The teacher labels
    every state of every demonstration with it."""
    seen = np.column_stack([offsets_px[:, 0], -offsets_px[:, 1]]).astype(float)
    out = (1.0 * cfg.visual_gain) * seen / 100.0
    norm = np.fromiter((math.hypot(a, b) for a, b in out), float, len(out))
    nudge = (norm > 0) & (norm < cfg.min_push)
    cap = norm > cfg.max_deflection
    out[nudge] = out[nudge] * cfg.min_push / norm[nudge, None]
    out[cap] = out[cap] * cfg.max_deflection / norm[cap, None]
    out[(np.abs(seen[:, 0]) <= cfg.settle_px) & (np.abs(seen[:, 1]) <= cfg.settle_px)] = 0.0
    return out


def move_hand(state: tuple[float, float, float, float], aim: tuple[float, float],
              push: tuple[float, float], hand: tuple[float, float, float],
              dt: float) -> tuple[float, float, float, float]:
    """Hand and stick over ``dt`` (s) as a mass–spring–damper in stick units: state (x, y,
    ẋ, ẏ), the hand a spring of stiffness k toward ``aim``, damping c, mass m (``hand``),
    ``push`` the force's g·f: m·ẍ = k·(aim − x) − c·ẋ + g·f, by semi-implicit Euler in
    sub-steps of at most ``_SUBSTEP_S``; the stick stops at ±1."""
    px, py, vx, vy = state
    (ix, iy), (fx, fy), (k, c, m) = aim, push, hand
    steps = max(1, math.ceil(dt / _SUBSTEP_S))
    h = dt / steps
    for _ in range(steps):
        vx += h * (k * (ix - px) - c * vx + fx) / m
        vy += h * (k * (iy - py) - c * vy + fy) / m
        px += h * vx
        py += h * vy
        if abs(px) > 1.0:
            px, vx = math.copysign(1.0, px), 0.0
        if abs(py) > 1.0:
            py, vy = math.copysign(1.0, py), 0.0
    return px, py, vx, vy


class SimOperator:
    def __init__(self, cfg: OperatorCfg, rng: np.random.Generator, deadzone: float = 0.06) -> None:
        self.cfg, self.rng, self.deadzone = cfg, rng, deadzone
        self.trials_done = 0
        self.px = self.py = self.vx = self.vy = 0.0
        self.nx = self.ny = 0.0  # tremor
        self.percepts: deque[tuple[float, Offset | None]] = deque()  # (t, seen offset or None)
        self.felt: deque[tuple[float, Offset]] = deque()  # (t, rendered force)
        self.sticks: deque[tuple[float, Offset]] = deque()  # (t, stick), for what the eyes see
        self.active = False
        self.buttons: tuple[str, ...] = ()  # the buttons the hand holds down
        self.override: Callable[[], tuple[float, float]] | None = None  # the grasp's aim
        # what the person carries from trial to trial; per axis in Python floats throughout
        # (numpy's calls on two numbers cost more than the sums: a tenth of a tick)
        self.prior = [cfg.prior_belief] * 2
        self.trust = [cfg.force_trust] * 2
        self._trial_state(0.0)

    def _trial_state(self, t: float) -> None:
        self.t_start = t
        self.belief = list(self.prior)
        self.decided = [False, False]
        self.eyes = [0.0, 0.0]  # this trial's evidence from the eyes (+: supports +1)
        self.touch = [[0.0, 0.0], [0.0, 0.0]]  # force evidence felt for (+1, -1), per axis
        self.vetoed = [False, False]  # the eyes overruled the force on this axis
        self.last_seen: tuple[float, Offset] | None = None
        self.decision_s = self.cfg.decision_s
        self.guess = [1.0, 1.0]

    def start_trial(self, t: float) -> None:
        cfg = self.cfg
        self.active = True
        self._trial_state(t)
        jitter = max(0.05, 1.0 + cfg.decision_jitter * float(self.rng.standard_normal()))
        self.decision_s = cfg.decision_s * jitter
        coin = self.rng.random(2).tolist()
        self.guess = [1.0 if p > 0 else -1.0 if p < 0 else 1.0 if c < 0.5 else -1.0
                      for p, c in zip(self.prior, coin, strict=True)]
        self.percepts.clear()
        self.felt.clear()
        self.sticks.clear()

    def end_trial(self) -> None:
        """The trial is over: the person lets go of the stick, and learns from it."""
        if self.active:
            rate = self.cfg.practice_rate
            certainty = self.certainty
            self.prior = [p + rate * (c - p) for p, c in zip(self.prior, certainty, strict=True)]
            for i, (c, (plus, minus)) in enumerate(zip(certainty, self.touch, strict=True)):
                felt = plus + minus
                agreed = plus if c >= 0 else minus  # the side the person concluded
                agreement = agreed / felt if felt > 0 else self.trust[i]
                self.trust[i] += rate * (agreement - self.trust[i])
        self.active = False
        self.trials_done += 1

    def see(self, t: float, offset_px: tuple[float, float] | None) -> None:
        """What the camera view shows at ``t``: the object's offset from the image centre
        (px, u right, v down), or None if it is out of view."""
        if offset_px is not None and self.cfg.perception_noise_px > 0:
            nu, nv = self.rng.standard_normal(2).tolist()
            noise = self.cfg.perception_noise_px
            offset_px = (offset_px[0] + nu * noise, offset_px[1] + nv * noise)
        self.percepts.append((t, offset_px))

    def _seen(self, t: float) -> Offset | None:
        """The newest percept old enough to be acted on at ``t``, in the stick's frame."""
        seen = delayed(self.percepts, t - self.cfg.reaction_s)
        if seen is None:
            return None
        du, dv = seen
        return (float(du), -float(dv))

    def bound(self, t: float) -> float:
        """The urgency bound the belief must reach for the person to move (1 → 0)."""
        if self.decision_s <= 0:
            return 0.0
        return max(0.0, 1.0 - (t - self.t_start) / self.decision_s)

    def _observe(self, t: float, dt: float) -> Offset | None:
        """Update the belief with what the eyes and the hand tell at ``t``; the seen offset."""
        cfg = self.cfg
        seen = self._seen(t)
        when = t - cfg.reaction_s
        if seen is not None and self.last_seen is not None:
            t_prev, prev = self.last_seen
            if when > t_prev:
                stick = delayed(self.sticks, t_prev)
                if stick is not None:
                    for i in range(2):
                        # how far the push went beyond the deadzone, as a share of a
                        # deliberate push: a slight push explains little of what moves
                        s = stick[i]
                        push = (abs(s) - self.deadzone) / (1.0 - self.deadzone) / _DELIBERATE
                        if push > 0:
                            # pushed along +o: motion toward the centre supports +1
                            e = -(seen[i] - prev[i]) * math.copysign(min(push, 1.0), s) \
                                / cfg.evidence_px
                            self.eyes[i] += e
                            self.belief[i] += e
        if seen is not None and (self.last_seen is None or when > self.last_seen[0]):
            self.last_seen = (when, seen)
        force = delayed(self.felt, t - cfg.haptic_reaction_s)
        if force is not None and seen is not None and dt > 0:
            for i in range(2):
                f = force[i]
                if f == 0.0 or abs(seen[i]) <= cfg.settle_px:
                    continue
                side = 1.0 if (f > 0) == (seen[i] > 0) else -1.0  # the force says push along o?
                rate = min(1.0, abs(f) / cfg.force_direction) / cfg.force_decision_s
                self.touch[i][0 if side > 0 else 1] += rate * dt
                if self.vetoed[i]:
                    continue
                if self.eyes[i] * side <= -1.0:  # the eyes have seen it point the wrong way
                    self.vetoed[i] = True
                    continue
                self.belief[i] += side * self.trust[i] * rate * dt
        self.belief = [min(max(b, -_EVIDENCE_MAX), _EVIDENCE_MAX) for b in self.belief]
        return seen

    def _aim(self, seen: Offset, vigor: tuple[float, float]) -> tuple[float, float]:
        """The stick for a seen offset (stick frame), ``vigor`` per axis signed by the
        belief: proportional, capped at ``max_deflection``; nothing within ``settle_px``."""
        cfg = self.cfg
        if abs(seen[0]) <= cfg.settle_px and abs(seen[1]) <= cfg.settle_px:
            return (0.0, 0.0)
        ix = vigor[0] * cfg.visual_gain * seen[0] / 100.0
        iy = vigor[1] * cfg.visual_gain * seen[1] / 100.0
        norm = math.hypot(ix, iy)
        if 0 < norm < cfg.min_push:  # a nudge: at least past the deadzone, or nothing moves
            ix, iy = ix * cfg.min_push / norm, iy * cfg.min_push / norm
        elif norm > cfg.max_deflection:
            ix, iy = ix * cfg.max_deflection / norm, iy * cfg.max_deflection / norm
        return (ix, iy)

    def practised_intent(self, offset_px: tuple[float, float]) -> tuple[float, float]:
        """Where a practised person, sure that pushing toward the object brings it to the
        centre (as the planar mapping does), would hold the stick seeing the object at
        ``offset_px`` (px from the image centre, u right, v down): what they would answer
        if asked at that state (the labels of :mod:`hgtool.learn.dagger`)."""
        return self._aim((offset_px[0], -offset_px[1]), (1.0, 1.0))

    def intent(self, t: float, dt: float = 0.0) -> tuple[float, float]:
        """Where the person means to hold the stick at ``t`` (and what they learnt by then)."""
        if not self.active:
            return (0.0, 0.0)
        seen = self._observe(t, dt)
        if seen is None:
            return (0.0, 0.0)
        cfg = self.cfg
        bound = self.bound(t) - 1e-12
        vigor = []
        for i, (b, guess) in enumerate(zip(self.belief, self.guess, strict=True)):
            b = min(max(b, -1.0), 1.0)  # the certainty
            if abs(b) >= bound:
                self.decided[i] = True
            side = math.copysign(1.0, b) if b != 0 else guess
            vigor.append(side * (cfg.tentative + (1.0 - cfg.tentative) * abs(b))
                         if self.decided[i] else 0.0)
        return self._aim(seen, (vigor[0], vigor[1]))

    def advance(self, t0: float, t1: float, force: tuple[float, float]) -> None:
        """Move hand and stick from ``t0`` to ``t1`` under the force (fractions of maximum)."""
        if t1 <= t0:
            return
        cfg = self.cfg
        fx, fy = force
        if self.active:
            self.felt.append((t0, (fx, fy)))
            self.sticks.append((t0, (self.px, self.py)))
        ix, iy = self.override() if self.override is not None else self.intent(t0, t1 - t0)
        if self.active and cfg.motor_noise > 0:
            a = math.exp(-(t1 - t0) / _TREMOR_TAU_S)
            nx, ny = self.rng.standard_normal(2).tolist()
            scale = math.sqrt(1 - a * a)
            self.nx = a * self.nx + nx * cfg.motor_noise * scale
            self.ny = a * self.ny + ny * cfg.motor_noise * scale
            if ix or iy:
                ix, iy = ix + self.nx, iy + self.ny
        k, c, m, g = cfg.hand_stiffness, cfg.damping, cfg.mass, cfg.force_gain
        if not self.active:
            k = k * 0.5  # the stick returns to rest on its own, more slowly
        elif not (self.decided[0] and self.decided[1]):
            # an axis not yet decided is held at rest, and given to the force only as far
            # as the person trusts it: they push back against the rest
            fx = fx if self.decided[0] else fx * self.trust[0]
            fy = fy if self.decided[1] else fy * self.trust[1]
        self.px, self.py, self.vx, self.vy = move_hand(
            (self.px, self.py, self.vx, self.vy), (ix, iy), (g * fx, g * fy), (k, c, m), t1 - t0)

    @property
    def certainty(self) -> list[float]:
        """The belief per axis in [-1, 1] (the evidence, clipped)."""
        return [min(max(b, -1.0), 1.0) for b in self.belief]

    @property
    def stick(self) -> tuple[float, float]:
        return (self.px, self.py)
