"""Trials → the paper's input patterns (section II.B, Figure 3).

For level n (joint n, 1-based) at step t, the input pattern is, in this order::

    [ P_O^C(t) (2 values; a pick's: :func:`seen_inputs`),
      θ_1(t+1), …, θ_{n−1}(t+1)          (the next angles of the lower joints),
      θ_n(t), θ_n(t−1), …, θ_n(t−H) ]    (the joint's current angle and its history)

and the target is θ_n(t+1). Before the trial's first step the history repeats θ_n(0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hgtool.arm_model import fingertip_heights
from hgtool.learn.dataset import Trial


def history_window(theta_n: np.ndarray, t: np.ndarray, history: int) -> np.ndarray:
    """θ_n(t), θ_n(t−1), …, θ_n(t−H) for each t (before step 0: θ_n(0)). Shape (len(t), H+1)."""
    idx = np.clip(t[:, None] - np.arange(history + 1)[None, :], 0, None)
    return theta_n[idx]


# what a pick sees beyond the version 4 model's inputs (model format 5): how far off square
# the jaws are, |angle| (deg: the person closes them within 5° either way, a rule a net
# would otherwise have to build out of |·|), and the gripper's position as the arm last
# reported it (rad: what the hand feels, the jaws stopped by the block they grip or shut
# on nothing; their command reads the same either way, and a net that saw only it kept
# jaws shut on nothing shut)
PICK_EXTRAS = ("off_square_deg", "gripper_reported_rad")


def pick_inputs(view: np.ndarray, theta: np.ndarray, tips: np.ndarray, gripper: np.ndarray,
                extras: Sequence[str] = PICK_EXTRAS) -> np.ndarray:
    """(T, ·) a pick's inputs besides the joints' histories, a row a step: the view (offset,
    size, angle), how far off square (``extras``' off_square_deg), the whole pose θ, the
    fingertips' height over the table, the gripper's report (``extras``'
    gripper_reported_rad; a version 4 model has neither)."""
    square = [np.abs(view[:, 3])] if "off_square_deg" in extras else []
    felt = [gripper] if "gripper_reported_rad" in extras else []
    return np.column_stack([view, *square, theta, tips, *felt])


def seen_inputs(trial: Trial) -> np.ndarray:
    """(T+1, ·) what every level of a model sees at each step besides the joints' own
    angles: P_O^C(t) (the paper's); for a pick (:func:`pick_inputs`), the object's size
    and angle too, the whole arm's current pose θ(t) (a pick moves the camera in height as
    well as in the plane, and a level that sees only its own joint cannot tell where on
    that path it stands: its step depends on the others' angles), the fingertips' height
    over the table (what the person feels: the arm stopping there; the jaws close at 1 mm,
    and a net reading that off six angles closed them at 7), and :data:`PICK_EXTRAS`."""
    if trial.task != "grasp":
        return trial.obj
    if trial.gripper_reported is None:
        raise ValueError(f"{trial.source}: trial {trial.index + 1}: a grasp trial without the "
                         "gripper's reports")
    tips = fingertip_heights(trial.theta, trial.arm, trial.table_z)
    return pick_inputs(trial.obj, trial.theta, tips, trial.gripper_reported)


def level_inputs(obj: np.ndarray, next_lower: np.ndarray, theta_n: np.ndarray, t: np.ndarray,
                 history: int) -> np.ndarray:
    """Level n's input patterns at steps ``t``: [P_O^C(t), θ_1..θ_{n−1}(t+1), θ_n(t..t−H)].

    ``next_lower`` holds θ_1..θ_{n−1}(t+1) for those steps (recorded, or the lower levels'
    outputs), shape (len(t), n−1).
    """
    return np.hstack([obj[t], next_lower, history_window(theta_n, t, history)])


def flat_inputs(trial: Trial, history: int) -> np.ndarray:
    """The flat baseline's input patterns at every step:
    [P_O^C(t), θ_1(t..t−H), …, θ_N(t..t−H)]."""
    t = np.arange(trial.steps)
    return np.hstack([seen_inputs(trial)[t], *(history_window(trial.theta[:, n], t, history)
                                      for n in range(trial.theta.shape[1]))])


@dataclass(frozen=True)
class LevelData:
    x: np.ndarray  # (S, 2 + (n−1) + H+1)
    y: np.ndarray  # (S, 1): θ_n(t+1)
    current: np.ndarray  # (S, 1): θ_n(t)


def level_samples(trials: Sequence[Trial], n: int, history: int,
                  next_lower: Sequence[np.ndarray] | None = None) -> LevelData:
    """Every step of every trial as a sample for level ``n`` (1-based).

    ``next_lower[i]`` gives trial i's θ_1..θ_{n−1}(t+1) for t = 0..T−1 as the lower levels
    produce them; ``None`` takes the recorded angles (teacher forcing).
    """
    xs, ys, cs = [], [], []
    for i, tr in enumerate(trials):
        t = np.arange(tr.steps)
        nxt = tr.next_theta
        lower = nxt[:, : n - 1] if next_lower is None else next_lower[i]
        xs.append(level_inputs(seen_inputs(tr), lower, tr.theta[:, n - 1], t, history))
        ys.append(nxt[:, n - 1 : n])
        cs.append(tr.theta[:-1, n - 1 : n])
    return LevelData(np.vstack(xs), np.vstack(ys), np.vstack(cs))
