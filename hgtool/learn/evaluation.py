"""How far a learned sequence ends from the taught one: the paper's end error, and the
yardsticks to read it against (the person's own repeats, one servo step)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hgtool.arm_model import end_effector
from hgtool.learn.dataset import Trial, task_of
from hgtool.learn.policy import Policy


@dataclass
class TrialError:
    source: str
    trial: int
    final_mm: float
    final_pct: float
    path_mm: float


@dataclass
class Yardsticks:
    """What the person and the arm allow, per held-out trial, to read a model's end error
    against: the person's repeats from the same start and their mean end
    (:func:`repeat_errors`), one servo step at the end and the person's end rounded to it
    (:func:`servo_steps`)."""

    repeats: list[TrialError] = field(default_factory=list)
    repeat_mean: list[TrialError] = field(default_factory=list)
    servo_step: list[TrialError] = field(default_factory=list)
    servo_rounding: list[TrialError] = field(default_factory=list)

    @classmethod
    def of(cls, held_out: Sequence[Trial], trials: Sequence[Trial]) -> Yardsticks:
        """For ``held_out``, the repeats among ``trials``."""
        return cls(repeat_errors(held_out, trials), repeat_errors(held_out, trials, mean_end=True),
                   servo_steps(held_out), servo_steps(held_out, rounded=True))


def ee_path(trial: Trial) -> np.ndarray:
    """End-effector positions (m) along a trial's commanded joint angles, on its arm."""
    return trial.arm.link_frames_batch(trial.theta[:, :5])[:, -1, :3, 3]


def ee_path_mm(trial: Trial) -> float:
    """How far the end-effector travelled along a trial's commanded path (mm)."""
    path = ee_path(trial)
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) * 1000


def final_error(learned_end: np.ndarray, taught_path: np.ndarray) -> tuple[float, float, float]:
    """The paper's figure: the distance (mm) between the end-effector at the last step of
    the learned sequence and of the taught one, that distance in % of the path the taught
    end-effector travelled, and that path (mm)."""
    err = float(np.linalg.norm(learned_end - taught_path[-1]))
    path = float(np.sum(np.linalg.norm(np.diff(taught_path, axis=0), axis=1)))
    return err * 1000, 100.0 * err / path if path > 0 else math.nan, path * 1000


def final_errors(policy: Policy, trials: Sequence[Trial]) -> list[TrialError]:
    out = []
    for tr in trials:
        learned = policy.rollout(tr.obj, tr.theta[0], tr.steps, tr.gripper_reported)
        mm, pct, path_mm = final_error(end_effector(learned[-1][:5], tr.arm)[:3, 3], ee_path(tr))
        out.append(TrialError(tr.source, tr.index, mm, pct, path_mm))
    return out


def repeat_errors(held_out: Sequence[Trial], trials: Sequence[Trial],
                  mean_end: bool = False) -> list[TrialError]:
    """The paper's figure for the person instead of the model: for each held-out trial,
    the median distance between its end and the ends of the other trials from the same
    start (same recording and place), in mm and % of its path. It is how far apart a
    person's own repeats end.

    With ``mean_end``, the distance to the mean of those ends instead: what a replay that
    ended at the person's average end from that start would score. A replay from the
    start alone cannot know where this one trial's noise took it, so a model that
    replays from the start can hardly be expected to come closer than that."""
    out = []
    for tr in held_out:
        others = [o for o in trials if o.source == tr.source and o.place == tr.place
                  and o.index != tr.index]
        if not others:
            continue
        path = ee_path(tr)
        ends = np.array([end_effector(o.theta[-1, :5], o.arm)[:3, 3] for o in others])
        errs = [final_error(e, path) for e in (ends.mean(axis=0)[None] if mean_end else ends)]
        mm, pct, path_mm = (float(np.median([e[i] for e in errs])) for i in range(3))
        out.append(TrialError(tr.source, tr.index, mm, pct, path_mm))
    return out


def servo_steps(held_out: Sequence[Trial], rounded: bool = False) -> list[TrialError]:
    """The arm's resolution where each held-out trial ends: the largest move of the
    end-effector that one step of a single joint makes at the trial's last pose (the step
    the arm reported when the recording began: one tick of a Pioneer Arm, from its
    ARM_INFO), in mm and % of the trial's path. The arm stands, and the camera sees it,
    only on that grid, so an end error well under it cannot be told from zero.

    With ``rounded``, instead: the distance from the trial's commanded end to the pose
    the arm takes for it (each joint rounded to its step, as the driver sends it). A
    replay that knew to the step where the person's arm ended would still be about that
    far from the person's command: where in its step a command lay, no camera shows."""
    out = []
    for tr in held_out:
        step = tr.joint_step
        if step is None or not np.any(step > 0):
            continue
        path, q = ee_path(tr), tr.theta[-1, :5]
        if rounded:
            moved = [end_effector(np.where(step > 0, np.round(q / np.where(step > 0, step, 1.0))
                                           * step, q), tr.arm)[:3, 3]]
        else:
            moved = [end_effector(q + np.eye(len(q))[j] * s, tr.arm)[:3, 3]
                     for j, s in enumerate(step) if s > 0]
        mm, pct, path_mm = max((final_error(m, path) for m in moved), key=lambda e: e[0])
        out.append(TrialError(tr.source, tr.index, mm, pct, path_mm))
    return out


def joint_errors(policy: Policy, train: Sequence[Trial],
                 val: Sequence[Trial]) -> dict[str, dict[str, float]]:
    """One-step RMS error (deg) per joint, on the training and the held-out trials."""
    _, names, _ = task_of(train or val)

    def rms(trials: Sequence[Trial]) -> np.ndarray:
        if not trials:
            return np.full(len(names), math.nan)
        err = np.vstack([policy.one_step(t) - t.next_theta for t in trials])
        return np.degrees(np.sqrt(np.mean(err**2, axis=0)))

    tr, va = rms(train), rms(val)
    return {name: {"train": float(tr[i]), "val": float(va[i])}
            for i, name in enumerate(names)}
