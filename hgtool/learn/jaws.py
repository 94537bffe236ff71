"""A pick's last level (``--task grasp``): the gripper as a decision (:class:`Jaws`), its
labels from the commands and its logistic net."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hgtool.learn.dataset import Trial
from hgtool.learn.norm import Norm
from hgtool.learn.patterns import LevelData
from hgtool.learn.policy import Jaws, Net


def jaws_of(trials: Sequence[Trial]) -> Jaws:
    """The gripper's closed and open ends and its rate per step, as the trials show them."""
    g = np.concatenate([t.theta[:, -1] for t in trials])
    steps = np.concatenate([np.abs(t.next_theta[:, -1] - t.theta[:-1, -1]) for t in trials])
    return Jaws(float(g.min()), float(g.max()), max(float(steps.max()), 1e-6))


def closing(data: LevelData, jaws: Jaws) -> np.ndarray:
    """(S,) whether the jaws are to be closed at each sample: closing, or held short of open."""
    nxt, cur = data.y[:, 0], data.current[:, 0]
    return ((nxt < cur - 1e-9) | ((nxt <= cur + 1e-9) & (nxt < jaws.open - 1e-3))).astype(float)


def fit_jaws(dtr: LevelData, dva: LevelData, jaws: Jaws, hidden: int, epochs: int,
             seed: int) -> tuple[Net, int]:
    """The gripper's level as a decision: a logistic net on the level's inputs, trained by
    cross-entropy on whether the jaws are to be closed (:func:`closing`), as a Net whose
    output is the logit."""
    from hgtool.learn.model import fit_hold  # torch, where the fit runs (see learn.levels)

    fit = fit_hold(dtr.x, closing(dtr, jaws), dva.x, closing(dva, jaws), hidden, epochs, seed)
    net = Net(*fit.weights(), np.zeros((1, dtr.x.shape[1])),
              Norm(fit.x_mean, fit.x_std, np.zeros(1), np.ones(1)))
    return net, fit.epochs
