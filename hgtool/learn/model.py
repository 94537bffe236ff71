"""The paper's hierarchical network (Figure 3) and the flat baseline, trained with torch.

One feedforward net per joint (one tanh hidden layer beside a direct linear path),
chained along the kinematic chain: level n's inputs include the next angles of joints
1..n−1 as levels 1..n−1 output them, so each level's output feeds the next. The levels
are trained in sequence, level 1 first, with backpropagation; in training, level n's
lower-level inputs are the recorded angles (teacher forcing, the default) or the trained
lower levels' outputs.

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

from hgtool.learn.norm import Norm


class SkipNet(nn.Module):
    """One hidden layer (tanh) beside a direct linear path from inputs to outputs:
    y = w2 · tanh(w1 · x + b1) + b2 + ws · x.

    The arm's joints are coupled, some of them exactly and linearly (to keep the camera
    looking straight down, joints 2, 3 and 5 share its pitch: θ_5 = −90° − θ_2 − θ_3), and a
    tanh layer learns an exact linear relation only approximately: 0.4–0.8° of pitch error
    tilts the view by 3–6 px. The direct path is the ridge regression of the steps on the
    inputs, fitted once and then fixed; the hidden layer learns what it leaves.
    """

    def __init__(self, inputs: int, hidden: int, outputs: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(inputs, hidden)
        self.out = nn.Linear(hidden, outputs)
        self.skip = nn.Linear(inputs, outputs)
        with torch.no_grad():  # the hidden layer starts as no correction at all
            self.out.weight.zero_()
            self.out.bias.zero_()
            self.skip.weight.zero_()
            self.skip.bias.zero_()
        self.skip.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(torch.tanh(self.hidden(x))) + self.skip(x)

    def fit_linear(self, x: np.ndarray, y: np.ndarray, ridge: float = 1e-6) -> None:
        """The direct path: least squares of y on x (normalised), with a little ridge
        (``ridge`` × samples), because successive past angles are nearly collinear and an
        unregularised fit balances large opposite weights that a rollout amplifies."""
        a = np.hstack([x, np.ones((len(x), 1))])
        reg = ridge * len(x) * np.eye(a.shape[1])
        reg[-1, -1] = 0.0  # not the intercept
        coef = np.linalg.solve(a.T @ a + reg, a.T @ y)
        with torch.no_grad():
            self.skip.weight.copy_(torch.as_tensor(coef[:-1].T, dtype=torch.float32))
            self.skip.bias.copy_(torch.as_tensor(coef[-1], dtype=torch.float32))


@dataclass(frozen=True)
class FitResult:
    net: SkipNet
    norm: Norm
    epochs: int  # epochs run (early stopping may end sooner)
    best_epoch: int
    val_loss: float


class BestWeights:
    """Early stopping: keeps the weights of the best held-out loss so far."""

    def __init__(self, net: nn.Module, loss: float = math.inf, epoch: int = 0) -> None:
        self.net, self.loss, self.epoch = net, loss, epoch
        self.saved = [p.detach().clone() for p in net.parameters()]

    MIN_GAIN = 1e-3  # an epoch counts as progress if it cuts the best loss by 0.1 %

    def update(self, loss: float, epoch: int) -> None:
        if loss < self.loss * (1 - self.MIN_GAIN) - 1e-12:
            self.loss, self.epoch = loss, epoch
            self.saved = [p.detach().clone() for p in self.net.parameters()]

    def patience_out(self, epoch: int, patience: int) -> bool:
        return epoch - self.epoch >= patience

    def restore(self) -> None:
        with torch.no_grad():
            for p, saved in zip(self.net.parameters(), self.saved, strict=True):
                p.copy_(saved)


def sampled(most: int | None, seed: int, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """At most ``most`` rows of the arrays (the same rows of each, in their order), a seeded
    random choice; all of them when there are no more than that (or ``most`` is None).

    Full-batch L-BFGS costs in proportion to the samples, and a net of a few hundred
    weights has learnt what it can from some ten thousand of them: beyond that, more
    trials make a fit slower, not better, unless it samples them."""
    n = len(arrays[0])
    if most is None or n <= most:
        return arrays
    rows = np.sort(np.random.default_rng([seed, 0x5A3]).choice(n, most, replace=False))
    return tuple(a[rows] for a in arrays)


LBFGS_CHUNK = 20  # iterations between looks at the held-out loss
WEIGHT_DECAY = 1e-4  # a little L2 on the trained weights: full-batch fits do not stop on their own


def lbfgs(net: nn.Module, train_loss: Callable[[], torch.Tensor],
          val_loss: Callable[[], torch.Tensor], iterations: int, patience: int = 4,
          on_epoch: Callable[[int], None] | None = None) -> tuple[BestWeights, int]:
    """Full-batch L-BFGS (strong Wolfe line search) on ``train_loss`` + weight decay, in
    chunks of :data:`LBFGS_CHUNK` iterations, keeping the weights of the best held-out loss
    and stopping when ``patience`` chunks in a row bring no progress. The data are small
    (thousands of steps, a few dozen weights per input): every step sees all of them, the
    result does not depend on a batch order, and it takes a fraction of a second."""
    torch.set_num_threads(1)  # the same sums in every process (see warm_up)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=LBFGS_CHUNK, history_size=20,
                            line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = train_loss() + WEIGHT_DECAY * sum((p**2).sum() for p in params)
        loss.backward()
        return loss

    with torch.no_grad():
        best = BestWeights(net, float(val_loss()))
    done = 0
    for chunk in range(1, max(1, iterations // LBFGS_CHUNK) + 1):
        opt.step(closure)
        done = chunk * LBFGS_CHUNK
        with torch.no_grad():
            best.update(float(val_loss()), done)
        if on_epoch is not None:
            on_epoch(done)
        if best.patience_out(done, patience * LBFGS_CHUNK):
            break
    best.restore()
    return best, done


def warm_up() -> None:
    """Pay torch's one-time costs before the first fit: one thread per process (tiny nets:
    threads cost more than they give, and vary results), and the import that an optimizer's
    first use makes (torch._dynamo, about 1 s)."""
    torch.set_num_threads(1)
    torch.optim.LBFGS([torch.zeros(1, requires_grad=True)])


def fit_net(x_train: np.ndarray, d_train: np.ndarray, x_val: np.ndarray, d_val: np.ndarray,
            hidden: int, epochs: int, seed: int,
            on_epoch: Callable[[int], None] | None = None,
            max_samples: int | None = None) -> FitResult:
    """Train one net on steps ``d`` = next − current angle (at most ``epochs`` L-BFGS
    iterations over all of them, or over ``max_samples`` of them: :func:`sampled`),
    stopping early on ``x_val``."""
    x_train, d_train = sampled(max_samples, seed, x_train, d_train)
    norm = Norm.fit(x_train, d_train)
    torch.manual_seed(seed)

    def normalised(x: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (x - norm.x_mean) / norm.x_std, (d - norm.d_mean) / norm.d_std

    def tensors(x: np.ndarray, d: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(d, dtype=torch.float32)

    xn, dn = normalised(x_train, d_train)
    net = SkipNet(x_train.shape[1], hidden, d_train.shape[1])
    net.fit_linear(xn, dn)  # in float64, before the float32 copies
    xt, dt = tensors(xn, dn)
    xv, dv = tensors(*normalised(x_val, d_val)) if len(x_val) else (xt, dt)
    loss_fn = nn.MSELoss()
    best, done = lbfgs(net, lambda: loss_fn(net(xt), dt), lambda: loss_fn(net(xv), dv), epochs,
                       on_epoch=on_epoch)
    return FitResult(net, norm, done, best.epoch, best.loss)


def as_float32(p: torch.Tensor) -> np.ndarray:
    """A trained tensor as the model file keeps it."""
    return p.detach().numpy().astype(np.float32)


def net_weights(net: SkipNet) -> dict[str, np.ndarray]:
    """The weights as float32 arrays: w1 (H×in), b1, w2 (out×H), b2, ws (out×in)."""
    return {"w1": as_float32(net.hidden.weight), "b1": as_float32(net.hidden.bias),
            "w2": as_float32(net.out.weight), "b2": as_float32(net.out.bias + net.skip.bias),
            "ws": as_float32(net.skip.weight)}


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


def rollout_loss(net: SkipNet, norm: Norm, seq: Sequences, history: int) -> torch.Tensor:
    """Mean squared error (in step-std units) of the net's own rollout against the recording."""
    x_mean = torch.as_tensor(norm.x_mean, dtype=torch.float32)
    x_std = torch.as_tensor(norm.x_std, dtype=torch.float32)
    d_mean = torch.as_tensor(norm.d_mean, dtype=torch.float32)
    d_std = torch.as_tensor(norm.d_std, dtype=torch.float32)
    steps = seq.obj.shape[1]
    fixed = torch.cat([seq.obj, seq.lower], dim=2)  # the inputs the rollout does not change
    n_fixed = fixed.shape[2]
    fixed = (fixed - x_mean[:n_fixed]) / x_std[:n_fixed]
    h_mean, h_std = x_mean[n_fixed:], x_std[n_fixed:]
    hist = seq.theta[:, :1, :].transpose(1, 2).repeat(1, 1, history + 1)  # (B, K, H+1)
    out = []
    for t in range(steps):
        x = torch.cat([fixed[:, t], (hist.flatten(1) - h_mean) / h_std], dim=1)
        nxt = hist[:, :, 0] + d_mean + d_std * net(x)
        hist = torch.cat([nxt[:, :, None], hist[:, :, :-1]], dim=2)
        out.append(nxt)
    err = ((torch.stack(out, dim=1) - seq.theta[:, 1:]) / d_std) ** 2  # (B, T, K)
    return (err.sum(2) * seq.mask).sum() / (seq.mask.sum() * seq.theta.shape[2])


def fit_rollout(fit: FitResult, train: Sequences, val: Sequences, history: int, epochs: int,
                lr: float = 1e-3, patience: int = 25,
                on_epoch: Callable[[int], None] | None = None) -> FitResult:
    """Fine-tune a net on its own rollouts (backpropagation through the unrolled trials), so
    that the sequence it produces, not just each single step, follows the teacher's."""
    net, norm = fit.net, fit.norm
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=lr)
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


class HoldNet(nn.Module):
    """Whether the person moves the arm at all this step: one tanh hidden layer, a logit."""

    def __init__(self, inputs: int, hidden: int) -> None:
        super().__init__()
        self.hidden = nn.Linear(inputs, hidden)
        self.out = nn.Linear(hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(torch.tanh(self.hidden(x)))


@dataclass(frozen=True)
class HoldFit:
    net: HoldNet
    x_mean: np.ndarray
    x_std: np.ndarray
    epochs: int
    val_loss: float

    def weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """w1, b1, w2, b2 as the model file keeps them (float32), in float64 arrays."""
        n = self.net
        w1, b1, w2, b2 = (as_float32(p).astype(float)
                          for p in (n.hidden.weight, n.hidden.bias, n.out.weight, n.out.bias))
        return w1, b1, w2, b2


def fit_hold(x_train: np.ndarray, moves_train: np.ndarray, x_val: np.ndarray,
             moves_val: np.ndarray, hidden: int, epochs: int, seed: int,
             max_samples: int | None = None) -> HoldFit:
    """Train the hold net on ``moves`` (1: the teacher's next command differs from the
    current one, 0: the arm is held) by cross-entropy, stopping early on the held-out set;
    on at most ``max_samples`` of them (:func:`sampled`)."""
    x_train, moves_train = sampled(max_samples, seed, x_train, moves_train)
    x_mean, x_std = x_train.mean(axis=0), x_train.std(axis=0)
    x_std = np.where(x_std > 1e-9, x_std, 1.0)
    torch.manual_seed(seed)

    def tensors(x: np.ndarray, y: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        return (torch.as_tensor((x - x_mean) / x_std, dtype=torch.float32),
                torch.as_tensor(y.reshape(-1, 1), dtype=torch.float32))

    xt, yt = tensors(x_train, moves_train)
    xv, yv = tensors(x_val, moves_val) if len(x_val) else (xt, yt)
    net = HoldNet(x_train.shape[1], hidden)
    loss_fn = nn.BCEWithLogitsLoss()
    best, done = lbfgs(net, lambda: loss_fn(net(xt), yt), lambda: loss_fn(net(xv), yv), epochs)
    return HoldFit(net, x_mean, x_std, done, best.loss)
