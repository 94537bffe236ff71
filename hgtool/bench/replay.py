"""How well the learned task carries to places never shown: the whole pipeline, repeated.

For each recording seed S: ``record --sim --trials N --places K --seed S``, ``train``
(default configuration), then for each replay seed R: ``replay --dry-run --places P
--seed R`` (P new places, uniform draws away from the training ones, 5 s each) against the
simulated person and the hand-written visual servo at the same places, and ``replay
--dry-run --held-out``. One run per
(S, R): what varies between runs is the people's noise, the places and the weights.

``task="grasp"``: the same with grasp recordings and picks at the new places (20 s each,
success = lifted by the simulation's truth; the baseline the grasp servo); there is no
held-out dry run of a pick.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hgtool.errors import RunFault
from hgtool.learn.config import TrainConfig
from hgtool.learn.dataset import load_trials
from hgtool.learn.policy import load_policy
from hgtool.learn.train import train_on
from hgtool.learn.workers import Workers, worker_count
from hgtool.replay import dry_run
from hgtool.replay_grasp import grasp_dry_run
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session
from hgtool.sim.teacher import simulated_person


@dataclass(frozen=True)
class PipelineRun:
    record_seed: int
    replay_seed: int
    # centring: held in '□' over the last 0.5 s of 5 s; a pick: lifted within 20 s (both by
    # the simulation's truth); the times below are to centre, or to lift
    success_rate: float
    reached_rate: float
    model_ms: float | None  # median time to centre of the replays that reached '□'
    operator_ms: float | None  # the simulated person's, at the same places
    operator_success_rate: float
    baseline_success_rate: float  # the hand-written visual servo at the same places
    baseline_ms: float | None
    held_out_final_pct: float | None  # dry runs of the held-out trials (closed loop)
    train_final_pct: float | None  # train's figure (open loop, held-out trials)
    repeat_final_pct: float | None  # the same figure for the person's own repeats
    train_seconds: float
    task: str = "center"

    @property
    def time_ratio(self) -> float | None:
        if self.model_ms is None or not self.operator_ms:
            return None
        return self.model_ms / self.operator_ms

    def to_json(self) -> dict[str, object]:
        return {**asdict(self), "time_ratio": self.time_ratio}


def run_pipeline(rig: Rig, record_seeds: Sequence[int], replay_seeds: Sequence[int], *,
                 trials: int = 100, places: int = 20, new_places: int = 20,
                 cfg: TrainConfig | None = None, task: str = "center",
                 on_step: Callable[[str], None] = lambda what: None) -> list[PipelineRun]:
    cfg = cfg or TrainConfig(workers="auto")
    grasp = task == "grasp"
    runs: list[PipelineRun] = []
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        workers: Workers | None = None  # started after the first recording, kept for all
        for s in record_seeds:
            rec = Path(tmp) / f"record-{s}.mcap"
            on_step(f"seed {s}: recording {trials} trials over {places} places")
            result = Session(rig, RecordOptions(out=rec, trials=trials, places=places, seed=s,
                                                command="bench replay", task=task)).run()
            if result.fault:
                raise RunFault(result.fault)
            on_step(f"seed {s}: training")
            model = Path(tmp) / f"model-{s}.safetensors"
            if workers is None:
                workers = stack.enter_context(Workers(worker_count(cfg.workers, [rec])))
            loaded, sources = load_trials([rec])
            report = train_on(loaded, sources, cfg, model, ask=simulated_person, workers=workers)
            policy = load_policy(model)
            held: dict[str, Any] = {}
            if not grasp:
                on_step(f"seed {s}: replaying the held-out trials")
                held = dry_run(policy, rig, Path(tmp) / f"held-{s}.mcap", recording=rec,
                               held_out=True).to_json()
            figures = report.to_json()
            train_pct = figures["final_error_pct"]["median"]
            repeat_pct = figures["repeat_error_pct"]["median"]
            for r in replay_seeds:
                on_step(f"seed {s}: {new_places} new places, replay seed {r}")
                out = Path(tmp) / f"places-{s}-{r}.mcap"
                res = grasp_dry_run(policy, rig, out, places=new_places, seed=r).to_json() \
                    if grasp else dry_run(policy, rig, out, places=new_places, seed=r).to_json()
                when = "time_to_lift_ms" if grasp else "time_to_center_ms"
                runs.append(PipelineRun(
                    s, r, float(res["success_rate"]),
                    float(res["success_rate"] if grasp else res["reached_rate"]),
                    res[when]["median"], res[f"operator_{when}"]["median"],
                    float(res["operator_success_rate"]), float(res["baseline"]["success_rate"]),
                    res["baseline"][when]["median"],
                    held.get("final_error_pct"), train_pct, repeat_pct, report.train_seconds,
                    task))
    return runs


def summary(runs: Sequence[PipelineRun]) -> dict[str, float | None]:
    """Medians over the runs, and the worst run's success."""
    def median(values: list[float | None]) -> float | None:
        ok = [v for v in values if v is not None and not math.isnan(v)]
        return float(np.median(ok)) if ok else None

    return {"success_rate_median": median([r.success_rate for r in runs]),
            "success_rate_min": min(r.success_rate for r in runs) if runs else None,
            "baseline_success_rate_median": median([r.baseline_success_rate for r in runs]),
            "operator_success_rate_median": median([r.operator_success_rate for r in runs]),
            "time_ratio_median": median([r.time_ratio for r in runs]),
            "held_out_final_pct_median": median([r.held_out_final_pct for r in runs])}
