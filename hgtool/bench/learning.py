"""How well, and how fast, the learning works: k-fold comparison of the variants beside the
hand-written baseline, the paper's own test, the guidance's effect on what is learnt, and
the time one inference step takes.

The variants, all through ``train``'s pipeline: the hierarchy as ``train`` makes it (taught
by the simulated person where there is one), without history, one flat net, the hierarchy
taught the recorded commands, and the paper-faithful one (the recorded commands, each
level fed the trained lower levels' outputs). Each fold's trials are held out in turn; the
rest train. Each variant's end error on the held-out trials is the paper's figure; on a
simulated rig the fold-0 model of each also drives the arm at new places, judged by truth,
beside the visual servo and the simulated person at the same places.

The paper's own test (section III): the hierarchy learns *one* teleoperated sequence from
its recorded commands and is replayed on that sequence (open loop). It asks less than
the held-out figure, but it is what the paper's 4.4 % measures.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hgtool.errors import RunFault
from hgtool.learn.config import TrainConfig
from hgtool.learn.dataset import Source, Trial, load_trials, recorded_rig
from hgtool.learn.evaluation import TrialError, Yardsticks
from hgtool.learn.policy import Policy
from hgtool.learn.train import split_trials, teach
from hgtool.rig import PlaceCfg, Rig
from hgtool.sim.teacher import simulated_person

PAPER_FINAL_ERROR_PCT = 4.4
PLACES_SECONDS = 5.0


@dataclass(frozen=True)
class Variant:
    name: str
    cfg: TrainConfig


def variants(base: TrainConfig) -> list[Variant]:
    return [
        Variant("hierarchical", replace(base, arch="hierarchical")),
        Variant("hierarchical, no history", replace(base, arch="hierarchical", history=0)),
        Variant("flat", replace(base, arch="flat")),
        Variant("hierarchical, commands", replace(base, teacher="commands")),
        Variant("paper-faithful", replace(base, teacher="commands", teacher_forcing=False)),
    ]


@dataclass
class VariantResult:
    name: str
    final_pct: list[float]
    final_mm: list[float]
    train_seconds: list[float]
    step_ms: dict[str, float]
    final_mode: str = ""
    places: Any = None  # replay.Outcomes of the fold-0 model at new places, where simulated

    def run(self, train: Sequence[Trial], val: Sequence[Trial], test: Sequence[Trial],
            cfg: TrainConfig, rig: Rig | None) -> Policy:
        """One training run: its time, its end errors on ``test``, and (the first time) the
        time of one inference step."""
        taught = teach(train, val, cfg, rig, ask=simulated_person)
        self.train_seconds.append(taught.seconds)
        errors, self.final_mode = taught.held_out(test, cfg)
        for e in errors:
            self.final_pct.append(e.final_pct)
            self.final_mm.append(e.final_mm)
        if not self.step_ms:
            self.step_ms = step_time_ms(taught.policy)
        return taught.policy

    def to_json(self) -> dict[str, Any]:
        out = {"name": self.name, "final_error_pct": _stats(self.final_pct),
               "final_error_mm": _stats(self.final_mm), "final_error_mode": self.final_mode,
               "train_seconds": float(np.mean(self.train_seconds)), "step_ms": self.step_ms,
               "trials": len(self.final_pct)}
        if self.places is not None:
            out["places"] = self.places.to_json()
        return out


def _stats(v: Sequence[float]) -> dict[str, float | None]:
    if not v:
        return {"median": None, "p90": None}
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
    """The paper's test on ``n`` trials spread over the recording: each alone is learned
    from its recorded commands, then replayed (open loop) on itself."""
    res = VariantResult(ONE_SEQUENCE, [], [], [], {})
    cfg = replace(base, teacher="commands")
    picks = sorted(set(np.linspace(0, len(trials) - 1, n).round().astype(int).tolist()))
    for f, i in enumerate(picks):
        on_fold(ONE_SEQUENCE, f)
        res.run([trials[i]], [], [trials[i]], cfg, None)
    return res


def trial_places(trials: Sequence[Trial]) -> list[tuple[float, float]]:
    """Where the trials' objects lay (x, y), each place once."""
    return sorted({(t.object_place[0], t.object_place[1]) for t in trials if t.object_place})


@dataclass
class Comparison:
    results: list[VariantResult]
    baseline: Any = None  # replay.Outcomes of the visual servo at the same new places
    operator: Any = None  # and of the simulated person there
    new_places: list[PlaceCfg] = field(default_factory=list)


def judge_at_places(rig: Rig, policy: Policy | None, spots: list[PlaceCfg], seed: int,
                    who: str) -> Any:
    """The model (``who`` "model"), the visual servo or the person at ``spots``, 5 s each."""
    from hgtool.replay import judged_at, policy_controller, visual_servo

    steps = round(PLACES_SECONDS * rig.camera.fps)
    drive = {"model": lambda: policy_controller(policy, rig) if policy else None,
             "baseline": lambda: visual_servo(rig), "person": lambda: None}[who]()
    return judged_at(rig, spots, steps, seed, drive, f"hgtool bench learning: {who}")


def compare(trials: Sequence[Trial], sources: Sequence[Source], base: TrainConfig, k: int,
            sequences: int = 0, new_places: int = 20,
            on_fold: Callable[[str, int], None] = lambda name, fold: None) -> Comparison:
    """The k-fold comparison of the variants, then (``sequences`` > 0) the paper's test;
    on a simulated rig, each variant's fold-0 model, the visual servo and the person at
    ``new_places`` new places (0: none)."""
    from hgtool.replay import draw_new_places

    rig = recorded_rig(trials, sources)
    simulated = rig is not None and all(t.object_place is not None for t in trials)
    out = Comparison([])
    splits = folds(trials, k, base.seed)
    if simulated and new_places > 0:
        assert rig is not None
        out.new_places = draw_new_places(rig, trial_places(trials), new_places, base.seed)
    for variant in variants(base):
        res = VariantResult(variant.name, [], [], [], {})
        for f, held in enumerate(splits):
            on_fold(variant.name, f)
            held_set = set(held)
            rest = [t for i, t in enumerate(trials) if i not in held_set]
            test = [trials[i] for i in held]
            policy = res.run(*split_trials(rest, base.val_fraction, base.seed + f), test,
                             variant.cfg, rig)
            if f == 0 and out.new_places:
                assert rig is not None
                on_fold(f"{variant.name}: new places", f)
                res.places = judge_at_places(rig, policy, out.new_places, base.seed, "model")
        out.results.append(res)
    if sequences > 0:
        out.results.append(one_sequence(trials, base, sequences, on_fold))
    if out.new_places:
        assert rig is not None
        on_fold("the visual servo and the person at the new places", 0)
        out.baseline = judge_at_places(rig, None, out.new_places, base.seed, "baseline")
        out.operator = judge_at_places(rig, None, out.new_places, base.seed, "person")
    return out


@dataclass(frozen=True)
class EffectRow:
    """Demonstrations of one condition, learnt one way, and how the model does."""

    guidance: str  # "guided" or "unguided": the demonstrations
    teacher: str  # "person" or "commands"
    places: Any  # replay.Outcomes at the new places
    final_pct: float | None  # median held-out end error
    final_mode: str
    train_seconds: float

    def to_json(self) -> dict[str, Any]:
        return {"demonstrations": self.guidance, "teacher": self.teacher,
                **self.places.to_json(), "final_error_pct": self.final_pct,
                "final_error_mode": self.final_mode, "train_seconds": round(self.train_seconds, 2)}


def guidance_effect(rig: Rig, base: TrainConfig, *, trials: int, places: int, seed: int,
                    new_places: int = 20,
                    on_step: Callable[[str], None] = lambda what: None) -> tuple[list[EffectRow], Any]:
    """The paper's thesis, measured: the same simulated people record the same places with
    and without guidance; each set is learnt by ``train``'s pipeline (with the idle start
    before the first movement cut the same way), taught by the person and taught the
    recorded commands; each model then drives at the same new places. Returns the rows and
    the visual servo's figures at those places."""
    from hgtool.replay import draw_new_places
    from hgtool.session import RecordOptions, Session

    rows: list[EffectRow] = []
    baseline = None
    with tempfile.TemporaryDirectory() as tmp:
        recorded: dict[str, list[Trial]] = {}
        for guidance in ("on", "off"):
            on_step(f"recording {trials} {'guided' if guidance == 'on' else 'unguided'} trials")
            path = Path(tmp) / f"{guidance}.mcap"
            result = Session(rig, RecordOptions(out=path, trials=trials, places=places, seed=seed,
                                                guidance=guidance,
                                                command="hgtool bench learning --guidance-effect")).run()
            if result.fault:
                raise RunFault(result.fault)
            recorded[guidance] = load_trials([path])[0]
        spots = draw_new_places(rig, trial_places(recorded["on"]), new_places, seed)
        for guidance, demos in recorded.items():
            train, val = split_trials(demos, base.val_fraction, base.seed)
            for teacher in ("person", "commands"):
                on_step(f"{'guided' if guidance == 'on' else 'unguided'} demonstrations, "
                        f"taught by the {teacher}")
                cfg = replace(base, teacher=teacher)  # type: ignore[arg-type]
                taught = teach(train, val, cfg, rig, ask=simulated_person)
                errors, mode = taught.held_out(val, cfg)
                final = float(np.median([e.final_pct for e in errors])) if errors else None
                rows.append(EffectRow("guided" if guidance == "on" else "unguided", teacher,
                                      judge_at_places(rig, taught.policy, spots, seed, "model"),
                                      final, mode, taught.seconds))
        on_step("the visual servo at the new places")
        baseline = judge_at_places(rig, None, spots, seed, "baseline")
    return rows, baseline
