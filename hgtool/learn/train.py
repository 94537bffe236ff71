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

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from hgtool.errors import BadInput
from hgtool.learn.dataset import (
    Source,
    Trial,
    camera_geometry,
    load_trials,
    recorded_rig,
    settled,
    task_of,
    without_idle_start,
)
from hgtool.learn.evaluation import (
    TrialError,
    Yardsticks,
    final_errors,
    joint_errors,
)
from hgtool.learn.jaws import fit_jaws, jaws_of
from hgtool.learn.model import Sequences, fit_hold, fit_net, fit_rollout, net_weights
from hgtool.learn.patterns import flat_inputs, level_samples, seen_inputs
from hgtool.learn.policy import Hold, Net, Policy, one_step_level, save_policy
from hgtool.learn.teacher import Teacher, TeacherFactory
from hgtool.log import files
from hgtool.rig import Rig

Arch = Literal["hierarchical", "flat"]
GRASP_DAGGER_ROUNDS = 3
GRASP_SETTLE_STEPS = 60  # a lifted object held 2 s more (dataset.settled)


@dataclass(frozen=True)
class TrainConfig:
    arch: Arch = "hierarchical"
    history: int = 3
    hidden: int = 32
    epochs: int = 300
    rollout_epochs: int = 150
    val_fraction: float = 0.2
    seed: int = 0
    teacher_forcing: bool = True  # level n learns from the recorded lower angles
    include_failed: bool = False
    settle_steps: int = 0  # steps of holding still appended to centred trials (learning only)
    cut_idle: bool = True  # learn from the first movement on (see dataset.without_idle_start)
    # what the nets learn at each state: the simulated person's answer (learn.teacher), or
    # the recorded command (the paper's way); auto: the person where the rig was simulated
    teacher: Literal["auto", "person", "commands"] = "auto"
    hold: bool = True  # also learn when the person lets go of the stick (policy.Hold)
    hold_views: int = 2000  # with the person as teacher: views all over the image they judge
    nearby: int = 4  # with the person as teacher: copies of each trial a little off its poses
    nearby_deg: float = 3.0  # how far off (std of the base yaw, and as much of the reach)
    # with the person as teacher: rounds of DAgger (the policy drives at the training
    # places, the person labels where it went, the nets learn again); None: the task's
    # default (GRASP_DAGGER_ROUNDS for a pick; none for centring, where they did not help)
    dagger_rounds: int | None = None


@dataclass(frozen=True)
class Progress:
    """Callbacks for a progress display: a level starts (level, epochs), an epoch ends."""

    level_start: Callable[[str, int], None] = lambda name, epochs: None
    epoch: Callable[[int], None] = lambda epoch: None
    level_end: Callable[[int, int], None] = lambda epochs_run, best: None


@dataclass
class Report:
    arch: str
    history: int
    trials_train: int
    trials_val: int
    joint_error_deg: dict[str, dict[str, float]]
    final: list[TrialError]
    train_seconds: float
    model: str | None = None
    epochs: list[int] = field(default_factory=list)
    yardsticks: Yardsticks = field(default_factory=Yardsticks)
    # how ``final`` was measured: the model's own rollout fed the recorded object
    # positions (open loop, as the paper extracted its sequence), or the model driving the
    # simulated rig from each trial's start through the camera (closed loop)
    final_mode: str = "open loop"
    teacher: str = "commands"

    def summary(self, values: Sequence[float]) -> dict[str, float | None]:
        if not values:
            return {"median": None, "max": None, "p90": None}
        return {"median": float(np.median(values)), "max": float(np.max(values)),
                "p90": float(np.percentile(values, 90))}

    def to_json(self) -> dict[str, Any]:
        mm = self.summary([e.final_mm for e in self.final])
        pct = self.summary([e.final_pct for e in self.final])
        y = self.yardsticks

        def median(errs: list[TrialError], of_mm: bool = False) -> dict[str, float | None]:
            return {"median": self.summary([e.final_mm if of_mm else e.final_pct
                                            for e in errs])["median"]}

        return {
            "model": self.model, "arch": self.arch, "history": self.history,
            "trials": {"train": self.trials_train, "val": self.trials_val},
            "joint_error_deg": self.joint_error_deg,
            "final_error_mm": {"median": mm["median"], "max": mm["max"]},
            "final_error_pct": {"median": pct["median"], "max": pct["max"]},
            "final_error_mode": self.final_mode, "teacher": self.teacher,
            "repeat_error_pct": median(y.repeats),
            "repeat_mean_error_pct": median(y.repeat_mean),
            "servo_step_mm": median(y.servo_step, of_mm=True),
            "servo_step_pct": median(y.servo_step),
            "servo_rounding_pct": median(y.servo_rounding),
            "train_seconds": round(self.train_seconds, 3),
        }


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


def fit_policy(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
               progress: Progress = Progress()) -> tuple[Policy, list[int]]:
    """Train the nets: the hierarchy level by level, or the flat baseline at once.

    Each net is first fitted one step at a time, then fine-tuned on its own rollouts over
    whole trials (``rollout_epochs``). Level n learns from the recorded angles of the lower
    joints (teacher forcing): the arm's joints are coupled, and the relation level n must
    learn is the one between the recorded angles. Without teacher forcing it is fed the
    trained lower levels' outputs at each step instead, whose small errors it then learns
    to ignore, and the coupling comes out loose (a camera that tilts and misses).
    """
    if cfg.history < 0:
        raise BadInput(f"--history: expected 0 or more, got {cfg.history}")
    torch.set_num_threads(1)  # tiny nets: threads cost more than they give, and vary results
    val_set = list(val) if val else list(train)
    total = cfg.epochs + cfg.rollout_epochs
    task, names, view = task_of(train)
    tips = (train[0].arm, train[0].table_z) if task == "grasp" else None

    def fit(x_tr, d_tr, x_va, d_va, seq_tr, seq_va, seed: int):
        result = fit_net(x_tr, d_tr, x_va, d_va, cfg.hidden, cfg.epochs, seed,
                         on_epoch=progress.epoch)
        if cfg.rollout_epochs > 0:
            done = result.epochs
            result = fit_rollout(result, seq_tr(), seq_va(), cfg.history, cfg.rollout_epochs,
                                 on_epoch=lambda e: progress.epoch(done + e))
        progress.level_end(result.epochs, result.best_epoch)
        return Net(**net_weights(result.net), norm=result.norm), result.epochs

    # rollouts follow whole demonstrations; labelled states (dagger) teach single steps
    shown = [t for t in train if t.target is None] or list(train)
    val_shown = [t for t in val_set if t.target is None] or val_set
    if cfg.arch == "flat":
        def flat_seqs(trials: Sequence[Trial]) -> Callable[[], Sequences]:
            return lambda: Sequences.pad([seen_inputs(t)[:-1] for t in trials],
                                         [np.zeros((t.steps, 0)) for t in trials],
                                         [t.theta for t in trials])

        progress.level_start("flat", total)
        net, epochs = fit(np.vstack([flat_inputs(t, cfg.history) for t in train]),
                          np.vstack([t.next_theta - t.theta[:-1] for t in train]),
                          np.vstack([flat_inputs(t, cfg.history) for t in val_set]),
                          np.vstack([t.next_theta - t.theta[:-1] for t in val_set]),
                          flat_seqs(shown), flat_seqs(val_shown), cfg.seed)
        return Policy("flat", cfg.history, names, [net], view=view, fingertips=tips), [epochs]
    jaws = jaws_of(train) if task == "grasp" else None
    nets: list[Net] = []
    epochs_run: list[int] = []
    # θ_1..θ_{n−1}(t+1) of each trial as the trained lower levels output them
    lower_tr = [np.zeros((t.steps, 0)) for t in train]
    lower_va = [np.zeros((t.steps, 0)) for t in val_set]
    shown_tr = [i for i, t in enumerate(train) if t.target is None] or list(range(len(train)))
    shown_va = [i for i, t in enumerate(val_set) if t.target is None] or list(range(len(val_set)))
    tf = cfg.teacher_forcing
    for n in range(1, len(names) + 1):
        def seqs(trials: Sequence[Trial], lower: list[np.ndarray], which: list[int],
                 n: int = n) -> Callable[[], Sequences]:
            return lambda: Sequences.pad(
                [seen_inputs(trials[i])[:-1] for i in which],
                [trials[i].theta[1:, : n - 1] if tf else lower[i] for i in which],
                [trials[i].theta[:, n - 1 : n] for i in which])

        dtr = level_samples(train, n, cfg.history, None if tf else lower_tr)
        dva = level_samples(val_set, n, cfg.history, None if tf else lower_va)
        progress.level_start(f"level {n} ({names[n - 1]})", total)
        if jaws is not None and n == len(names):  # the jaws: a decision (policy.Jaws)
            net, epochs = fit_jaws(dtr, dva, jaws, cfg.hidden, cfg.epochs, cfg.seed + n)
            progress.level_end(epochs, epochs)
        else:
            net, epochs = fit(dtr.x, dtr.y - dtr.current, dva.x, dva.y - dva.current,
                              seqs(train, lower_tr, shown_tr), seqs(val_set, lower_va, shown_va),
                              cfg.seed + n)
        nets.append(net)
        epochs_run.append(epochs)
        for trials, lower in ((train, lower_tr), (val_set, lower_va)):
            for i, tr in enumerate(trials):
                lower[i] = np.hstack([lower[i], one_step_level(net, tr, lower[i], n, cfg.history)])
    return Policy("hierarchical", cfg.history, names, nets, view=view, jaws=jaws,
                  fingertips=tips), epochs_run


def prepared(trial: Trial, cfg: TrainConfig) -> Trial:
    """A trial as the nets learn from it: from its first movement on (``cut_idle``), and
    ending the way a person ends it, holding still once centred (``settle_steps``, for
    recordings without the settling tail)."""
    steps = max(cfg.settle_steps, GRASP_SETTLE_STEPS if trial.task == "grasp" else 0)
    return settled(without_idle_start(trial) if cfg.cut_idle else trial, steps)


def learn(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
          progress: Progress = Progress(), teacher: Teacher | None = None,
          ) -> tuple[Policy, list[int]]:
    """The training pipeline on split trials: :func:`prepared` trials, labelled by the
    ``teacher`` if there is one (then the nets learn single steps: a rollout of recorded
    angles is not what the teacher answers), then :func:`fit_policy` and the hold net."""
    tr, va = [prepared(t, cfg) for t in train], [prepared(t, cfg) for t in val]
    if teacher is not None:
        rng = np.random.default_rng([cfg.seed, 0xA11])
        near = [n for t in tr for n in teacher.nearby(t, cfg.nearby, math.radians(cfg.nearby_deg), rng)]
        tr, va = teacher.label_all(tr) + near, teacher.label_all(va)
        cfg = replace(cfg, rollout_epochs=0)
    if task_of(tr)[0] == "grasp":  # its pose inputs are the recorded ones: no rollouts
        cfg = replace(cfg, rollout_epochs=0)
    policy, epochs = fit_policy(tr, va, cfg, progress)
    rounds = cfg.dagger_rounds if cfg.dagger_rounds is not None else \
        (GRASP_DAGGER_ROUNDS if policy.task == "grasp" else 0)
    for r in range(rounds if teacher is not None else 0):
        # DAgger: the policy drives, the teacher labels the states it went to
        tr = tr + teacher.visited(policy, train, cfg.seed + r)  # type: ignore[union-attr]
        policy, epochs = fit_policy(tr, va, cfg, progress)
    if cfg.hold and policy.task == "center":  # letting go once centred (a pick never does)
        policy.hold = fit_hold_policy(tr, va, cfg, teacher)
    return policy, epochs


def hold_samples(trials: Sequence[Trial]) -> tuple[np.ndarray, np.ndarray]:
    """The hold net's samples: P_O^C(t) and whether the arm is driven at step t."""
    x = np.vstack([t.obj[:-1] for t in trials])
    return x, np.concatenate([t.moves for t in trials]).astype(float)


def fit_hold_policy(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
                    teacher: Teacher | None = None) -> Hold:
    """The hold net, from the trials' steps; with a teacher, also from what the person
    says of views all over the image (whether they would push, seeing the object there),
    so that it knows places the demonstrations never passed."""
    x_tr, m_tr = hold_samples(train)
    x_va, m_va = hold_samples(val or train)
    if teacher is not None:
        x_more, m_more = teacher.views(cfg.hold_views, np.random.default_rng([cfg.seed, 0x401D]))
        x_tr, m_tr = np.vstack([x_tr, x_more]), np.concatenate([m_tr, m_more])
    fit = fit_hold(x_tr, m_tr, x_va, m_va, cfg.hidden, cfg.epochs, cfg.seed + 100)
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
                progress: Progress = Progress(), ask: TeacherFactory | None = None) -> Report:
    """Load, split, train, evaluate, and (with ``out``) save the model. ``ask``: makes the
    teacher for a simulated recording (see :func:`choose_teacher`)."""
    if out is not None:  # before the work, not after it
        files.check_new(out)
    trials, sources = load_trials(paths, cfg.include_failed)
    return train_on(trials, sources, cfg, out, progress, ask)


@dataclass
class Taught:
    """A trained policy, who taught it (None: the recorded commands), and how long it took."""

    policy: Policy
    epochs: list[int]
    teacher: Teacher | None
    seconds: float

    def shown(self, trials: Sequence[Trial], cfg: TrainConfig) -> list[Trial]:
        """Trials as the figures read them: from their first movement (``cut_idle``: the
        end and the path are the same; a model is not asked when a person would start),
        labelled as they were taught."""
        out = [without_idle_start(t) for t in trials] if cfg.cut_idle else list(trials)
        return self.teacher.label_all(out) if self.teacher is not None else out

    def held_out(self, trials: Sequence[Trial], cfg: TrainConfig) -> tuple[list[TrialError], str]:
        """The paper's end error of held-out ``trials``, and how it was measured: a policy
        taught by the person answers the view, so it is judged driving the simulated rig
        (closed loop); one taught the commands, by its rollout fed the recorded object
        positions (open loop, the paper's)."""
        if self.teacher is not None and self.policy.task == "center":
            return self.teacher.closed_loop_errors(self.policy, trials, cfg.seed), "closed loop"
        return final_errors(self.policy, self.shown(trials, cfg)), "open loop"


def teach(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig, rig: Rig | None,
          progress: Progress = Progress(), ask: TeacherFactory | None = None) -> Taught:
    """Choose the teacher for these trials and the rig they were recorded on, and learn."""
    teacher = choose_teacher(cfg, rig, [*train, *val], ask)
    t0 = time.perf_counter()
    policy, epochs = learn(train, val, cfg, progress, teacher)
    return Taught(policy, epochs, teacher, time.perf_counter() - t0)


def train_on(trials: Sequence[Trial], sources: Sequence[Source], cfg: TrainConfig,
             out: Path | None, progress: Progress = Progress(),
             ask: TeacherFactory | None = None) -> Report:
    train, val = split_trials(trials, cfg.val_fraction, cfg.seed)
    rig = recorded_rig(trials, sources)
    taught = teach(train, val, cfg, rig, progress, ask)
    policy, teacher = taught.policy, taught.teacher
    final, mode = taught.held_out(val, cfg)
    report = Report(cfg.arch, cfg.history, len(train), len(val),
                    joint_errors(policy, taught.shown(train, cfg), taught.shown(val, cfg)), final,
                    taught.seconds, str(out) if out else None, taught.epochs,
                    Yardsticks.of(val, trials), mode, "person" if teacher is not None else "commands")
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
            "teacher": "person" if teacher is not None else "commands",
            # no timings: the same data and seed give the same file, byte for byte
            "metrics": {k: v for k, v in report.to_json().items() if k not in ("model", "train_seconds")},
            "inputs": "level n: [P_O^C(t) (px from the image centre, u right, v down), "
                      "theta_1..theta_{n-1}(t+1), theta_n(t), ..., theta_n(t-H)] (rad)",
        }
        save_policy(out, policy)
    return report
