"""The paper's centring-time study (Table I, Figures 7-8) as one command.

Each condition (guidance on, then off) runs its trials over the places in the paper's
order (trial i at place i mod K), recorded to MCAP. With the simulated operator each
condition starts a fresh person from the same seed, so the conditions differ only in the
guidance; with a person on a real rig, the person is told where to put the object between
trials and starts each with the trigger.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hgtool.bench import figures
from hgtool.bench.people import run_people
from hgtool.bench.stats import (
    PAPER,
    PAPER_FASTER_PCT,
    Spread,
    Test,
    Trial,
    compare,
    spread,
    table_one,
    table_row,
)
from hgtool.errors import BadInput, RunFault
from hgtool.guidance.law import LawMaker
from hgtool.log import files
from hgtool.log.reader import read_recording
from hgtool.log.series import trial_series
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session

CONDITIONS = (("guided", "on"), ("unguided", "off"))
OUTPUTS = ("table1.md", "trials.csv", "summary.json", "figure7.png", "figure8.png")


@dataclass
class StudyResult:
    out: Path
    trials: dict[str, list[Trial]]  # each condition's trials, person after person
    table: dict[str, dict[str, float]]
    per_place: dict[str, dict[int, Spread]]
    test: Test
    timeouts: dict[str, int] = field(default_factory=dict)
    people: int = 1
    recordings: dict[str, list[Path]] = field(default_factory=dict)
    # per condition, table_row's halves and mean of each centred trial's overshoot_ms
    overshoot: dict[str, dict[str, float]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return None if math.isnan(x) else round(x, 1)

        return {
            "conditions": {c: {k: r(v) for k, v in self.table[c].items()}
                           for c in ("guided", "unguided")},
            "faster_pct": {k: r(v) for k, v in self.table["faster_pct"].items()},
            "p_value": None if math.isnan(self.test.p_value) else self.test.p_value,
            "test": self.test.name,
            "trials": sum(len(t) for t in self.trials.values()),
            "people": self.people,
            "timeouts": self.timeouts,
            "overshoot_ms": {c: {k: r(v) for k, v in row.items()}
                             for c, row in self.overshoot.items()},
            "per_place": {c: {str(p + 1): {"n": s.n, "mean_ms": r(s.mean), "std_ms": r(s.std),
                                           "ci95_ms": [r(s.ci95[0]), r(s.ci95[1])]}
                              for p, s in places.items()}
                          for c, places in self.per_place.items()},
            "paper": {"conditions": PAPER, "faster_pct": PAPER_FASTER_PCT},
            "out": str(self.out),
        }


def run_study(rig: Rig, out: Path, *, operator: str = "sim", trials: int = 20, places: int = 5,
              seed: int = 0, people: int = 5, say: Callable[[str], None] | None = None,
              status: Callable[[Any], None] | None = None,
              guidance_law: LawMaker | None = None) -> StudyResult:
    """``people``: simulated people per condition (seeds seed, seed+1, …), whose trials are
    pooled: one simulated person's 10-trial means vary by ~5%, the model's expected times do
    not. A study with a real person has one. ``guidance_law``: the guided condition's law,
    if not the rig's divided force (:mod:`hgtool.guidance.law`)."""
    if operator not in ("sim", "human", "browser"):
        raise BadInput(f"--operator: expected sim, human or browser, got {operator!r}")
    people = people if operator == "sim" else 1
    out.mkdir(parents=True, exist_ok=True)
    names = [f"{c}{'' if people == 1 else f'-{p + 1}'}.mcap" for c, _ in CONDITIONS
             for p in range(people)]
    clash = [name for name in (*OUTPUTS, *names)
             if (out / name).exists() or (out / name).is_symlink()]
    if clash:
        raise BadInput(f"{out}: already holds {', '.join(clash)}; choose another --out "
                       "(nothing was overwritten)")
    command = shlex.join(["hgtool", *sys.argv[1:]])
    results: dict[str, list[Trial]] = {}
    timeouts: dict[str, int] = {}
    recordings: dict[str, list[Path]] = {}
    for name, guidance in CONDITIONS:
        if say is not None and operator != "sim":
            say(f"condition: {name} ({trials} trials)")
        paths = [out / (f"{name}.mcap" if people == 1 else f"{name}-{p + 1}.mcap")
                 for p in range(people)]
        if operator == "sim":  # the simulated people side by side, on every core
            def progress(k: int, name: str = name) -> None:
                if status is not None:
                    status(f"{name}: {k} of {people} simulated people done")

            runs = run_people(rig, guidance, [seed + p for p in range(people)], trials=trials,  # type: ignore[arg-type]
                              places=places, outs=paths, command=command, done=progress,
                              guidance_law=guidance_law)
        else:
            # a person: at the rig file's devices, or at the live view's page on the
            # simulated rig (browser)
            browser = operator == "browser"
            opts = RecordOptions(out=paths[0], trials=trials, places=places, guidance=guidance,  # type: ignore[arg-type]
                                 seed=seed, sim=browser, joystick="browser" if browser else None,
                                 say=say, command=command, guidance_law=guidance_law)
            runs = [Session(rig, opts, status=status).run()]
        results[name], timeouts[name], recordings[name] = [], 0, paths
        for result in runs:
            if result.fault:
                raise RunFault(f"{name} condition: {result.fault}")
            results[name] += [Trial.of(t) for t in result.trials]
            timeouts[name] += sum(1 for t in result.trials if not t.centered)

    def pooled(ts: list[Trial], of: Callable[[Trial], float] = lambda t: t.time_ms) -> list[float]:
        """In trial order: every person's first half, then every person's second half."""
        return [of(t) for t in ts if t.index < trials // 2] + \
            [of(t) for t in ts if t.index >= trials // 2]

    g, u = pooled(results["guided"]), pooled(results["unguided"])
    per_place = {name: {p: spread([t.time_ms for t in ts if t.place == p])
                        for p in sorted({t.place for t in ts})}
                 for name, ts in results.items()}
    overshoot = {name: table_row(pooled(ts, lambda t: t.overshoot_ms))
                 for name, ts in results.items()}
    study = StudyResult(out, results, table_one(g, u), per_place, compare(g, u), timeouts, people,
                        recordings, overshoot)
    write_outputs(study)
    return study


def write_outputs(study: StudyResult) -> None:
    out = study.out
    files.write_new(out / "table1.md", table_markdown(study))
    with io.StringIO(newline="") as f:
        w = csv.writer(f)
        w.writerow(["condition", "person", "trial", "place", "guidance", "centered", "time_ms",
                    "reach_ms"])
        for name, ts in study.trials.items():
            per = len(ts) // study.people
            for i, t in enumerate(ts):
                w.writerow([name, i // per + 1, t.index + 1, t.place + 1, "on" if t.guided else "off",
                            not math.isnan(t.time_ms),
                            *("" if math.isnan(x) else f"{x:.1f}" for x in (t.time_ms, t.reach_ms))])
        files.write_new(out / "trials.csv", f.getvalue())
    files.write_new(out / "summary.json", json.dumps(study.to_json(), indent=2) + "\n")
    # the figures show one person's trials, like the paper's typical graphs
    groups = [(f"{name} ({'with' if name == 'guided' else 'without'} force guidance)",
               trial_series(read_recording(study.recordings[name][0])))
              for name, _ in CONDITIONS]
    figures.figure7(groups, out / "figure7.png")
    figures.figure8(groups, out / "figure8.png")


def _ms(x: float) -> str:
    return "—" if math.isnan(x) else f"{x:.0f} ms"


def _pct(x: float) -> str:
    return "—" if math.isnan(x) else f"{x:.0f}% faster" if x >= 0 else f"{-x:.0f}% slower"


def overshoot_line(study: StudyResult) -> str:
    """How much of each condition's time came after the object first reached '□'."""
    o = study.overshoot

    def pair(c: str) -> str:
        return f"{_ms(o[c]['first10_ms']).removesuffix(' ms')} / {_ms(o[c]['last10_ms'])}"

    return (f"Overshoot (of each time, the part after the object first reached '□'), first / "
            f"second half: guided {pair('guided')}, unguided {pair('unguided')}")


def table_markdown(study: StudyResult) -> str:
    t = study.table
    n = sum(len(v) for v in study.trials.values()) // 2 // study.people
    half = n // 2
    labels = ("First 10 trials", "Last 10 trials", "Total average") if n == 20 else \
        (f"First {half} trials", f"Last {n - half} trials", "Total average")
    keys = (("first10_ms", "first10"), ("last10_ms", "last10"), ("mean_ms", "total"))
    lines = ["# Average time for object centring (Table I)", "",
             "| Trials | With force guidance | Without force guidance | Effectiveness | "
             "Paper: with / without | Paper |", "|---|---|---|---|---|---|"]
    for label, (k, f) in zip(labels, keys, strict=True):
        lines.append(f"| {label} | {_ms(t['guided'][k])} | {_ms(t['unguided'][k])} | "
                     f"{_pct(t['faster_pct'][f])} | {PAPER['guided'][k]:.0f} / "
                     f"{PAPER['unguided'][k]:.0f} ms | {PAPER_FASTER_PCT[f]:.0f}% faster |")
    who = ("one person" if study.people == 1 else
           f"{study.people} simulated people per condition, their trials pooled")
    lines += ["", f"{n} trials per person; {who}.", "",
              f"{study.test.name}: t = {study.test.statistic:.2f}, p = {study.test.p_value:.3g}"
              f" (centred trials; timeouts: guided {study.timeouts.get('guided', 0)}, "
              f"unguided {study.timeouts.get('unguided', 0)}).", "", overshoot_line(study) + ".",
              "", "## Per place (mean ± std, 95% interval of the mean)", "",
              "| Place | With guidance | Without guidance |", "|---|---|---|"]
    places = sorted(set(study.per_place["guided"]) | set(study.per_place["unguided"]))
    for p in places:
        cells = []
        for c in ("guided", "unguided"):
            s = study.per_place[c].get(p)
            cells.append("—" if s is None or s.n == 0 else
                         f"{s.mean:.0f} ± {s.std:.0f} ms [{s.ci95[0]:.0f}, {s.ci95[1]:.0f}] (n={s.n})")
        lines.append(f"| {p + 1} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"
