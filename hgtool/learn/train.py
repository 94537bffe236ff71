"""Training: recordings → a model file, and the figures that say how well it learned.

Trials are split into training and held-out (validation) trials, seeded. The hierarchy is
trained level by level (level 1 first); early stopping watches the held-out trials.

The paper's figure of merit, on the held-out trials: the distance between the
end-effector at the last step of the teleoperated sequence and of the learned sequence,
in mm and in % of the distance the end-effector travelled along the teleoperated path.
The learned sequence is the model's own rollout from the trial's first angles, fed the
recorded object positions (open loop, as the paper extracted it from its network).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from hgtool.errors import BadInput
from hgtool.learn.config import Progress, TrainConfig
from hgtool.learn.dataset import (
    SUCCESS,
    Source,
    Trial,
    camera_geometry,
    load_trials,
    recorded_rig,
    settled,
    task_of,
    without_idle_start,
)
from hgtool.learn.evaluation import TrialError, Yardsticks, final_errors, joint_errors
from hgtool.learn.levels import fit_policy
from hgtool.learn.policy import Hold, Policy, save_policy
from hgtool.learn.report import Dagger, Report
from hgtool.learn.teacher import Teacher, TeacherFactory
from hgtool.learn.workers import Workers, worker_count
from hgtool.log import files
from hgtool.rig import Rig

log = logging.getLogger(__name__)

GRASP_DAGGER_ROUNDS = 3
GRASP_SETTLE_STEPS = 60  # a lifted object held 2 s more (dataset.settled)


def split_trials(trials: Sequence[Trial], val_fraction: float,
                 seed: int) -> tuple[list[Trial], list[Trial]]:
    """Seeded split by whole trials; at least one in each part when there are two or more."""
    if not 0.0 <= val_fraction < 1.0:
        raise BadInput(f"--val-fraction: expected 0 <= F < 1, got {val_fraction}")
    order = np.random.default_rng([seed, 0x7A1]).permutation(len(trials))
    n_val = round(val_fraction * len(trials))
    if val_fraction > 0 and len(trials) >= 2:
        n_val = min(max(n_val, 1), len(trials) - 1)
    val_idx = set(order[:n_val].tolist())
    return ([t for i, t in enumerate(trials) if i not in val_idx],
            [t for i, t in enumerate(trials) if i in val_idx])

def prepared(trial: Trial, cfg: TrainConfig) -> Trial:
    """A trial as the nets learn from it: from its first movement on (``cut_idle``), and
    ending the way a person ends it, holding still once centred (``settle_steps``, for
    recordings without the settling tail)."""
    steps = max(cfg.settle_steps, GRASP_SETTLE_STEPS if trial.task == "grasp" else 0)
    return settled(without_idle_start(trial) if cfg.cut_idle else trial, steps)


def learn(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
          progress: Progress = Progress(), teacher: Teacher | None = None,
          workers: Workers | None = None) -> Learned:
    """The training pipeline on split trials: :func:`prepared` trials, labelled by the
    ``teacher`` if there is one (then the nets learn single steps: a rollout of recorded
    angles is not what the teacher answers), then :func:`fit_policy`, DAgger's rounds
    (the iterate that succeeded most at the training places kept: :class:`Dagger`), and
    the hold net (on the ``workers``, beside the levels, when it need not wait for
    DAgger's rounds)."""
    workers = workers or Workers()
    tr, va = [prepared(t, cfg) for t in train], [prepared(t, cfg) for t in val]
    if teacher is not None:
        rng = np.random.default_rng([cfg.seed, 0xA11])
        near = teacher.nearby(tr, cfg.nearby, math.radians(cfg.nearby_deg), rng)
        tr, va = teacher.label_all(tr) + near, teacher.label_all(va)
        cfg = replace(cfg, rollout_epochs=0)
    task = task_of(tr)[0]
    if task == "grasp":  # its pose inputs are the recorded ones: no rollouts
        cfg = replace(cfg, rollout_epochs=0)
    rounds = cfg.dagger_rounds if cfg.dagger_rounds is not None else \
        (GRASP_DAGGER_ROUNDS if task == "grasp" else 0)
    rounds = rounds if teacher is not None else 0
    holds = cfg.hold and task == "center"  # letting go once centred (a pick never does)
    hold = workers.submit(fit_hold_on, hold_data(tr, va, cfg, teacher), cfg) \
        if holds and rounds == 0 else None
    policy, epochs = fit_policy(tr, va, cfg, progress, workers)
    iterates: list[tuple[Policy, list[int], float]] = []
    for r in range(rounds):
        # DAgger: the policy drives, the teacher labels the states it went to
        seen = drive(teacher, policy, train, cfg.seed + r, workers)  # type: ignore[arg-type]
        iterates.append((policy, epochs, success_rate(seen)))
        tr = tr + seen
        policy, epochs = fit_policy(tr, va, cfg, progress, workers)
    dagger = Dagger()
    if iterates and not any(math.isnan(s) for *_, s in iterates):
        # the last policy judged alike (its own drive, not learnt from), then the best
        # iterate, as DAgger's guarantee is for the best of its policies, not the last
        seen = drive(teacher, policy, train, cfg.seed + rounds, workers)  # type: ignore[arg-type]
        iterates.append((policy, epochs, success_rate(seen)))
        rates = [s for *_, s in iterates]
        chosen = max(range(len(rates)), key=lambda i: (rates[i], i))  # a tie: the later
        policy, epochs, _ = iterates[chosen]
        dagger = Dagger(rates, chosen)
    if holds:
        policy.hold = hold.result() if hold is not None else \
            fit_hold_on(hold_data(tr, va, cfg, teacher), cfg)
    return Learned(policy, epochs, dagger)


def taught_by(teacher: Teacher | None) -> str:
    """What a model's header says taught it: the person (a teacher asked), or the
    recorded commands."""
    return "person" if teacher is not None else "commands"


# DAgger's drives at the training places go in this many sessions, each a share of the
# places and seeded alike, side by side on the workers (a drive is a third of a pick's
# training): what they give does not depend on how they ran
DRIVE_RUNS = 2


def visit(teacher: Teacher, policy: Policy, trials: Sequence[Trial], seed: int,
          part: tuple[int, int]) -> list[Trial]:
    """One session of a DAgger drive (a job for :class:`Workers`)."""
    return teacher.visited(policy, trials, seed, part)


def drive(teacher: Teacher, policy: Policy, trials: Sequence[Trial], seed: int,
          workers: Workers) -> list[Trial]:
    """The states ``policy`` goes to at the places of ``trials``, labelled by the teacher:
    :data:`DRIVE_RUNS` sessions, their trials in order."""
    runs = [workers.submit(visit, teacher, policy, list(trials), seed, (k, DRIVE_RUNS))
            for k in range(DRIVE_RUNS)]
    return [t for run in runs for t in run.result()]


class Learned(NamedTuple):
    policy: Policy
    epochs: list[int]
    dagger: Dagger


def success_rate(trials: Sequence[Trial]) -> float:
    """The share of ``trials`` that ended in a success (:data:`SUCCESS`); NaN for none."""
    return float(np.mean([t.outcome in SUCCESS for t in trials])) if trials else math.nan


def hold_samples(trials: Sequence[Trial]) -> tuple[np.ndarray, np.ndarray]:
    """The hold net's samples: P_O^C(t) and whether the arm is driven at step t."""
    x = np.vstack([t.obj[:-1] for t in trials])
    return x, np.concatenate([t.moves for t in trials]).astype(float)


# the hold net's samples: inputs and moves of the training, then of the held-out steps
HoldData = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def hold_data(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
              teacher: Teacher | None = None) -> HoldData:
    """The hold net's samples, from the trials' steps; with a teacher, also from what the
    person says of views all over the image (whether they would push, seeing the object
    there), so that it knows places the demonstrations never passed."""
    x_tr, m_tr = hold_samples(train)
    x_va, m_va = hold_samples(val or train)
    if teacher is not None:
        x_more, m_more = teacher.views(cfg.hold_views, np.random.default_rng([cfg.seed, 0x401D]))
        x_tr, m_tr = np.vstack([x_tr, x_more]), np.concatenate([m_tr, m_more])
    return x_tr, m_tr, x_va, m_va


def fit_hold_on(data: HoldData, cfg: TrainConfig) -> Hold:
    """The hold net fitted on :func:`hold_data` (a job for :class:`Workers`)."""
    from hgtool.learn.model import fit_hold  # torch, where the fit runs (see learn.levels)

    fit = fit_hold(*data, cfg.hidden, cfg.epochs, cfg.seed + 100,
                   max_samples=cfg.samples("center"))
    return Hold(*fit.weights(), fit.x_mean, fit.x_std)


def choose_teacher(cfg: TrainConfig, rig: Rig | None, trials: Sequence[Trial],
                   ask: TeacherFactory | None = None) -> Teacher | None:
    """The teacher ``ask`` makes (the simulated person), where it can be asked
    (``teacher`` person, or auto on a recording whose person was simulated, when ``ask``
    is given); else None: the recorded commands."""
    simulated = rig is not None and rig.joystick.device == "sim" and \
        all(t.object_place is not None for t in trials)
    if cfg.teacher == "commands" or (cfg.teacher == "auto" and not (simulated and ask)):
        return None
    if rig is None or not simulated:
        raise BadInput("--teacher person: the recordings' person was not simulated "
                       "(only a simulated person can be asked; use --teacher commands)")
    if ask is None:
        raise BadInput("--teacher person: no simulated person to ask was given")
    return ask(rig, task_of(trials)[0])


def train_model(paths: Sequence[Path | str], cfg: TrainConfig, out: Path | None,
                progress: Progress = Progress(), ask: TeacherFactory | None = None,
                workers: Workers | None = None) -> Report:
    """Load, split, train, evaluate, and (with ``out``) save the model. ``ask``: makes the
    teacher for a simulated recording (see :func:`choose_teacher`); ``workers``: the
    processes to fit on (None: as many as ``cfg.workers`` asks for, started now)."""
    if out is not None:  # before the work, not after it
        files.check_new(out)
    # workers of its own start first: ready while the files are read
    with Workers(worker_count(cfg.workers, paths)) if workers is None else \
            contextlib.nullcontext(workers) as pool:
        trials, sources = load_trials(paths, cfg.include_failed)
        return train_on(trials, sources, cfg, out, progress, ask, pool)


@dataclass
class Taught:
    """A trained policy, who taught it (None: the recorded commands), and how long it took."""

    policy: Policy
    epochs: list[int]
    teacher: Teacher | None
    seconds: float
    dagger: Dagger = field(default_factory=Dagger)

    def shown(self, trials: Sequence[Trial], cfg: TrainConfig) -> list[Trial]:
        """Trials as the figures read them: from their first movement (``cut_idle``: the
        end and the path are the same; a model is not asked when a person would start),
        labelled as they were taught."""
        out = [without_idle_start(t) for t in trials] if cfg.cut_idle else list(trials)
        return self.teacher.label_all(out) if self.teacher is not None else out

    def held_out(self, trials: Sequence[Trial], cfg: TrainConfig,
                 workers: Workers | None = None) -> tuple[list[TrialError], str]:
        """The paper's end error of held-out ``trials``, and how it was measured: a policy
        taught by the person answers the view, so it is judged driving the simulated rig
        (closed loop: in :data:`HELD_OUT_RUNS` dry runs, side by side on the ``workers``);
        one taught the commands, by its rollout fed the recorded object positions (open
        loop, the paper's)."""
        if self.teacher is not None and self.policy.task == "center":
            workers = workers or Workers()
            size = max(1, -(-len(trials) // HELD_OUT_RUNS))  # none held out: no runs
            runs = [workers.submit(closed_loop_run, self.teacher, self.policy,
                                   list(trials[i:i + size]), cfg.seed)
                    for i in range(0, len(trials), size)]
            return [e for run in runs for e in run.result()], "closed loop"
        return final_errors(self.policy, self.shown(trials, cfg)), "open loop"


# the held-out trials are driven in this many dry runs (each a session of its own, seeded
# alike), whether side by side or one after the other: the figures do not depend on that
HELD_OUT_RUNS = 2


def closed_loop_run(teacher: Teacher, policy: Policy, trials: Sequence[Trial],
                    seed: int) -> list[TrialError]:
    """One dry run of held-out trials (a job for :class:`Workers`)."""
    return teacher.closed_loop_errors(policy, trials, seed)


def teach(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig, rig: Rig | None,
          progress: Progress = Progress(), ask: TeacherFactory | None = None,
          workers: Workers | None = None) -> Taught:
    """Choose the teacher for these trials and the rig they were recorded on, and learn."""
    teacher = choose_teacher(cfg, rig, [*train, *val], ask)
    t0 = time.perf_counter()
    policy, epochs, dagger = learn(train, val, cfg, progress, teacher, workers)
    # who taught it decides what its replay tells its history (PolicyController's plane)
    policy.header["teacher"] = taught_by(teacher)
    return Taught(policy, epochs, teacher, time.perf_counter() - t0, dagger)


def train_on(trials: Sequence[Trial], sources: Sequence[Source], cfg: TrainConfig,
             out: Path | None, progress: Progress = Progress(),
             ask: TeacherFactory | None = None, workers: Workers | None = None) -> Report:
    train, val = split_trials(trials, cfg.val_fraction, cfg.seed)
    if not val:  # the report's held-out columns would be blank, and say nothing of why
        log.warning("no held-out trial (%s): nothing measures how the model does on trials it "
                    "did not learn from", "--val-fraction 0" if cfg.val_fraction == 0 else
                    f"{len(trials)} trial: record more")
    rig = recorded_rig(trials, sources)
    taught = teach(train, val, cfg, rig, progress, ask, workers)
    policy, teacher = taught.policy, taught.teacher
    final, mode = taught.held_out(val, cfg, workers)
    report = Report(cfg.arch, cfg.history, len(train), len(val),
                    joint_errors(policy, taught.shown(train, cfg), taught.shown(val, cfg)), final,
                    taught.seconds, str(out) if out else None, taught.epochs,
                    Yardsticks.of(val, trials), mode, taught_by(teacher),
                    taught.dagger)
    if out is not None:
        policy.header = {
            "hidden": cfg.hidden, "teacher_forcing": cfg.teacher_forcing, "seed": cfg.seed,
            "cut_idle": cfg.cut_idle, "settle_steps": cfg.settle_steps,
            "recordings": [{"path": s.path, "sha256": s.sha256, "trials": s.trials,
                            "complete": s.complete} for s in sources],
            "trials": {"train": len(train), "val": len(val)},
            # which trials were held out, and where the training objects lay (replay needs both)
            "val_trials": [[t.source, t.index] for t in val],
            "train_places": sorted({(round(t.object_place[0], 4), round(t.object_place[1], 4))
                                    for t in train if t.object_place is not None}),
            "camera": camera_geometry(rig),
            "teacher": taught_by(teacher),
            # no timings: the same data and seed give the same file, byte for byte
            "metrics": {k: v for k, v in report.to_json().items() if k not in ("model", "train_seconds")},
            "inputs": "level n: [P_O^C(t) (px from the image centre, u right, v down), "
                      "theta_1..theta_{n-1}(t+1), theta_n(t), ..., theta_n(t-H)] (rad)",
        }
        save_policy(out, policy)
    return report
