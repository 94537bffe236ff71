"""The live replay: a model drives the rig's arm through its camera, closed loop, behind
the safety gates (the dry run on the simulated rig is :mod:`hgtool.replay`)."""

from __future__ import annotations

import math
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import cast

from hgtool.geometry import rig_geometry
from hgtool.learn.policy import Policy
from hgtool.policy_controller import (
    JOINTS,
    PolicyController,
    ReplayPresenter,
    pick_gates,
    plane_gate,
)
from hgtool.replay import ReplayResult, ReplayTrial, max_step_rad
from hgtool.rig import PlaceCfg, Rig
from hgtool.session import Hooks, NotConfirmed, RecordOptions, Session
from hgtool.trials import warn_if_impossible


def plan_text(session: Session, policy: Policy, model: str, speed: float) -> str:
    rig = session.rig
    lim = session.limits
    joints = ", ".join(f"{n} {math.degrees(lo):.0f}..{math.degrees(hi):.0f}°"
                       for n, lo, hi in zip(JOINTS, lim.low, lim.high, strict=True))
    deadman = rig.joystick.deadman_button or "none"
    return (f"replay {model} ({policy.arch}, H={policy.history}) on {rig.name}: arm "
            f"{session.sources['arm']}, speed ×{speed}, limits (from the arm) {joints}; "
            f"deadman {deadman}; at the end: {rig.arm.at_exit}")


def live(policy: Policy, rig: Rig, out: Path, *, model: str = "model", speed: float = 0.5,
         confirm: Callable[[str], bool], say: Callable[[str], None] | None = None,
         steps: int | None = None, sim: bool = False, camera: str | None = None,
         joystick: str | None = None, arm_port: str | None = None,
         arm_protocol: str | None = None, baud: int | None = None,
         place: tuple[float, float] | None = None, seed: int = 0, view: bool | None = None,
         view_port: int = 8090, view_host: str = "127.0.0.1",
         foxglove: tuple[str, int] | None = None, task: str = "center") -> ReplayResult:
    """Replay on the rig's arm and camera, closed loop, behind the safety gates: the plan
    is confirmed before the arm is powered, the move to the start is slow, the model runs
    only while the deadman is held, and any fault holds then stops or parks the arm.
    ``foxglove``: (host, port) to stream the replay's topics live to the Foxglove app.
    ``task`` grasp: a picking model, with the jaws' and the floor's gates too, for
    ``steps`` frames or till lifted (the simulated camera: lifting is its truth's to say)."""
    grasp = task == "grasp"
    opts = RecordOptions(out=out, trials=1, guidance="off", seed=seed, sim=sim, camera=camera,
                         joystick=joystick, arm_port=arm_port, arm_protocol=arm_protocol,
                         baud=baud, speed=speed, ramp_deg_s=10.0 * speed, say=say,
                         view=view, view_port=view_port, view_host=view_host,
                         foxglove_host=foxglove[0] if foxglove else "127.0.0.1",
                         foxglove_port=foxglove[1] if foxglove else None,
                         command=shlex.join(["hgtool", *sys.argv[1:]]), task=task)
    spot = PlaceCfg(x_m=place[0], y_m=place[1]) if place else rig.trials.places[0]
    if place and sim and camera is None:  # the simulated camera's object lies there
        warn_if_impossible(spot, "--place", rig, *rig_geometry(rig))
    deadman = rig.joystick.deadman_button or None
    hooks = Hooks(
        controller=lambda s: PolicyController(policy, s.limits, deadman=deadman,
                                              measured=lambda: s.arm.state().positions,
                                              lost_s=0.5, fps=rig.camera.fps,
                                              max_step_rad=max_step_rad(rig),
                                              **(pick_gates(s, rig) if grasp
                                                 else plane_gate(s, rig))),
        presenter=lambda s: ReplayPresenter(
            s.world if s.sources["camera"] == "sim" else None, say, deadman,
            s.world.operator if s.world and s.sources["joystick"] == "sim" else None),
        places=[spot], steps=[steps] if steps else None,
        confirm=lambda s: confirm(plan_text(s, policy, model, speed)))
    session = Session(rig, opts, hooks=hooks)
    try:
        result = session.run()
    except NotConfirmed:
        return ReplayResult("live", None, [], fault=None)
    # the model's steps (none while the deadman was up)
    ran = cast(PolicyController, result.controller).steps
    trials = [ReplayTrial("live", bool(t.lifted) if grasp else t.centered,
                          t.time_to_lift_ms if grasp else t.time_ms, ran,
                          reached=bool(t.lifted) if grasp else t.centered) for t in result.trials]
    return ReplayResult("live", out, trials, fault=result.fault, task=task)
