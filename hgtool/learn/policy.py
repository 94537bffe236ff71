"""A trained model as a policy: step-by-step inference in numpy, and its file.

The model file is one safetensors file: the nets' weights as tensors, and a JSON header
(metadata key ``hgtool``) with the architecture, joint names, history length,
normalisation statistics, the training recordings (paths, hashes, trial counts), the
camera geometry, the metrics and the hgtool version. Reading it never unpickles anything,
and needs neither torch nor the recordings.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from hgtool import __version__
from hgtool.arm_model import Vector
from hgtool.errors import BadInput
from hgtool.learn.dataset import Trial, flat_inputs, level_inputs
from hgtool.learn.model import Norm

FORMAT = "hgtool.model"
FORMAT_VERSION = 3  # 2: each net has a direct linear path (ws); 3: an optional hold net
READS = (2, 3)
WEIGHTS = ("w1", "b1", "w2", "b2", "ws")  # each net's tensors in the file, in Net's order
HOLD_WEIGHTS = ("w1", "b1", "w2", "b2")


@dataclass(frozen=True)
class Net:
    """One trained net in numpy: step = d_mean + d_std · (w2 · tanh(w1 · x̂ + b1) + b2 + ws · x̂)."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    ws: np.ndarray
    norm: Norm

    def __call__(self, x: np.ndarray) -> np.ndarray:
        xn = (x - self.norm.x_mean) / self.norm.x_std
        h = np.tanh(xn @ self.w1.T + self.b1)
        return self.norm.d_mean + self.norm.d_std * (h @ self.w2.T + self.b2 + xn @ self.ws.T)


@dataclass(frozen=True)
class Hold:
    """Whether the person would move the arm at all at this step, from what they see of the
    object: logit = w2 · tanh(w1 · x̂ + b1) + b2, x = P_O^C(t). When it says no, every joint
    keeps its angle: a person who has let go of the stick, the object looking centred."""

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    x_mean: np.ndarray
    x_std: np.ndarray

    def logit(self, x: np.ndarray) -> np.ndarray:
        h = np.tanh(((x - self.x_mean) / self.x_std) @ self.w1.T + self.b1)
        return (h @ self.w2.T + self.b2)[..., 0]

    def moves(self, obj: np.ndarray) -> bool:
        return bool(self.logit(obj) > 0.0)


@dataclass
class Policy:
    arch: str  # "hierarchical" or "flat"
    history: int
    joint_names: tuple[str, ...]
    nets: list[Net]
    header: dict[str, Any] = field(default_factory=dict)
    hold: Hold | None = None

    @property
    def joints(self) -> int:
        return len(self.joint_names)

    # -- step by step (closed loop) ------------------------------------------------------

    def start(self, theta0: Vector) -> list[deque[float]]:
        """The joints' histories at the start of a sequence: θ(0) repeated."""
        return [deque([float(a)] * (self.history + 1), maxlen=self.history + 1) for a in theta0]

    def step(self, state: list[deque[float]], obj: Vector) -> np.ndarray:
        """θ(t+1) from P_O^C(t) and the histories; the histories move on by one step."""
        obj = np.asarray(obj, dtype=float)
        hist = [np.fromiter(h, float) for h in state]  # each: θ_n(t), θ_n(t−1), …
        current = np.array([h[0] for h in hist])
        if self.hold is not None and not self.hold.moves(obj):
            nxt = current
        elif self.arch == "flat":
            nxt = np.array([h[0] for h in hist]) + self.nets[0](np.concatenate([obj, *hist]))
        else:
            nxt = np.empty(self.joints)
            for n, net in enumerate(self.nets):
                x = np.concatenate([obj, nxt[:n], hist[n]])
                nxt[n] = hist[n][0] + net(x)[0]
        for h, a in zip(state, nxt, strict=True):
            h.appendleft(float(a))
        return nxt

    def rollout(self, obj: np.ndarray, theta0: Vector, steps: int) -> np.ndarray:
        """The learned sequence θ(0..T) from θ(0), fed the object positions ``obj`` (open loop)."""
        state = self.start(theta0)
        out = [np.asarray(theta0, dtype=float)]
        for t in range(steps):
            out.append(self.step(state, obj[t]))
        return np.array(out)

    # -- one step on recorded inputs ------------------------------------------------------

    def one_step(self, trial: Trial) -> np.ndarray:
        """θ(t+1) predicted for t = 0..T−1 from the recorded inputs (levels chained)."""
        if self.arch == "flat":
            return trial.theta[:-1] + self.nets[0](flat_inputs(trial, self.history))
        lower = np.zeros((trial.steps, 0))
        for n, net in enumerate(self.nets, start=1):
            lower = np.hstack([lower, one_step_level(net, trial, lower, n, self.history)])
        return lower


def one_step_level(net: Net, trial: Trial, lower: np.ndarray, n: int, history: int) -> np.ndarray:
    """Level n's θ_n(t+1) for t = 0..T−1 from the recorded inputs at each step, given the
    lower levels' θ_1..θ_{n−1}(t+1) (``lower``), shape (T, 1)."""
    x = level_inputs(trial.obj, lower, trial.theta[:, n - 1], np.arange(trial.steps), history)
    return trial.theta[:-1, n - 1 : n] + net(x)


def save_policy(path: Path, policy: Policy) -> None:
    tensors: dict[str, np.ndarray] = {}
    norms: dict[str, dict[str, list[float]]] = {}
    for i, net in enumerate(policy.nets, start=1):
        for name in WEIGHTS:
            tensors[f"net{i}.{name}"] = np.ascontiguousarray(getattr(net, name), dtype=np.float32)
        norms[f"net{i}"] = {k: [float(v) for v in getattr(net.norm, k)]
                            for k in ("x_mean", "x_std", "d_mean", "d_std")}
    header = {**policy.header, "format": FORMAT, "format_version": FORMAT_VERSION,
              "hgtool_version": __version__, "arch": policy.arch, "history": policy.history,
              "joint_names": list(policy.joint_names), "nets": len(policy.nets),
              "normalisation": norms}
    if policy.hold is not None:
        for name in HOLD_WEIGHTS:
            tensors[f"hold.{name}"] = np.ascontiguousarray(getattr(policy.hold, name),
                                                           dtype=np.float32)
        header["hold"] = {k: [float(v) for v in getattr(policy.hold, k)]
                          for k in ("x_mean", "x_std")}
    save_file(tensors, str(path), metadata={"hgtool": json.dumps(header, sort_keys=True)})


def load_policy(path: Path | str) -> Policy:
    """The policy in an hgtool model file; a clear error for anything else."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: no such model file")
    try:
        with safe_open(str(path), framework="numpy") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - not a dict
    except (SafetensorError, OSError, ValueError) as exc:
        raise BadInput(f"{path}: not an hgtool model (not a safetensors file: {exc})") from None
    if "hgtool" not in meta:
        raise BadInput(f"{path}: not an hgtool model (a safetensors file without hgtool's header)")
    try:
        header = json.loads(meta["hgtool"])
    except ValueError:
        raise BadInput(f"{path}: not an hgtool model (its header is not JSON)") from None
    if header.get("format") != FORMAT:
        raise BadInput(f"{path}: not an hgtool model (format {header.get('format')!r})")
    if header.get("format_version") not in READS:
        raise BadInput(f"{path}: model format version {header.get('format_version')} from hgtool "
                       f"{header.get('hgtool_version')}; this hgtool {__version__} reads "
                       f"version {FORMAT_VERSION}")
    try:
        nets = []
        for i in range(1, int(header["nets"]) + 1):
            n = header["normalisation"][f"net{i}"]
            norm = Norm(*(np.asarray(n[k], dtype=float) for k in ("x_mean", "x_std", "d_mean", "d_std")))
            w1, b1, w2, b2, ws = (tensors[f"net{i}.{k}"].astype(float) for k in WEIGHTS)
            nets.append(Net(w1, b1, w2, b2, ws, norm))
        hold = None
        if "hold" in header:
            w = [tensors[f"hold.{k}"].astype(float) for k in HOLD_WEIGHTS]
            hold = Hold(*w, *(np.asarray(header["hold"][k], dtype=float)
                              for k in ("x_mean", "x_std")))
        return Policy(header["arch"], int(header["history"]), tuple(header["joint_names"]), nets,
                      header, hold)
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput(f"{path}: damaged hgtool model (missing or bad {exc})") from None
