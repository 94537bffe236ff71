"""The paper's hierarchical network (Figure 3) and the flat baseline, trained with torch.

One feedforward net per joint, one hidden layer (tanh), chained along the kinematic chain:
level n's inputs include the next angles of joints 1..n−1 as levels 1..n−1 output them,
so each level's output feeds the next. The levels are trained in sequence, level 1
first, with backpropagation; level n's lower-level inputs come from the trained lower
levels (or, with teacher forcing, from the recording).

Each net predicts its joint's *step*: next angle = θ_n(t) + d_mean + d_std · net(x̂), with
x̂ the normalised input pattern. It is still the next commanded angle that a level
outputs; predicting it as a step keeps small motions precise (a step is a fraction of a
degree, the angles span tens).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn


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


def mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.Tanh(), nn.Linear(hidden, outputs))


@dataclass(frozen=True)
class FitResult:
    net: nn.Sequential
    norm: Norm
    epochs: int  # epochs run (early stopping may end sooner)
    best_epoch: int
    val_loss: float


class BestWeights:
    """Early stopping: keeps the weights of the best held-out loss so far."""

    def __init__(self, net: nn.Module, loss: float = math.inf, epoch: int = 0) -> None:
        self.net, self.loss, self.epoch = net, loss, epoch
        self.saved = [p.detach().clone() for p in net.parameters()]

    def update(self, loss: float, epoch: int) -> None:
        if loss < self.loss - 1e-9:
            self.loss, self.epoch = loss, epoch
            self.saved = [p.detach().clone() for p in self.net.parameters()]

    def patience_out(self, epoch: int, patience: int) -> bool:
        return epoch - self.epoch >= patience

    def restore(self) -> None:
        with torch.no_grad():
            for p, saved in zip(self.net.parameters(), self.saved, strict=True):
                p.copy_(saved)


def fit_net(x_train: np.ndarray, d_train: np.ndarray, x_val: np.ndarray, d_val: np.ndarray,
            hidden: int, epochs: int, seed: int, batch: int = 256, lr: float = 3e-3,
            patience: int = 40, on_epoch: Callable[[int], None] | None = None) -> FitResult:
    """Train one net on steps ``d`` = next − current angle, stopping early on ``x_val``."""
    norm = Norm.fit(x_train, d_train)
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    net = mlp(x_train.shape[1], hidden, d_train.shape[1])

    def tensors(x: np.ndarray, d: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        return (torch.as_tensor((x - norm.x_mean) / norm.x_std, dtype=torch.float32),
                torch.as_tensor((d - norm.d_mean) / norm.d_std, dtype=torch.float32))

    xt, dt = tensors(x_train, d_train)
    xv, dv = tensors(x_val, d_val) if len(x_val) else (xt, dt)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.MSELoss()
    best = BestWeights(net)
    epoch = 0
    for epoch in range(1, epochs + 1):
        order = torch.randperm(len(xt), generator=gen)
        net.train()
        for i in range(0, len(xt), batch):
            idx = order[i : i + batch]
            opt.zero_grad()
            loss_fn(net(xt[idx]), dt[idx]).backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            best.update(float(loss_fn(net(xv), dv)), epoch)
        if on_epoch is not None:
            on_epoch(epoch)
        if best.patience_out(epoch, patience):
            break
    best.restore()
    return FitResult(net, norm, epoch, best.epoch, best.loss)


def net_weights(net: nn.Sequential) -> dict[str, np.ndarray]:
    """The two layers' weights as float32 arrays: w1 (H×in), b1, w2 (out×H), b2."""
    first, last = net[0], net[2]
    return {
        "w1": first.weight.detach().numpy().astype(np.float32),
        "b1": first.bias.detach().numpy().astype(np.float32),
        "w2": last.weight.detach().numpy().astype(np.float32),
        "b2": last.bias.detach().numpy().astype(np.float32),
    }


@dataclass(frozen=True)
class Sequences:
    """Whole trials for rollout training, padded to the longest (``mask`` marks real steps).

    obj: (B, T, 2) P_O^C(t); lower: (B, T, L) the lower levels' θ(t+1) (L = 0 for the flat
    net); theta: (B, T+1, K) the recorded angles of the K joints this net drives.
    """

    obj: torch.Tensor
    lower: torch.Tensor
    theta: torch.Tensor
    mask: torch.Tensor  # (B, T)

    @classmethod
    def pad(cls, obj: list[np.ndarray], lower: list[np.ndarray], theta: list[np.ndarray]) -> Sequences:
        steps = max(len(o) for o in obj)

        def padded(arrays: list[np.ndarray], length: int) -> torch.Tensor:
            out = np.stack([np.concatenate([a, np.repeat(a[-1:], length - len(a), axis=0)])
                            if len(a) else np.zeros((length, 0)) for a in arrays])
            return torch.as_tensor(out, dtype=torch.float32)

        mask = torch.as_tensor(np.stack([np.arange(steps) < len(o) for o in obj]), dtype=torch.float32)
        return cls(padded(obj, steps), padded(lower, steps), padded(theta, steps + 1), mask)


def rollout_loss(net: nn.Sequential, norm: Norm, seq: Sequences, history: int) -> torch.Tensor:
    """Mean squared error (in step-std units) of the net's own rollout against the recording."""
    x_mean = torch.as_tensor(norm.x_mean, dtype=torch.float32)
    x_std = torch.as_tensor(norm.x_std, dtype=torch.float32)
    d_mean = torch.as_tensor(norm.d_mean, dtype=torch.float32)
    d_std = torch.as_tensor(norm.d_std, dtype=torch.float32)
    steps = seq.obj.shape[1]
    hist = seq.theta[:, :1, :].transpose(1, 2).repeat(1, 1, history + 1)  # (B, K, H+1)
    err = seq.obj.new_zeros(())
    for t in range(steps):
        x = torch.cat([seq.obj[:, t], seq.lower[:, t], hist.flatten(1)], dim=1)
        nxt = hist[:, :, 0] + d_mean + d_std * net((x - x_mean) / x_std)
        hist = torch.cat([nxt[:, :, None], hist[:, :, :-1]], dim=2)
        err = err + ((((nxt - seq.theta[:, t + 1]) / d_std) ** 2).sum(1) * seq.mask[:, t]).sum()
    return err / (seq.mask.sum() * seq.theta.shape[2])


def fit_rollout(fit: FitResult, train: Sequences, val: Sequences, history: int, epochs: int,
                lr: float = 1e-3, patience: int = 25,
                on_epoch: Callable[[int], None] | None = None) -> FitResult:
    """Fine-tune a net on its own rollouts (backpropagation through the unrolled trials), so
    that the sequence it produces, not just each single step, follows the teacher's."""
    net, norm = fit.net, fit.norm
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    with torch.no_grad():
        best = BestWeights(net, float(rollout_loss(net, norm, val, history)))
    epoch = 0
    for epoch in range(1, epochs + 1):
        opt.zero_grad()
        loss = rollout_loss(net, norm, train, history)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            best.update(float(rollout_loss(net, norm, val, history)), epoch)
        if on_epoch is not None:
            on_epoch(epoch)
        if best.patience_out(epoch, patience):
            break
    best.restore()
    best_epoch = fit.epochs + best.epoch if best.epoch else fit.best_epoch  # over both phases
    return FitResult(net, norm, fit.epochs + epoch, best_epoch, best.loss)
