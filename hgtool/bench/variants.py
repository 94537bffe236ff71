"""Guidance designs side by side: the centring study's guided condition, run again with
the rig's guidance changed one way at a time, against the same unguided people.

What the study is for is telling a good guidance design from a bad one before people are
run. Each variant is the rig's guidance with one thing changed; the simulated people are
the same (the same seeds), so the rows differ only by what the force says. A force that
says nothing (zero gains) must take as long as no force at all, and one that points the
wrong way must take longer. Laws of one's own (``--guidance-law``, :mod:`hgtool.guidance.law`)
are rows of the same table. Below them, ablations of the simulated person itself: the
channels through which the force reaches them (it pushes the hand, and it is believed).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hgtool.bench.people import run_people
from hgtool.bench.stats import Trial, faster_pct, mean_or_nan
from hgtool.errors import RunFault
from hgtool.guidance.law import LawMaker, describe
from hgtool.rig import GainPair, Rig


@dataclass(frozen=True)
class Variant:
    name: str
    what: str  # the one thing changed, in a few words
    rig: Rig
    person: bool = False  # an ablation of the simulated person, not of the guidance
    law: LawMaker | None = None  # another law than the rig's divided force


def _guidance(rig: Rig, **update: Any) -> Rig:
    return rig.model_copy(update={"guidance": rig.guidance.model_copy(update=update)})


def _person(rig: Rig, **update: Any) -> Rig:
    return rig.model_copy(update={"operator": rig.operator.model_copy(update=update)})


def variants(rig: Rig, laws: Sequence[LawMaker] = ()) -> list[Variant]:
    """The rig's guidance changed one way at a time, then each of ``laws``, then the
    person's ablations."""
    g = rig.guidance
    zero = GainPair(k_pc=0.0, k_nc=0.0)
    return [
        Variant("the rig's guidance", "as configured", rig),
        Variant("zero gains", "k_pc = k_nc = 0: nothing is felt", _guidance(
            rig, far=zero, near=zero, too_close=zero)),
        Variant("reversed", f"axis_signs = [{-g.axis_signs[0]}, {-g.axis_signs[1]}]: it pushes "
                "away from the object", _guidance(
                    rig, axis_signs=[-g.axis_signs[0], -g.axis_signs[1]])),
        Variant("90° off", f"rotation_deg = {g.rotation_deg + 90:.0f}: it pushes sideways",
                _guidance(rig, rotation_deg=((g.rotation_deg + 90 + 180) % 360) - 180)),
        Variant("no minimum force", "min_force = 0: weak forces near the goal go unfelt",
                _guidance(rig, min_force=0.0)),
        Variant("one gain pair", "far = near = too close = near's gains", _guidance(
            rig, far=g.near, too_close=g.near)),
        Variant("literal coefficient rule", "x_joy >= x_offset on the signed axes",
                _guidance(rig, coefficient_rule="literal")),
        *(Variant(f"law {Path(describe(law)).name}", f"--guidance-law {describe(law)}", rig,
                  law=law) for law in laws),
        Variant("it moves no hand", "person: force_gain = 0: it is felt, and pushes nothing",
                _person(rig, force_gain=0.0), person=True),
        Variant("not believed at first", "person: force_trust = 0: a newcomer ignores it",
                _person(rig, force_trust=0.0), person=True),
        Variant("neither at first", "person: both (trust still grows with practice, as far "
                "as the eyes confirm what it says)",
                _person(rig, force_gain=0.0, force_trust=0.0), person=True),
    ]


@dataclass(frozen=True)
class VariantRow:
    name: str
    what: str
    person: bool
    first_ms: float
    last_ms: float
    mean_ms: float
    faster_pct: float  # of the whole mean, against the unguided people
    timeouts: int
    overshoot_ms: float = math.nan  # the mean of the centred trials' Trial.overshoot_ms

    def to_json(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return None if math.isnan(x) else round(x, 1)

        return {"name": self.name, "what": self.what, "person_ablation": self.person,
                "first10_ms": r(self.first_ms), "last10_ms": r(self.last_ms),
                "mean_ms": r(self.mean_ms), "faster_pct": r(self.faster_pct),
                "timeouts": self.timeouts, "overshoot_ms": r(self.overshoot_ms)}


def run_variants(rig: Rig, unguided_mean_ms: float, *, people: int, seed: int, trials: int,
                 places: int, command: str, chosen: Sequence[Variant] | None = None,
                 status: Callable[[str], None] | None = None,
                 laws: Sequence[LawMaker] = ()) -> list[VariantRow]:
    """The guided condition once per variant (:func:`variants`, with ``laws``), with the
    study's simulated people."""
    rows = []
    for v in chosen if chosen is not None else variants(rig, laws):
        if status is not None:
            status(f"variant: {v.name}")
        runs = run_people(v.rig, "on", [seed + p for p in range(people)], trials=trials,
                          places=places, command=command, guidance_law=v.law)
        times: list[list[float]] = []
        overshoot: list[float] = []
        timeouts = 0
        for result in runs:
            if result.fault:
                raise RunFault(f"variant {v.name}: {result.fault}")
            trials_of = [Trial.of(t) for t in result.trials]
            times.append([t.time_ms for t in trials_of])
            overshoot += [t.overshoot_ms for t in trials_of]
            timeouts += sum(1 for t in result.trials if not t.centered)
        half = trials // 2
        first = [x for ts in times for x in ts[:half]]
        last = [x for ts in times for x in ts[half:]]
        mean = mean_or_nan(first + last)
        rows.append(VariantRow(v.name, v.what, v.person, mean_or_nan(first), mean_or_nan(last),
                               mean, faster_pct(mean, unguided_mean_ms), timeouts,
                               mean_or_nan(overshoot)))
    return rows


def variants_markdown(rows: Sequence[VariantRow], unguided: dict[str, float],
                      paper: dict[str, dict[str, float]]) -> str:
    """``variants.md``: the rows beside ``unguided`` (its table row and its ``overshoot_ms``
    mean) and the paper's guided row."""

    def ms(x: float) -> str:
        return "—" if math.isnan(x) else f"{x:.0f}"

    lines = ["# Guidance designs, side by side", "",
             "The guided condition of the centring study with one thing changed at a time; the "
             "same simulated people throughout. Faster: of the whole mean, against no force. "
             "Overshoot: of each time, the part after the object first reached '□' (mean).",
             "", "| variant | what changes | first 10 (ms) | last 10 (ms) | all (ms) | faster "
             "than unguided | overshoot (ms) | timeouts |", "|---|---|---|---|---|---|---|---|",
             f"| no force (unguided) | — | {ms(unguided['first10_ms'])} | "
             f"{ms(unguided['last10_ms'])} | {ms(unguided['mean_ms'])} | — | "
             f"{ms(unguided['overshoot_ms'])} | — |"]
    for r in rows:
        pct = "—" if math.isnan(r.faster_pct) else f"{r.faster_pct:+.0f}%"
        lines.append(f"| {r.name} | {r.what} | {ms(r.first_ms)} | {ms(r.last_ms)} | "
                     f"{ms(r.mean_ms)} | {pct} | {ms(r.overshoot_ms)} | {r.timeouts} |")
    p = paper
    lines += [f"| the paper, guided | — | {p['guided']['first10_ms']:.0f} | "
              f"{p['guided']['last10_ms']:.0f} | {p['guided']['mean_ms']:.0f} | "
              f"{faster_pct(p['guided']['mean_ms'], p['unguided']['mean_ms']):+.0f}% | — | — |"]
    return "\n".join(lines) + "\n"
