"""Fit the simulated person to the paper's unguided row of Table I, and only to it.

Two numbers (the unguided first-10 and last-10 means, 3165 and 2383 ms) fix two free
parameters, neither of which involves the force: how long a person with no evidence of
which way to push waits before trying a guess (``decision_s``), and how much one trial
teaches the next (``practice_rate``). Every other parameter keeps its a-priori value
(docs/operator-model.md). The guided row is then the model's prediction, not a fit: the
force reaches the person only through what it tells them.

The times are measured on simulated sessions averaged over several people (seeds); the
fit takes Newton steps with a Jacobian from finite differences (the two rows are smooth
but not linear in the parameters), and stops within ``tolerance`` of the paper. Where
the paper's row is out of reach (an arm too slow for its times, say), the nearest point
measured is returned and :attr:`Fit.fitted` says that it is no fit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hgtool.bench.people import run_people
from hgtool.bench.stats import PAPER, mean_or_nan
from hgtool.rig import OperatorCfg, Rig

TARGET = (PAPER["unguided"]["first10_ms"], PAPER["unguided"]["last10_ms"])
FITTED = ("decision_s", "practice_rate")
_BOUNDS = {"decision_s": (0.0, 30.0), "practice_rate": (0.0, 1.0)}


@dataclass(frozen=True)
class Rows:
    first: float
    last: float


def measure(rig: Rig, guidance: str, seeds: Sequence[int], trials: int = 20,
            jobs: int | None = None, places: int | None = None) -> Rows:
    """Mean first-half and second-half times over simulated people (one session each)."""
    firsts: list[float] = []
    lasts: list[float] = []
    for result in run_people(rig, guidance, seeds, trials=trials, places=places,  # type: ignore[arg-type]
                             command="hgtool bench calibrate", jobs=jobs):
        times = [t.time_ms for t in result.trials]
        firsts += times[: trials // 2]
        lasts += times[trials // 2 :]
    return Rows(mean_or_nan(firsts), mean_or_nan(lasts))


@dataclass(frozen=True)
class Fit:
    operator: OperatorCfg
    unguided: Rows
    steps: list[tuple[float, float, Rows]]  # (decision_s, practice_rate, the rows they gave)

    @property
    def fitted(self) -> bool:
        """Whether the unguided row is within 5 % of the paper's (what the centring study
        holds it to): on a rig whose arm is too slow (or too quick) for the paper's times
        no decision time gets there, and the nearest point is then no fit."""
        return within(self.unguided, TARGET, 5.0)

    @property
    def off_pct(self) -> float:
        """How far the unguided row is from the paper's, the worse half (%)."""
        return _off_pct(self.unguided)


def _off_pct(rows: Rows, target: tuple[float, float] = TARGET) -> float:
    """How far ``rows`` are from ``target``, the worse half (%; infinite for a half with no
    centred trial)."""
    gaps = [abs(v - t) / t for v, t in zip((rows.first, rows.last), target, strict=True)]
    return math.inf if any(math.isnan(g) for g in gaps) else 100.0 * max(gaps)  # max skips a NaN


def _with(op: OperatorCfg, values: Sequence[float] | np.ndarray) -> OperatorCfg:
    update = {}
    for name, v in zip(FITTED, values, strict=True):
        lo, hi = _BOUNDS[name]
        update[name] = round(min(max(float(v), lo), hi), 4)
    return op.model_copy(update=update)


def calibrate(rig: Rig, seeds: Sequence[int], iterations: int = 4, tolerance: float = 0.02,
              progress: Callable[[str], None] = lambda s: None, jobs: int | None = None) -> Fit:
    """Each iteration measures a star of five points around the current guess (the guess,
    and a step up and down in each parameter), fits the two rows as an affine function of
    the parameters by least squares (which averages the sessions' noise over the five),
    and moves to where that fit meets the paper; the steps shrink by half each time."""
    op = rig.operator
    target = np.array(TARGET)
    tried: list[tuple[OperatorCfg, Rows]] = []  # every point measured, in order

    def rows_of(o: OperatorCfg) -> np.ndarray:
        r = measure(rig.model_copy(update={"operator": o}), "off", seeds, jobs=jobs)
        tried.append((o, r))
        return np.array([r.first, r.last])

    h = np.array([0.3 * max(op.decision_s, 0.5), 0.4 * max(op.practice_rate, 0.02)])
    rows = None
    for i in range(iterations):
        x = np.array([op.decision_s, op.practice_rate])
        progress(f"step {i + 1}: decision {x[0]:.3f} s, practice rate {x[1]:.4f}")
        y = rows_of(op)
        rows = tried[-1][1]  # what ``op`` gives
        if within(rows, TARGET, 100.0 * tolerance):
            break
        xs, ys = [x], [y]
        for j in range(2):
            for sign in (-1.0, 1.0):
                probe = x.copy()
                probe[j] += sign * h[j]
                ys.append(rows_of(_with(op, probe)))
                xs.append(np.array([tried[-1][0].decision_s, tried[-1][0].practice_rate]))
        a = np.hstack([np.array(xs), np.ones((len(xs), 1))])
        coef, *_ = np.linalg.lstsq(a, np.array(ys), rcond=None)  # rows ≈ [x, 1] · coef
        try:
            best = np.linalg.solve(coef[:2].T, target - coef[2])
        except np.linalg.LinAlgError:
            break
        # stay within twice the star: the affine fit holds only near it
        op = _with(op, x + np.clip(best - x, -2 * h, 2 * h))
        h = h / 2
    else:
        rows_of(op)
        rows = tried[-1][1]
    assert rows is not None
    # the nearest point measured: where the paper's row is out of reach the steps go on
    # past it, and the last is not the best
    nearest, nearest_rows = min(tried, key=lambda t: _off_pct(t[1]))
    if _off_pct(nearest_rows) < _off_pct(rows):
        op, rows = nearest, nearest_rows
    return Fit(op, rows, [(o.decision_s, o.practice_rate, r) for o, r in tried])


def within(rows: Rows, target: tuple[float, float], pct: float) -> bool:
    return _off_pct(rows, target) <= pct
