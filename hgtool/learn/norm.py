"""The normalisation a net's inputs and steps go through, kept in the model file beside its
weights: training computes it (:mod:`hgtool.learn.model`), the policy applies it, without
torch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Norm:
    """Normalisation statistics of one net: inputs x and steps d (kept in the model file)."""

    x_mean: np.ndarray
    x_std: np.ndarray
    d_mean: np.ndarray
    d_std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, d: np.ndarray) -> Norm:
        x_std, d_std = x.std(axis=0), d.std(axis=0)
        # a constant input (e.g. the wrist roll in the planar task) is left as it is; a
        # constant step is scaled to nothing, so the net cannot invent motion there
        return cls(x.mean(axis=0), np.where(x_std > 1e-9, x_std, 1.0), d.mean(axis=0),
                   np.where(d_std > 1e-9, d_std, 1e-9))
