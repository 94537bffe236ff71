"""Fitting the nets: the hierarchy level by level (the paper's chain), or the flat baseline
at once; side by side on workers where the levels do not wait for one another."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from hgtool.errors import BadInput
from hgtool.learn.config import Progress, TrainConfig
from hgtool.learn.dataset import Trial, task_of
from hgtool.learn.jaws import fit_jaws, jaws_of
from hgtool.learn.patterns import (
    PICK_EXTRAS,
    LevelData,
    flat_inputs,
    level_samples,
    seen_inputs,
)
from hgtool.learn.policy import Jaws, Net, Policy, one_step_level
from hgtool.learn.workers import Workers

if TYPE_CHECKING:
    from hgtool.learn.model import Sequences

# The fits import torch (hgtool.learn.model) where they run: a process whose fits all run
# on workers needs none of it (1.4 s to import, 0.5 s to unload).


def fit_level(x_tr: np.ndarray, d_tr: np.ndarray, x_va: np.ndarray, d_va: np.ndarray,
              cfg: TrainConfig, seed: int, most: int | None) -> tuple[Net, int, int]:
    """One net fitted one step at a time (:func:`fit_net`), as the policy keeps it: the net,
    the epochs run and the best one (a job for :class:`Workers`)."""
    from hgtool.learn.model import fit_net, net_weights

    r = fit_net(x_tr, d_tr, x_va, d_va, cfg.hidden, cfg.epochs, seed, max_samples=most)
    return Net(**net_weights(r.net), norm=r.norm), r.epochs, r.best_epoch


def fit_decision(dtr: LevelData, dva: LevelData, jaws: Jaws, cfg: TrainConfig,
                 seed: int) -> tuple[Net, int, int]:
    """The gripper's level (:func:`fit_jaws`) as :func:`fit_level` gives a net."""
    net, epochs = fit_jaws(dtr, dva, jaws, cfg.hidden, cfg.epochs, seed)
    return net, epochs, epochs


def fit_side_by_side(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
                     jaws: Jaws | None, progress: Progress,
                     workers: Workers) -> tuple[list[Net], list[int]]:
    """The hierarchy's levels with teacher forcing and without rollouts: each learns from
    the recorded angles below it, so all are fitted at once, on the ``workers``."""
    task, names, _ = task_of(train)
    jobs = []
    for n in range(1, len(names) + 1):
        dtr, dva = level_samples(train, n, cfg.history), level_samples(val, n, cfg.history)
        if jaws is not None and n == len(names):  # the jaws: a decision (policy.Jaws)
            jobs.append(workers.submit(fit_decision, dtr, dva, jaws, cfg, cfg.seed + n))
        else:
            jobs.append(workers.submit(fit_level, dtr.x, dtr.y - dtr.current, dva.x,
                                       dva.y - dva.current, cfg, cfg.seed + n,
                                       cfg.samples(task)))
    nets, epochs_run = [], []
    for n, job in enumerate(jobs, start=1):
        progress.level_start(f"level {n} ({names[n - 1]})", cfg.epochs)
        net, epochs, best = job.result()
        progress.level_end(epochs, best)
        nets.append(net)
        epochs_run.append(epochs)
    return nets, epochs_run


def _demonstrations(trials: Sequence[Trial]) -> list[int]:
    """Which of ``trials`` are whole demonstrations (not states labelled by a teacher);
    all of them if none is."""
    return [i for i, t in enumerate(trials) if t.target is None] or list(range(len(trials)))


def fit_policy(train: Sequence[Trial], val: Sequence[Trial], cfg: TrainConfig,
               progress: Progress = Progress(),
               workers: Workers | None = None) -> tuple[Policy, list[int]]:
    """Train the nets: the hierarchy level by level, or the flat baseline at once.

    Each net is first fitted one step at a time, then fine-tuned on its own rollouts over
    whole trials (``rollout_epochs``). Level n learns from the recorded angles of the lower
    joints (teacher forcing): the arm's joints are coupled, and the relation level n must
    learn is the one between the recorded angles. Without teacher forcing it is fed the
    trained lower levels' outputs at each step instead, whose small errors it then learns
    to ignore, and the coupling comes out loose (a camera that tilts and misses).

    With teacher forcing and no rollouts the levels do not wait for one another: they are
    fitted side by side on the ``workers``.
    """
    if cfg.history < 0:
        raise BadInput(f"--history: expected 0 or more, got {cfg.history}")
    # no warm_up() here: every fit sets torch's threads itself (model.lbfgs), and where the
    # fits run on workers, torch's first-optimizer import (1.3 s) would only delay them
    val_set = list(val) if val else list(train)
    total = cfg.epochs + cfg.rollout_epochs
    task, names, view = task_of(train)
    tips = (train[0].arm, train[0].table_z) if task == "grasp" else None
    jaws = jaws_of(train) if task == "grasp" else None
    tf = cfg.teacher_forcing

    def policy(arch: str, nets: list[Net], jaws: Jaws | None = None) -> Policy:
        return Policy(arch, cfg.history, names, nets, view=view, jaws=jaws, fingertips=tips,
                      extras=PICK_EXTRAS if tips is not None else ())

    if cfg.arch == "hierarchical" and tf and cfg.rollout_epochs == 0:
        nets, epochs_run = fit_side_by_side(train, val_set, cfg, jaws, progress,
                                            workers or Workers())
        return policy("hierarchical", nets, jaws), epochs_run
    from hgtool.learn.model import Sequences, fit_net, fit_rollout, net_weights

    def fit(x_tr, d_tr, x_va, d_va, seq_tr, seq_va, seed: int):
        result = fit_net(x_tr, d_tr, x_va, d_va, cfg.hidden, cfg.epochs, seed,
                         on_epoch=progress.epoch, max_samples=cfg.samples(task))
        if cfg.rollout_epochs > 0:
            done = result.epochs
            result = fit_rollout(result, seq_tr(), seq_va(), cfg.history, cfg.rollout_epochs,
                                 on_epoch=lambda e: progress.epoch(done + e))
        progress.level_end(result.epochs, result.best_epoch)
        return Net(**net_weights(result.net), norm=result.norm), result.epochs

    # rollouts follow whole demonstrations; labelled states (dagger) teach single steps
    shown_tr, shown_va = _demonstrations(train), _demonstrations(val_set)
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
                          flat_seqs([train[i] for i in shown_tr]),
                          flat_seqs([val_set[i] for i in shown_va]), cfg.seed)
        return policy("flat", [net]), [epochs]
    nets = []
    epochs_run = []
    # θ_1..θ_{n−1}(t+1) of each trial as the trained lower levels output them (what level n
    # learns from without teacher forcing)
    lower_tr = [np.zeros((t.steps, 0)) for t in train]
    lower_va = [np.zeros((t.steps, 0)) for t in val_set]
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
        if tf:
            continue  # the recorded angles: the lower levels' outputs are not read
        for trials, lower in ((train, lower_tr), (val_set, lower_va)):
            for i, tr in enumerate(trials):
                lower[i] = np.hstack([lower[i], one_step_level(net, tr, lower[i], n, cfg.history)])
    return policy("hierarchical", nets, jaws), epochs_run
