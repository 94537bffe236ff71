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
from safetensors.numpy import save

from hgtool import __version__
from hgtool.arm_model import ArmKinematics, Vector, fingertip_height
from hgtool.errors import BadInput
from hgtool.learn.dataset import CENTER_VIEW, GRASP_VIEW, Trial
from hgtool.learn.norm import Norm
from hgtool.learn.patterns import PICK_EXTRAS, flat_inputs, level_inputs, pick_inputs, seen_inputs
from hgtool.log import files

FORMAT = "hgtool.model"
# 2: each net has a direct linear path (ws); 3: an optional hold net; 4: what it sees of
# the object is named ("view": the paper's offset, or a grasp's offset, size and angle);
# 5: a pick's inputs may go beyond version 4's ("extra_inputs": patterns.PICK_EXTRAS)
FORMAT_VERSION = 5
READS = (2, 3, 4, 5)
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


@dataclass(frozen=True)
class Jaws:
    """How a picking model's last level drives the gripper: its net's output is a logit,
    whether the jaws should be closed (> 0) or open; the gripper then moves toward that
    end at its own rate. A decision, not a regressed angle: the jaws close all the way or
    not at all, and a net that hedges between the two would leave them half shut."""

    closed: float  # rad
    open: float
    rate: float  # rad per step

    def move(self, current: float | np.ndarray, logit: float | np.ndarray) -> np.ndarray:
        goal = np.where(np.asarray(logit) > 0.0, self.closed, self.open)
        return np.asarray(current + np.clip(goal - current, -self.rate, self.rate), dtype=float)


@dataclass
class Policy:
    arch: str  # "hierarchical" or "flat"
    history: int
    joint_names: tuple[str, ...]
    nets: list[Net]
    header: dict[str, Any] = field(default_factory=dict)
    hold: Hold | None = None
    view: tuple[str, ...] = CENTER_VIEW  # what it sees of the object (dataset.GRASP_VIEW)
    jaws: Jaws | None = None  # a pick's last net decides the gripper (hierarchical only)
    # a pick's arm and table height: the fingertips' height is one of its inputs
    fingertips: tuple[ArmKinematics, float] | None = None
    extras: tuple[str, ...] = ()  # a pick's inputs beyond version 4's (patterns.PICK_EXTRAS)

    @property
    def joints(self) -> int:
        return len(self.joint_names)

    @property
    def task(self) -> str:
        """"grasp" for a model that picks (it sees the object's size and angle too)."""
        return "grasp" if self.view == GRASP_VIEW else "center"

    # -- step by step (closed loop) ------------------------------------------------------

    def start(self, theta0: Vector) -> list[deque[float]]:
        """The joints' histories at the start of a sequence: θ(0) repeated."""
        return [deque([float(a)] * (self.history + 1), maxlen=self.history + 1) for a in theta0]

    def step(self, state: list[deque[float]], obj: Vector,
             gripper: float | None = None) -> np.ndarray:
        """θ(t+1) from P_O^C(t) and the histories; the histories move on by one step.
        ``gripper``: a pick's, the gripper's position as the arm last reported it (None:
        as commanded, an arm that reports what it was told)."""
        seen = np.asarray(obj, dtype=float)
        hist = [np.fromiter(h, float) for h in state]  # each: θ_n(t), θ_n(t−1), …
        current = np.array([h[0] for h in hist])
        if self.fingertips is not None:  # a pick's: as patterns.seen_inputs
            arm, table_z = self.fingertips
            seen = pick_inputs(seen[None], current[None],
                               np.array([fingertip_height(current, arm, table_z)]),
                               np.array([current[-1] if gripper is None else gripper]),
                               self.extras)[0]
        if self.hold is not None and not self.hold.moves(seen):
            nxt = current
        elif self.arch == "flat":
            nxt = np.array([h[0] for h in hist]) + self.nets[0](np.concatenate([seen, *hist]))
        else:
            nxt = np.empty(self.joints)
            for n, net in enumerate(self.nets):
                x = np.concatenate([seen, nxt[:n], hist[n]])
                if self.jaws is not None and n == self.joints - 1:
                    nxt[n] = float(self.jaws.move(hist[n][0], net(x)[0]))
                else:
                    nxt[n] = hist[n][0] + net(x)[0]
        for h, a in zip(state, nxt, strict=True):
            h.appendleft(float(a))
        return nxt

    def rollout(self, obj: np.ndarray, theta0: Vector, steps: int,
                gripper: np.ndarray | None = None) -> np.ndarray:
        """The learned sequence θ(0..T) from θ(0), fed the object positions ``obj`` (open
        loop), and a pick the gripper's reported positions ``gripper`` (recorded)."""
        state = self.start(theta0)
        out = [np.asarray(theta0, dtype=float)]
        for t in range(steps):
            out.append(self.step(state, obj[t], None if gripper is None else float(gripper[t])))
        return np.array(out)

    # -- one step on recorded inputs ------------------------------------------------------

    def one_step(self, trial: Trial) -> np.ndarray:
        """θ(t+1) predicted for t = 0..T−1 from the recorded inputs (levels chained)."""
        if self.arch == "flat":
            return trial.theta[:-1] + self.nets[0](flat_inputs(trial, self.history))
        lower = np.zeros((trial.steps, 0))
        for n, net in enumerate(self.nets, start=1):
            got = one_step_level(net, trial, lower, n, self.history)
            if self.jaws is not None and n == self.joints:  # got = current + logit
                current = trial.theta[:-1, n - 1 : n]
                got = self.jaws.move(current, got - current)
            lower = np.hstack([lower, got])
        return lower


def one_step_level(net: Net, trial: Trial, lower: np.ndarray, n: int, history: int) -> np.ndarray:
    """Level n's θ_n(t+1) for t = 0..T−1 from the recorded inputs at each step, given the
    lower levels' θ_1..θ_{n−1}(t+1) (``lower``), shape (T, 1)."""
    x = level_inputs(seen_inputs(trial), lower, trial.theta[:, n - 1], np.arange(trial.steps),
                     history)
    return trial.theta[:-1, n - 1 : n] + net(x)


def save_policy(path: Path, policy: Policy, force: bool = False) -> None:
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
              "normalisation": norms, "view": list(policy.view)}
    if policy.jaws is not None:
        header["jaws"] = {"closed_rad": policy.jaws.closed, "open_rad": policy.jaws.open,
                          "rate_rad": policy.jaws.rate}
    if policy.fingertips is not None:
        arm, table_z = policy.fingertips
        header["fingertips"] = {"table_z_m": table_z, "dh": [list(row) for row in arm.dh]}
        header["extra_inputs"] = list(policy.extras)
    if policy.hold is not None:
        for name in HOLD_WEIGHTS:
            tensors[f"hold.{name}"] = np.ascontiguousarray(getattr(policy.hold, name),
                                                           dtype=np.float32)
        header["hold"] = {k: [float(v) for v in getattr(policy.hold, k)]
                          for k in ("x_mean", "x_std")}
    data = save(tensors, metadata={"hgtool": json.dumps(header, sort_keys=True)})
    with files.replacing(path, force) as f:
        f.write(data)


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
    if not isinstance(header, dict):
        raise BadInput(f"{path}: damaged hgtool model (its header is a {type(header).__name__}, "
                       "expected an object)")
    if header.get("format") != FORMAT:
        raise BadInput(f"{path}: not an hgtool model (format {header.get('format')!r})")
    if header.get("format_version") not in READS:
        raise BadInput(f"{path}: model format version {header.get('format_version')} from hgtool "
                       f"{header.get('hgtool_version')}; this hgtool {__version__} reads "
                       f"version {FORMAT_VERSION}")
    try:
        policy = _policy(header, tensors)
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput(f"{path}: damaged hgtool model (missing or bad {exc})") from None
    except ModelError as exc:
        raise BadInput(f"{path}: damaged hgtool model ({exc})") from None
    return policy


class ModelError(Exception):
    """What is wrong with a model file's header or tensors (one line)."""


MAX_JOINTS = 16
MAX_HISTORY = 1000
MAX_HIDDEN = 4096


def _int(header: dict[str, Any], key: str, low: int, high: int) -> int:
    value = header.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ModelError(f"{key} expected a whole number in {low}..{high}, got {value!r}")
    return value


def _vector(values: Any, length: int, where: str, positive: bool = False) -> np.ndarray:
    if not isinstance(values, list) or len(values) != length:
        got = f"{len(values)} values" if isinstance(values, list) else repr(values)[:40]
        raise ModelError(f"{where} expected {length} numbers, got {got}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise ModelError(f"{where} expected numbers")
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)) or (positive and not np.all(arr > 0)):
        raise ModelError(f"{where} expected {'positive ' if positive else ''}finite numbers")
    return arr


def _tensor(tensors: dict[str, np.ndarray], name: str, shape: tuple[int, ...]) -> np.ndarray:
    if name not in tensors:
        raise ModelError(f"tensor {name} is missing")
    t = tensors[name]
    if t.dtype not in (np.float32, np.float64):
        raise ModelError(f"tensor {name} expected float32, got {t.dtype}")
    if t.shape != shape:
        raise ModelError(f"tensor {name} expected shape {list(shape)}, got {list(t.shape)}")
    if not np.all(np.isfinite(t)):
        raise ModelError(f"tensor {name} holds non-finite values")
    return t.astype(float)


def _net(tensors: dict[str, np.ndarray], norms: dict[str, Any], i: int, inputs: int,
         outputs: int) -> Net:
    """Net i, every tensor's shape checked against the inputs and outputs it must have."""
    w1 = tensors.get(f"net{i}.w1")
    if w1 is None or w1.ndim != 2 or not 1 <= w1.shape[0] <= MAX_HIDDEN:
        raise ModelError(f"tensor net{i}.w1 expected shape [hidden, {inputs}]"
                         + (f", got {list(w1.shape)}" if w1 is not None else ", missing"))
    hidden = int(w1.shape[0])
    shapes = {"w1": (hidden, inputs), "b1": (hidden,), "w2": (outputs, hidden),
              "b2": (outputs,), "ws": (outputs, inputs)}
    w = {k: _tensor(tensors, f"net{i}.{k}", shapes[k]) for k in WEIGHTS}
    n = norms.get(f"net{i}")
    if not isinstance(n, dict):
        raise ModelError(f"normalisation.net{i} is missing")
    norm = Norm(_vector(n.get("x_mean"), inputs, f"normalisation.net{i}.x_mean"),
                _vector(n.get("x_std"), inputs, f"normalisation.net{i}.x_std", positive=True),
                _vector(n.get("d_mean"), outputs, f"normalisation.net{i}.d_mean"),
                _vector(n.get("d_std"), outputs, f"normalisation.net{i}.d_std", positive=True))
    return Net(w["w1"], w["b1"], w["w2"], w["b2"], w["ws"], norm)


def _policy(header: dict[str, Any], tensors: dict[str, np.ndarray]) -> Policy:
    """The policy a header and its tensors describe, checked against the architecture:
    nothing with a missing net, a wrong shape or a non-finite number reaches an arm."""
    arch = header.get("arch")
    if arch not in ("hierarchical", "flat"):
        raise ModelError(f"arch expected 'hierarchical' or 'flat', got {arch!r}")
    history = _int(header, "history", 0, MAX_HISTORY)
    names = header.get("joint_names")
    if (not isinstance(names, list) or not 1 <= len(names) <= MAX_JOINTS
            or not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names)):
        raise ModelError(f"joint_names expected 1..{MAX_JOINTS} distinct names, got {names!r}"[:200])
    joints = len(names)
    view = tuple(header.get("view", CENTER_VIEW))
    if view not in (CENTER_VIEW, GRASP_VIEW):
        raise ModelError(f"view expected {list(CENTER_VIEW)} or {list(GRASP_VIEW)}, got "
                         f"{header.get('view')!r}"[:200])
    extras = tuple(header.get("extra_inputs", ()))
    if extras not in ((), PICK_EXTRAS) or (extras and view != GRASP_VIEW):
        raise ModelError(f"extra_inputs expected [] or {list(PICK_EXTRAS)}, in a picking model, "
                         f"got {header.get('extra_inputs')!r}"[:200])
    seen = len(view) + (joints + 1 + len(extras) if view == GRASP_VIEW else 0)  # seen_inputs
    expected_nets = joints if arch == "hierarchical" else 1
    nets_declared = _int(header, "nets", 0, MAX_JOINTS)
    if nets_declared != expected_nets:
        raise ModelError(f"nets expected {expected_nets} for a {arch} model of {joints} joints, "
                         f"got {nets_declared}")
    norms = header.get("normalisation")
    if not isinstance(norms, dict):
        raise ModelError("normalisation expected an object")
    if arch == "flat":
        nets = [_net(tensors, norms, 1, seen + joints * (history + 1), joints)]
    else:  # level n: [P_O^C, θ_1..θ_{n−1}(t+1), θ_n(t..t−H)] → θ_n(t+1)
        nets = [_net(tensors, norms, n, seen + (n - 1) + history + 1, 1)
                for n in range(1, joints + 1)]
    expected = {f"net{i}.{k}" for i in range(1, len(nets) + 1) for k in WEIGHTS}
    hold = None
    if "hold" in header:
        h = header["hold"]
        w1 = tensors.get("hold.w1")
        if not isinstance(h, dict) or w1 is None or w1.ndim != 2 or not 1 <= w1.shape[0] <= MAX_HIDDEN:
            raise ModelError("the hold net expected a header entry and a tensor hold.w1 [hidden, 2]")
        hidden = int(w1.shape[0])
        shapes = {"w1": (hidden, 2), "b1": (hidden,), "w2": (1, hidden), "b2": (1,)}
        hw = {k: _tensor(tensors, f"hold.{k}", shapes[k]) for k in HOLD_WEIGHTS}
        hold = Hold(hw["w1"], hw["b1"], hw["w2"], hw["b2"],
                    _vector(h.get("x_mean"), 2, "hold.x_mean"),
                    _vector(h.get("x_std"), 2, "hold.x_std", positive=True))
        expected |= {f"hold.{k}" for k in HOLD_WEIGHTS}
    extra = sorted(set(tensors) - expected)
    if extra:
        raise ModelError(f"unexpected tensors {', '.join(extra[:3])}")
    jaws = None
    if "jaws" in header:
        j = header["jaws"]
        if not isinstance(j, dict) or arch != "hierarchical":
            raise ModelError("jaws expected an object, in a hierarchical model")
        closed, opened, rate = _vector([j.get("closed_rad"), j.get("open_rad"), j.get("rate_rad")],
                                       3, "jaws")
        if rate <= 0:
            raise ModelError(f"jaws.rate_rad expected a positive number, got {rate}")
        jaws = Jaws(float(closed), float(opened), float(rate))
    fingertips = None
    if view == GRASP_VIEW:
        f = header.get("fingertips")
        if not isinstance(f, dict) or not isinstance(f.get("dh"), list) or len(f["dh"]) != 5:
            raise ModelError("fingertips expected the arm's table height and 5 DH rows")
        dh = tuple(tuple(float(v) for v in _vector(row, 4, "fingertips.dh")) for row in f["dh"])
        z = float(_vector([f.get("table_z_m")], 1, "fingertips.table_z_m")[0])
        fingertips = (ArmKinematics(dh=dh), z)  # type: ignore[arg-type]
    return Policy(arch, history, tuple(names), nets, header, hold, view, jaws, fingertips, extras)
