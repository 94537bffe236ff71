"""The learned model in the loop, behind the safety gates of a live replay
(:class:`PolicyController`), and who sets the scene for a replay (:class:`ReplayPresenter`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from hgtool.arm_model import ArmKinematics, JointLimits, fingertip_height
from hgtool.drivers.base import JoystickState
from hgtool.errors import BadInput, RunFault
from hgtool.guidance.mapping import PlanarMapping
from hgtool.guidance.vision import Target
from hgtool.learn.policy import Policy
from hgtool.log.schemas import joint_states
from hgtool.rig import Rig
from hgtool.sim.operator import SimOperator
from hgtool.sim.world import SimWorld

if TYPE_CHECKING:
    from hgtool.session import Session

JOINTS = ("j1", "j2", "j3", "j4", "j5")


class PolicyController:
    """The model in the loop, with the safety gates of a live run.

    - ``deadman``: the model runs only while this button is held; on release the arm holds
      where it is (``measured()``) and the model waits; pressed again, it goes on.
    - A non-finite output, one at or beyond a joint's limits by ``margin_rad`` or more, or
      one that moves a joint by ``max_step_rad`` or more in one step, is a fault (the
      session then holds the arm and stops or parks it): a model that far out is not to be
      trusted with the rest of the step either. Within that margin the output is clamped
      to the limits.
    - ``lost_s``: an object unseen for this long is a fault (live); otherwise the last seen
      position is kept, as in training.
    - ``obj``: open loop: trial k is fed ``obj[k]``, the positions recorded in the taught
      trial, instead of the camera's.
    - ``strict=False`` (dry runs, which evaluate): a bad output does not end the run; the
      arm holds (non-finite) or is clamped (out of range), and ``bad_outputs`` counts them,
      so that one diverging replay fails its trial, not the evaluation.
    - ``gripper_rad``: (closed, open) for a model that drives the jaws too (``--task
      grasp``): its sixth output is clamped to that stroke (the gripper's own rate is not a
      joint's, so it is not held to ``max_step_rad``); it starts open.
    - ``floor``: (the arm's kinematics, the lowest height the fingertips may go to, m in the
      base frame): a step that would take them lower is cut short where they reach it,
      as the person's mapping stops the arm there (a model must not drive the jaws into
      the table, nor push a block along it).
    - ``reported``: the arm's last report (j1..j5 and the gripper, rad; the loop's, so no
      extra read of the arm), for a model that feels the jaws: it is fed the gripper's.
    - ``plane``: the person's planar teleoperation mapping: each pose is put back on the
      plane it keeps (:meth:`PlanarMapping.on_plane`), the camera looking straight down
      from where the model put it, its reach within the mapping's range (the rig's
      ``[replay] keep_camera_down``). The nets' levels each see one joint's history,
      not the others': where the arm is nearly straight (at the reach's end) their small
      errors tilt the camera until the object leaves the view. A model taught by the
      person is told the pose sent, in its history: it learnt to answer the poses the arm
      stood at (the demonstrations' and their moved copies'). One taught the recorded
      commands (the paper's way) keeps its own output there: it learnt to continue a
      sequence of commands, and reads the gate's small, steady corrections as motion
      (docs/learning.md, "What the gate costs the models taught by the commands").
    """

    def __init__(self, policy: Policy, limits: JointLimits, *, deadman: str | None = None,
                 measured: Callable[[], Sequence[float]] | None = None,
                 lost_s: float | None = None, fps: float = 30.0,
                 margin_rad: float = math.radians(10), max_step_rad: float = math.inf,
                 obj: Sequence[np.ndarray] | None = None, strict: bool = True,
                 gripper_rad: tuple[float, float] | None = None,
                 floor: tuple[ArmKinematics, float] | None = None,
                 reported: Callable[[], Sequence[float] | None] | None = None,
                 plane: PlanarMapping | None = None) -> None:
        jaws = policy.task == "grasp"
        if policy.joints != len(JOINTS) + jaws:
            raise BadInput(f"the model drives {policy.joints} joints "
                           f"({', '.join(policy.joint_names)}); this arm has {len(JOINTS)}")
        if jaws and gripper_rad is None:
            raise BadInput("this model picks (it drives the gripper): replay it with --task grasp")
        self.n = policy.joints
        if jaws:
            assert gripper_rad is not None
            low, high = sorted(gripper_rad)
            limits = JointLimits(np.append(limits.low[:5], low), np.append(limits.high[:5], high))
            self.gripper_open: float | None = gripper_rad[1]
        else:
            self.gripper_open = None
        self.policy, self.limits, self.max_step, self.floor = policy, limits, max_step_rad, floor
        self.plane = plane if not jaws else None  # a pick's wrist turns: its poses are its own
        self.tells_history = policy.header.get("teacher") != "commands"  # see ``plane``
        self.outbox: list[tuple[str, int, Any]] = []  # the loop logs these with the tick
        self.deadman, self.measured, self.lost_s, self.fps = deadman, measured, lost_s, fps
        self.margin, self.recorded, self.strict = margin_rad, obj, strict
        self.reported = reported if "gripper_reported_rad" in policy.extras else None
        self.bad_outputs = 0
        self.steps = 0
        self.trial = -1
        self.paused_ticks = 0
        self.recorded_obj: np.ndarray | None = None

    def reset(self, q: np.ndarray) -> None:
        self.trial += 1
        if self.recorded is not None:
            self.recorded_obj = self.recorded[min(self.trial, len(self.recorded) - 1)]
        q = np.asarray(q, dtype=float)
        if self.gripper_open is not None and len(q) < self.n:
            q = np.append(q[:5], self.gripper_open)
        self.state = self.policy.start(q[: self.n])
        self.last_q = q[: self.n].copy()
        self.last_obj = np.zeros(len(self.policy.view))
        self.unseen = 0
        self.held: np.ndarray | None = None
        self.steps = 0

    def step(self, target: Target, stick: JoystickState, dt: float, t_ns: int) -> np.ndarray:
        if self.deadman is not None and self.deadman not in stick.buttons:
            if self.held is None:  # just released: hold where the arm is now
                self.held = np.asarray(self.measured() if self.measured else self.last_q,
                                       dtype=float)[: self.n]
            self.paused_ticks += 1
            return self.held
        if self.held is not None:  # pressed again: go on from where it stands
            self.last_q, self.held = self.held, None
        if self.recorded_obj is not None:
            obj = self.recorded_obj[min(self.steps, len(self.recorded_obj) - 1)]
        elif target.detected:  # as it learnt: an angle the detector cannot tell is 0
            now = np.array([getattr(target, k) for k in self.policy.view], dtype=float)
            obj, self.unseen = np.where(np.isnan(now), 0.0, now), 0
        else:
            self.unseen += 1
            if self.lost_s is not None and self.unseen > self.lost_s * self.fps:
                raise RunFault(f"replay: the object has not been seen for {self.lost_s:.1f} s")
            obj = self.last_obj
        self.last_obj = obj
        nxt = self.policy.step(self.state, obj, self.gripper_reported())
        self.steps += 1
        self.outbox.append(("/replay/prediction", t_ns, joint_states(t_ns, self.policy.joint_names, nxt)))
        if not np.all(np.isfinite(nxt)):
            if not self.strict:
                self.bad_outputs += 1
                self.state = self.policy.start(self.last_q)  # its history is poisoned
                return self.last_q
            raise RunFault(f"model: non-finite output at step {self.steps}: {np.round(nxt, 4).tolist()}")
        low, high = self.limits.low - self.margin, self.limits.high + self.margin
        bad = np.flatnonzero((nxt <= low) | (nxt >= high))  # at the bound is beyond it
        jump = np.flatnonzero(np.abs(nxt - self.last_q)[:5] >= self.max_step)
        if (bad.size or jump.size) and not self.strict:
            self.bad_outputs += 1
            moved = np.clip(nxt - self.last_q, -0.999 * self.max_step, 0.999 * self.max_step)
            moved[5:] = (nxt - self.last_q)[5:]  # the jaws: their stroke's clamp only
            nxt = self.last_q + moved
        elif bad.size:
            j = int(bad[0])
            name = self.policy.joint_names[j]
            raise RunFault(f"model: output out of range at step {self.steps}: {name} = "
                           f"{math.degrees(nxt[j]):.1f}° (limits {math.degrees(self.limits.low[j]):.1f}°"
                           f"..{math.degrees(self.limits.high[j]):.1f}°)")
        elif jump.size:
            j = int(jump[0])
            raise RunFault(f"model: {self.policy.joint_names[j]} would move "
                           f"{math.degrees(abs(nxt[j] - self.last_q[j])):.1f}° in one step at step "
                           f"{self.steps} (at most {math.degrees(self.max_step):.1f}°)")
        self.last_q = self.on_plane(self.above_floor(self.limits.clamp(nxt)))
        return self.last_q

    def on_plane(self, q: np.ndarray) -> np.ndarray:
        """``q`` put back on the mapping's plane (``plane``; the camera where ``q`` puts
        it, looking straight down, its reach clipped to the range), with the history of a
        model taught by the person told; ``q`` itself without a plane, or where no pose on
        it reaches there."""
        there = None if self.plane is None else self.plane.on_plane(q)
        if there is None:
            return q
        out = self.limits.clamp(there)
        if self.tells_history:
            for history, angle in zip(self.state, out, strict=True):
                history[0] = float(angle)
        return out

    def gripper_reported(self) -> float | None:
        """The gripper's position as the arm last reported it (None: unknown)."""
        q = self.reported() if self.reported is not None else None
        return float(q[5]) if q is not None and len(q) > 5 else None

    def above_floor(self, q: np.ndarray) -> np.ndarray:
        """``q``, or, where it would take the fingertips below the floor, the step toward
        it cut short where they reach it (bisected; a step that raises them is let be)."""
        if self.floor is None:
            return q
        arm, low = self.floor

        def tip(p: np.ndarray) -> float:
            return fingertip_height(p, arm, low)

        here = tip(q)
        if here >= 0.0 or here >= tip(self.last_q):
            return q
        lo, hi = 0.0, 1.0  # the share of the step taken: lo is above the floor
        for _ in range(12):
            mid = (lo + hi) / 2
            if tip(self.last_q + mid * (q - self.last_q)) >= 0.0:
                lo = mid
            else:
                hi = mid
        out = self.last_q + lo * (q - self.last_q)
        out[5:] = q[5:]  # the jaws do as they were told
        return out


def plane_gate(session: Session, rig: Rig) -> dict[str, Any]:
    """A centring model's gate of the mapping's plane (``plane``), if the rig keeps the
    camera down (``[replay] keep_camera_down``) and its mapping is the planar one."""
    if not rig.replay.keep_camera_down or rig.mapping.mode != "planar":
        return {}
    return {"plane": PlanarMapping(rig.mapping, session.mount, session.limits)}


def pick_gates(session: Session, rig: Rig) -> dict[str, Any]:
    """A picking model's extra gates (``--task grasp``), the jaws' stroke and the floor, and
    what it feels of the jaws (the session's loop's last report of the arm)."""
    mapping = session.grasp_mapping()
    return {"gripper_rad": (mapping.closed_rad, mapping.open_rad),
            "floor": (session.mount.arm, rig.sim.table_z_m + rig.grasp.clearance_m),
            "reported": lambda: session.loop.reported}


class ReplayPresenter:
    """Puts the simulated object at the trial's place (if the camera is simulated), and
    tells who holds the deadman: the person at a real stick, or the simulated hand, which
    holds it down while the replay runs (``hand``: the simulated person, if the stick is
    simulated)."""

    def __init__(self, world: SimWorld | None, say: Callable[[str], None] | None = None,
                 deadman: str | None = None, hand: SimOperator | None = None) -> None:
        self.world, self.say, self.deadman, self.hand = world, say, deadman, hand

    def prepare(self, index, total, place_index, place, wait) -> None:
        if self.world is not None:
            self.world.place_object(place)
        if self.say is not None:
            self.say(f"replay {index + 1}/{total}")
            if self.world is None:  # a real camera: the person puts the object there
                self.say(f"put the object at x {place.x_m:.3f} m, y {place.y_m:.3f} m (base frame)")
            if self.deadman and self.hand is None:
                self.say(f"hold {self.deadman} to run the model; let go and the arm holds")

    def begin(self, t: float, guided: bool) -> None:
        if self.deadman and self.hand is not None:
            self.hand.buttons = (self.deadman,)

    def during(self, stick: JoystickState) -> str | None:
        return None

    def tell(self, event: str) -> None:
        pass  # the model is told nothing

    def end(self) -> None:
        if self.hand is not None:
            self.hand.buttons = ()
