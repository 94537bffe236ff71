"""Fit the simulated person to the paper's unguided row of Table I.

Two numbers (the unguided first-10 and last-10 means, 3165 and 2383 ms) fix two free
parameters: the hesitation before the first movement at the first trial
(``hesitation_s``) and after practice (``hesitation_final_s``). The other parameters that
do not involve the force keep their sourced values (reaction 0.2 s, practice time
constant, noise; see docs/operator-model.md). The guided row is then the model's
prediction, not a fit.

Trial k's hesitation is ``final + (first − final)·exp(−k/τ)``, so the two half means are
linear in (first, final) with weights w = mean exp(−k/τ) over each half: a Newton step on
that 2×2 system, with the times measured on simulated sessions averaged over several
people (seeds), converges in a few steps.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hgtool.bench.stats import PAPER, mean_or_nan
from hgtool.record import RecordOptions, Session
from hgtool.rig import OperatorCfg, Rig

TARGET = (PAPER["unguided"]["first10_ms"], PAPER["unguided"]["last10_ms"])


@dataclass(frozen=True)
class Rows:
    first: float
    last: float


def measure(rig: Rig, guidance: str, seeds: Sequence[int], trials: int = 20) -> Rows:
    """Mean first-half and second-half times over simulated people (one session each)."""
    firsts: list[float] = []
    lasts: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            opts = RecordOptions(out=Path(tmp) / f"{guidance}-{seed}.mcap", trials=trials,
                                 guidance=guidance, seed=seed, command="calibrate")  # type: ignore[arg-type]
            result = Session(rig, opts).run()
            times = [t.time_ms for t in result.trials]
            firsts += times[: trials // 2]
            lasts += times[trials // 2 :]
    return Rows(mean_or_nan(firsts), mean_or_nan(lasts))


def weights(tau: float, trials: int = 20) -> tuple[float, float]:
    k = np.arange(trials)
    w = np.exp(-k / tau)
    return float(w[: trials // 2].mean()), float(w[trials // 2 :].mean())


@dataclass(frozen=True)
class Fit:
    operator: OperatorCfg
    unguided: Rows
    steps: list[tuple[float, float, Rows]]


def calibrate(rig: Rig, seeds: Sequence[int], iterations: int = 5, tolerance: float = 0.01,
              progress: Callable[[str], None] = lambda s: None) -> Fit:
    op = rig.operator
    wf, wl = weights(op.practice_trials)
    # d(first, last)/d(first hesitation, final hesitation), in ms per s
    jac = np.array([[wf, 1 - wf], [wl, 1 - wl]]) * 1000.0
    steps = []
    for i in range(iterations):
        progress(f"step {i + 1}: hesitation {op.hesitation_s:.3f} → {op.hesitation_final_s:.3f} s")
        rows = measure(rig.model_copy(update={"operator": op}), "off", seeds)
        steps.append((op.hesitation_s, op.hesitation_final_s, rows))
        err = np.array([TARGET[0] - rows.first, TARGET[1] - rows.last])
        if np.all(np.abs(err) <= tolerance * np.array(TARGET)):
            break
        d0, d1 = np.linalg.solve(jac, err)
        op = op.model_copy(update={"hesitation_s": round(max(0.0, op.hesitation_s + d0), 3),
                                   "hesitation_final_s": round(max(0.0, op.hesitation_final_s + d1), 3)})
    else:
        rows = measure(rig.model_copy(update={"operator": op}), "off", seeds)
        steps.append((op.hesitation_s, op.hesitation_final_s, rows))
    return Fit(op, steps[-1][2], steps)


def within(rows: Rows, target: tuple[float, float], pct: float) -> bool:
    return all(not math.isnan(v) and abs(v - t) <= pct / 100 * t
               for v, t in zip((rows.first, rows.last), target, strict=True))
