"""replay --dry-run --task grasp: who picks the object up at new places, by the truth.

At K new places (none near the training ones), the model drives the simulated arm for a
fixed time (``GRASP_SECONDS``, or ``--steps``) from home, the whole task: centre, descend,
align, close, lift. A place counts as a success if the object was lifted (gripped, raised
``[grasp] lift_m`` and held ``lift_hold_s``: the simulation's truth, not the detector's)
within that time. Beside it, at the same places and judged alike: the simulated person
(guided, their own protocol: centre, then pick) and the hand-written baseline
(:class:`hgtool.grasp_servo.GraspServo`, a state machine on the detector's output).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hgtool.errors import BadInput, RunFault
from hgtool.grasp_servo import GraspServo
from hgtool.learn.policy import Policy
from hgtool.log.memory import MemoryLog
from hgtool.policy_controller import PolicyController, pick_gates
from hgtool.replay import (
    ControllerFactory,
    draw_new_places,
    max_step_rad,
    ms_quantiles,
    run_at,
    trained_places,
)
from hgtool.replay_peers import Peers
from hgtool.rig import PlaceCfg, Rig
from hgtool.session import Session
from hgtool.trial_runner import TrialResult

GRASP_SECONDS = 20.0  # how long each replay of a pick runs (the person takes about 10 s)


@dataclass
class Lifts:
    """How the picks at a set of places ended: lifted within ``within_s``, and how soon."""

    results: list[TrialResult]
    within_s: float

    @property
    def lifted(self) -> list[bool]:
        return [bool(r.lifted) and r.time_to_lift_ms <= self.within_s * 1000 + 1e-6
                for r in self.results]

    def to_json(self) -> dict[str, Any]:
        times = [r.time_to_lift_ms for r, ok in zip(self.results, self.lifted, strict=True) if ok]
        return {"success_rate": sum(self.lifted) / max(len(self.results), 1),
                "time_to_lift_ms": ms_quantiles(times)}


@dataclass
class GraspReplay:
    """A grasp dry run: the driver's picks and, at the same places, the person's and the
    baseline's."""

    out: Path
    controller: str
    places: list[tuple[float, float, float]]
    driven: Lifts
    operator: Lifts | None = None
    baseline: Lifts | None = None
    train_places: int | None = None
    fault: str | None = None

    @property
    def trials(self) -> list[Any]:  # the CLI plots replayed paths; a pick has none to plot
        return []

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": "dry-run", "task": "grasp", "controller": self.controller,
                               "out": str(self.out), "trials": len(self.driven.results),
                               "seconds": self.driven.within_s, **self.driven.to_json()}
        if self.operator is not None:
            out.update({f"operator_{k}": v for k, v in self.operator.to_json().items()})
        if self.baseline is not None:
            out["baseline"] = self.baseline.to_json()
        if self.train_places is not None:
            out["train_places"] = self.train_places
        out["places"] = [{"x_m": round(x, 4), "y_m": round(y, 4), "yaw_deg": round(a, 1),
                          "lifted": ok} for (x, y, a), ok in zip(self.places, self.driven.lifted,
                                                                 strict=True)]
        return out


def grasp_servo(rig: Rig) -> ControllerFactory:
    """The hand-written pick, through the session's grasp mapping."""
    return lambda s: GraspServo(s.grasp_mapping(), rig.baseline, rig.grasp, s.mount,
                                s.intrinsics, rig.sim.table_z_m, lambda: s.arm.state().positions)


def picks(rig: Rig, spots: Sequence[Any], seconds: float, seed: int,
          controller: ControllerFactory | None, out: Path, command: str,
          memory: MemoryLog | None = None) -> Lifts:
    """``controller`` (None: the simulated person, guided) at ``spots``, each for
    ``seconds`` (the person: their own protocol, judged within as long); recorded to
    ``out``, or kept in ``memory`` (``out`` then only names it)."""
    steps = None if controller is None else [round(seconds * rig.camera.fps)] * len(spots)
    result = run_at(rig, list(spots), out, seed=seed, steps=steps, controller=controller,
                    command=command, task="grasp", memory=memory)
    if result.fault:
        raise RunFault(f"{command}: {result.fault}")
    return Lifts(result.trials, seconds)


def picking_model(policy: Policy, rig: Rig) -> ControllerFactory:
    """A model that picks as a dry run's controller: all six joints, the jaws' stroke
    clamped, the fingertips kept over the table, a bad output failing its trial, not the
    run."""
    def make(s: Session) -> PolicyController:
        return PolicyController(policy, s.limits, fps=rig.camera.fps,
                                max_step_rad=max_step_rad(rig), strict=False,
                                **pick_gates(s, rig))

    return make


@dataclass(frozen=True)
class PeerPicks:
    """What a grasp replay is compared with (run beside it: :mod:`hgtool.replay_peers`): the
    simulated person's picks and, with ``baseline``, the grasp servo's at ``spots``, judged
    by their results (nothing is kept)."""

    rig: Rig
    spots: list[PlaceCfg]
    seconds: float
    seed: int
    baseline: bool

    def run(self) -> tuple[Lifts, Lifts | None]:
        person = picks(self.rig, self.spots, self.seconds, self.seed, None, Path("person.mcap"),
                       "replay --task grasp: the person at the same places", MemoryLog(()))
        servo = picks(self.rig, self.spots, self.seconds, self.seed, grasp_servo(self.rig),
                      Path("baseline.mcap"), "replay --task grasp: the baseline at the same "
                      "places", MemoryLog(())) if self.baseline else None
        return person, servo


def grasp_dry_run(policy: Policy | None, rig: Rig, out: Path, *, places: int = 20,
                  steps: int | None = None, seed: int = 0, controller: str = "model",
                  baseline: bool = True) -> GraspReplay:
    """The picks at ``places`` new places (see the module's docs)."""
    if controller == "model" and (policy is None or policy.task != "grasp"):
        raise BadInput("--task grasp: this model does not pick (it was not trained on grasp "
                       "recordings); --controller visual-servo runs the hand-written pick")
    taken = trained_places(policy)
    spots = draw_new_places(rig, taken, places, seed)
    seconds = steps / rig.camera.fps if steps is not None else GRASP_SECONDS
    drive = picking_model(policy, rig) if policy is not None and controller == "model" \
        else grasp_servo(rig)
    # the person and the baseline pick at the same places, on the other core
    with Peers(PeerPicks(rig, spots, seconds, seed, baseline and controller == "model")) as peers:
        driven = picks(rig, spots, seconds, seed, drive, out, "replay --task grasp")
        operator, servo = peers.result()
    return GraspReplay(out, controller, [(p.x_m, p.y_m, p.yaw_deg) for p in spots], driven,
                       operator, servo, train_places=len(taken) if policy is not None else None)


def lift_line(j: dict[str, Any], prefix: str = "") -> str:
    """'lifted 18/20 (0.90), median 10.2 s to lift' for a summary's figures."""
    rate, times = j[f"{prefix}success_rate"], j[f"{prefix}time_to_lift_ms"]
    med = times["median"]
    return f"lifted {rate:.2f}" + ("" if med is None or math.isnan(med) else
                                  f", median {med / 1000:.1f} s to lift")


__all__ = ["GRASP_SECONDS", "GraspReplay", "Lifts", "grasp_dry_run", "grasp_servo"]
