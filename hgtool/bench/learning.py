"""How well, and how fast, the learning works: k-fold comparison of the architectures, and
the time one inference step takes.

The variants, all through the same pipeline: the paper's hierarchy with history, the
hierarchy without history (H = 0), and one flat net for all joints. Each fold's trials are
held out in turn; the rest train (with their own held-out part for early stopping).

Beside them, the paper's own test (section III): the hierarchy learns *one* teleoperated
sequence and is then replayed on that same sequence. It asks less than the held-out
figure (the model has seen the trial it is judged on), but it is what the paper's 4.4 %
measures.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from hgtool.learn.dataset import Source, Trial
from hgtool.learn.policy import Policy
from hgtool.learn.train import (
    TrainConfig,
    TrialError,
    Yardsticks,
    final_errors,
    learn,
    split_trials,
)

PAPER_FINAL_ERROR_PCT = 4.4


@dataclass(frozen=True)
class Variant:
    name: str
    cfg: TrainConfig


def variants(base: TrainConfig) -> list[Variant]:
    return [
        Variant("hierarchical", replace(base, arch="hierarchical")),
        Variant("hierarchical, no history", replace(base, arch="hierarchical", history=0)),
        Variant("flat", replace(base, arch="flat")),
    ]


@dataclass
class VariantResult:
    name: str
    final_pct: list[float]
    final_mm: list[float]
    train_seconds: list[float]
    step_ms: dict[str, float]

    def run(self, train: Sequence[Trial], val: Sequence[Trial], test: Sequence[Trial],
            cfg: TrainConfig) -> None:
        """One training run: its time, its end errors on ``test``, and (the first time) the
        time of one inference step."""
        t0 = time.perf_counter()
        policy, _ = learn(train, val, cfg)
        self.train_seconds.append(time.perf_counter() - t0)
        for e in final_errors(policy, test):
            self.final_pct.append(e.final_pct)
            self.final_mm.append(e.final_mm)
        if not self.step_ms:
            self.step_ms = step_time_ms(policy)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "final_error_pct": _stats(self.final_pct),
                "final_error_mm": _stats(self.final_mm),
                "train_seconds": float(np.mean(self.train_seconds)), "step_ms": self.step_ms,
                "trials": len(self.final_pct)}


def _stats(v: Sequence[float]) -> dict[str, float]:
    return {"median": float(np.median(v)), "p90": float(np.percentile(v, 90))}


@dataclass
class Reference:
    """The same figure, for something other than a model, to read the variants against."""

    name: str
    errors: list[TrialError]

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "final_error_pct": _stats([e.final_pct for e in self.errors]),
                "final_error_mm": _stats([e.final_mm for e in self.errors]),
                "trials": len(self.errors)}


def references(trials: Sequence[Trial]) -> list[Reference]:
    """What the person and the arm allow, over every trial (each against the others from
    its start; :class:`hgtool.learn.train.Yardsticks`): the person's repeats, their mean
    end, and the person's end rounded to the arm's servo step; those that apply."""
    y = Yardsticks.of(trials, trials)
    found = [Reference("the person's repeats", y.repeats),
             Reference("their mean end", y.repeat_mean),
             Reference("rounded to the servo step", y.servo_rounding)]
    return [r for r in found if r.errors]


def folds(trials: Sequence[Trial], k: int, seed: int) -> list[list[int]]:
    order = np.random.default_rng([seed, 0xF01D]).permutation(len(trials))
    return [sorted(order[i::k].tolist()) for i in range(k)]


def step_time_ms(policy: Policy, steps: int = 2000) -> dict[str, float]:
    """Wall time of one inference step of the whole model (p50, p99), in ms."""
    state = policy.start([0.0, 0.3, -1.2, 0.0, -0.6])
    obj = np.array([30.0, -20.0])
    times = []
    for _ in range(steps):
        t0 = time.perf_counter_ns()
        policy.step(state, obj)
        times.append(time.perf_counter_ns() - t0)
    return {"p50": float(np.percentile(times, 50) / 1e6), "p99": float(np.percentile(times, 99) / 1e6)}


ONE_SEQUENCE = "the paper's test"  # the hierarchy, one sequence learned and replayed on itself


def one_sequence(trials: Sequence[Trial], base: TrainConfig, n: int,
                 on_fold: Callable[[str, int], None] = lambda name, fold: None) -> VariantResult:
    """The paper's test on ``n`` trials spread over the recording: each alone is learned,
    then replayed (open loop) on itself."""
    res = VariantResult(ONE_SEQUENCE, [], [], [], {})
    picks = sorted(set(np.linspace(0, len(trials) - 1, n).round().astype(int).tolist()))
    for f, i in enumerate(picks):
        on_fold(ONE_SEQUENCE, f)
        res.run([trials[i]], [], [trials[i]], base)
    return res


def compare(trials: Sequence[Trial], sources: Sequence[Source], base: TrainConfig, k: int,
            sequences: int = 0,
            on_fold: Callable[[str, int], None] = lambda name, fold: None) -> list[VariantResult]:
    """The k-fold comparison of the variants, then (``sequences`` > 0) the paper's test."""
    del sources
    results = []
    splits = folds(trials, k, base.seed)
    for variant in variants(base):
        res = VariantResult(variant.name, [], [], [], {})
        for f, held in enumerate(splits):
            on_fold(variant.name, f)
            held_set = set(held)
            rest = [t for i, t in enumerate(trials) if i not in held_set]
            test = [trials[i] for i in held]
            res.run(*split_trials(rest, base.val_fraction, base.seed + f), test, variant.cfg)
        results.append(res)
    if sequences > 0:
        results.append(one_sequence(trials, base, sequences, on_fold))
    return results
