"""The centring study's statistics: Table I, per-place spread, and the test between
conditions. Times in ms; trials that did not centre are left out of the means (and
counted).

Table I (paper): the mean time to centre over the first 10 and the last 10 of 20 trials,
and over all, with and without guidance; "N% faster" = (unguided − guided) / unguided.
For other trial counts the halves are the first ⌊N/2⌋ and the rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats

if TYPE_CHECKING:  # only for the annotations
    from hgtool.trial_runner import TrialResult

PAPER = {"guided": {"first10_ms": 2124.0, "last10_ms": 1793.0, "mean_ms": 1956.0},
         "unguided": {"first10_ms": 3165.0, "last10_ms": 2383.0, "mean_ms": 2774.0}}
PAPER_FASTER_PCT = {"first10": 33.0, "last10": 25.0, "total": 29.0}


@dataclass(frozen=True)
class Trial:
    index: int  # order within its condition
    place: int
    guided: bool
    time_ms: float  # NaN: did not centre
    reach_ms: float = math.nan  # to the first frame in '□' (≤ time_ms)

    @classmethod
    def of(cls, result: TrialResult) -> Trial:
        """A session's trial, as the study counts it."""
        return cls(result.index, result.place, result.guidance, result.time_ms, result.reach_ms)

    @property
    def overshoot_ms(self) -> float:
        """Of the time to centre, what came after the object first reached '□': the time
        lost to overshooting it, or drifting out again (NaN: did not centre)."""
        return self.time_ms - self.reach_ms


def summary_ms(values: Sequence[float], to_ms: float) -> dict[str, float]:
    """p50, p99 and max of timings, in ms (``to_ms``: 1000 for seconds, 0.001 for µs)."""
    a = np.asarray(values, dtype=float) * to_ms
    if a.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


def mean_or_nan(values: Sequence[float]) -> float:
    ok = [v for v in values if not math.isnan(v)]
    return float(np.mean(ok)) if ok else math.nan


def table_row(times_in_order: Sequence[float]) -> dict[str, float]:
    """first10, last10 (halves) and overall mean of one condition's trials, in order."""
    half = len(times_in_order) // 2
    return {"first10_ms": mean_or_nan(times_in_order[:half]),
            "last10_ms": mean_or_nan(times_in_order[half:]),
            "mean_ms": mean_or_nan(times_in_order)}


def faster_pct(guided: float, unguided: float) -> float:
    return 100.0 * (unguided - guided) / unguided if unguided else math.nan


def table_one(guided: Sequence[float], unguided: Sequence[float]) -> dict[str, dict[str, float]]:
    g, u = table_row(guided), table_row(unguided)
    return {"guided": g, "unguided": u, "faster_pct": {
        "first10": faster_pct(g["first10_ms"], u["first10_ms"]),
        "last10": faster_pct(g["last10_ms"], u["last10_ms"]),
        "total": faster_pct(g["mean_ms"], u["mean_ms"])}}


@dataclass(frozen=True)
class Spread:
    n: int
    mean: float
    std: float  # sample standard deviation (n − 1)
    ci95: tuple[float, float]  # Student's t interval for the mean


def spread(values: Sequence[float]) -> Spread:
    ok = np.array([v for v in values if not math.isnan(v)], dtype=float)
    n = len(ok)
    if n == 0:
        return Spread(0, math.nan, math.nan, (math.nan, math.nan))
    mean = float(ok.mean())
    if n == 1:
        return Spread(1, mean, math.nan, (math.nan, math.nan))
    std = float(ok.std(ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n)
    return Spread(n, mean, std, (mean - half, mean + half))


@dataclass(frozen=True)
class Test:
    name: str
    statistic: float
    p_value: float


def compare(guided: Sequence[float], unguided: Sequence[float]) -> Test:
    """Welch's t-test (unequal variances) of the centred trials' times."""
    g = [v for v in guided if not math.isnan(v)]
    u = [v for v in unguided if not math.isnan(v)]
    if len(g) < 2 or len(u) < 2:
        return Test("Welch's t", math.nan, math.nan)
    result = stats.ttest_ind(g, u, equal_var=False)
    return Test("Welch's t", float(result.statistic), float(result.pvalue))
