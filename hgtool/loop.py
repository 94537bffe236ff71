"""One tick of the real-time loop: frame → detect → guidance → force → joystick → arm → log.

Paced by the camera: a tick starts when a frame arrives. Everything after that is the
tick's *work*, timed per stage: with hardware by ``perf_counter`` (wall time); in virtual
time by the loop thread's CPU time (``thread_time``), since the writer then works beside
the loop and the time it holds the core or the interpreter's lock is not the loop's
work. Waiting for the frame is not work. Logging only hands the messages over: encoding
happens on the writer's thread (``log.writer``) or, in virtual time, in its process
(``log.writer_process``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import numpy as np

from hgtool.arm_model import CameraMount, JointLimits, camera_pose
from hgtool.clock import Clock
from hgtool.drivers.base import Arm, ArmState, Camera, Frame, Haptics, JoystickState
from hgtool.guidance.divided_force import DividedForceGuidance, GuidanceForce
from hgtool.guidance.grasp_mapping import GraspMapping
from hgtool.guidance.law import GuidanceLaw
from hgtool.guidance.mapping import JointMapping, PlanarMapping, make_mapping
from hgtool.guidance.vision import Detector, Target, paper_marks
from hgtool.log.schemas import (
    force_arrow,
    joint_states,
    log_message,
    num,
    view_annotations,
)
from hgtool.log.transforms import tf_message
from hgtool.log.writer import Image, Item, RunLog
from hgtool.pinhole import Intrinsics
from hgtool.rig import Rig

# in virtual time, how far (ticks) the writer may fall behind the loop: a second of frames
DRAIN_TICKS = 30
STAGES = ("capture", "detect", "guidance", "force_write", "joystick_read", "arm_write", "log",
          "view")
WORK_STAGES = STAGES[1:]


@dataclass(frozen=True)
class Tick:
    frame: Frame
    target: Target
    force: GuidanceForce
    joystick: JoystickState
    command: np.ndarray  # rad, j1..j5 and the gripper
    arm: ArmState
    stages_us: dict[str, float]

    @property
    def work_us(self) -> float:
        return sum(self.stages_us[s] for s in WORK_STAGES)


def target_message(target: Target, category: str) -> dict[str, Any]:
    return {
        "detected": target.detected, "u": num(target.u), "v": num(target.v),
        "offset_u": num(target.offset_u), "offset_v": num(target.offset_v),
        "width": target.width, "height": target.height, "area": target.area,
        "depth_m": num(target.depth_m), "clipped": target.clipped, "category": category,
        "confidence": target.confidence, "angle_deg": num(target.angle_deg),
    }


def force_message(force: GuidanceForce, rendered: str) -> dict[str, Any]:
    """``/guidance/force``; ``rendered``: how the device gave it to the hand."""
    return {
        "enabled": force.enabled, "fx": force.fx, "fy": force.fy,
        "k_x": force.k[0], "k_y": force.k[1],
        "waypoint_x": force.waypoint[0], "waypoint_y": force.waypoint[1],
        "sigma": force.sigma, "category": force.category, "rendered": rendered,
    }


class Controller(Protocol):
    """What drives the arm during a trial: the person's stick through the teleoperation
    mapping, or a learned policy (replay)."""

    outbox: list[Item]  # messages to log with this tick (a replay's raw predictions)

    def reset(self, q: np.ndarray) -> None: ...

    def step(self, target: Target, stick: JoystickState, dt: float, t_ns: int) -> np.ndarray:
        """Joint targets j1..j5 (rad) for this tick, and the gripper's if it drives it."""
        ...


class Teleop:
    """The person drives: stick deflection → joint motion through the mapping."""

    def __init__(self, mapping: PlanarMapping | JointMapping | GraspMapping) -> None:
        self.mapping = mapping
        self.outbox: list[Item] = []  # the person's teleoperation has nothing of its own to log

    def reset(self, q: np.ndarray) -> None:
        self.mapping.reset(q)

    def step(self, target: Target, stick: JoystickState, dt: float, t_ns: int) -> np.ndarray:
        return self.mapping.step(stick, dt)


class Loop:
    """The devices, the maths and the log, wired into one tick.

    Its collaborators are given to it: the devices and the log (owned by the session),
    and, where the rig's defaults are not wanted, the ``detector``, the ``guidance``, the
    ``controller`` that drives the arm during a trial (default: the person's stick through
    the teleoperation mapping), ``publish`` (the live view's hand-over, once a tick) and
    ``disturb`` (added to what the arm receives, not to what is logged as commanded)."""

    def __init__(self, rig: Rig, camera: Camera, haptics: Haptics, arm: Arm, clock: Clock,
                 log: RunLog, intrinsics: Intrinsics, mount: CameraMount, limits: JointLimits,
                 gripper_rad: float, truth: Callable[[], Callable[[], dict[str, Any]]] | None = None,
                 *, detector: Detector | None = None, guidance: GuidanceLaw | None = None,
                 controller: Controller | None = None,
                 publish: Callable[[Tick], None] | None = None,
                 disturb: Callable[[float], np.ndarray] | None = None) -> None:
        self.rig, self.camera, self.haptics, self.arm, self.clock = rig, camera, haptics, arm, clock
        self.log, self.intrinsics, self.mount, self.truth = log, intrinsics, mount, truth
        self.detector = detector or Detector.for_rig(rig, intrinsics, depth_hint=self._depth)
        self._q: np.ndarray | None = None  # the arm's last reported joints
        self.guidance: GuidanceLaw = guidance or DividedForceGuidance(
            rig.guidance, intrinsics.center, rig.vision.center_area_px)
        self.controller: Controller = controller or Teleop(make_mapping(rig.mapping, mount, limits))
        self.gripper_rad = gripper_rad
        self.guided = True  # guidance force on in this trial
        self.teleop = False  # the controller drives the arm (False: it is held at `hold_q`)
        self.hold_q = np.zeros(5)
        self.joystick = JoystickState()
        self.last_t: float | None = None
        self.last_t_ns: int | None = None  # the last tick's log time (its frame's, exact)
        self.last_seq: int | None = None
        self.work_us: list[float] = []
        self.stages_us: dict[str, list[float]] = {s: [] for s in STAGES}  # per tick
        self.ticks = 0
        self.publish, self.disturb = publish, disturb
        # a log that keeps no topic (a study that reads only the trials' times, which the
        # runner logs as events): the tick's messages are not built for it
        self._builds = log.topics is None or bool(log.topics)
        # where the guidance leads the object, if not to the image centre: the grasp point
        # once a grasp trial is centred (the target re-expressed from there)
        self.aim: Callable[[Target], Target] | None = None

    def _depth(self) -> float | None:
        """How far below the camera the table lies now (the arm's last reported pose, the
        rig's table height): the size the detector expects the object to have."""
        if self._q is None:
            return None
        z = float(camera_pose(self._q[:5], self.mount)[2, 3]) - self.rig.sim.table_z_m
        return z if z > 0.01 else None

    @property
    def reported(self) -> np.ndarray | None:
        """The arm's joints as it last reported them (read at the end of the last tick)."""
        return self._q

    def start_teleop(self, q: np.ndarray, guided: bool) -> None:
        self.controller.reset(q)
        self.guidance.reset((self.joystick.x, self.joystick.y))
        self.guided, self.teleop = guided, True

    def hold(self, q: np.ndarray) -> None:
        """Stop teleoperation and command the arm to ``q`` (e.g. home; six angles hold the
        jaws too)."""
        self.teleop, self.hold_q = False, np.asarray(q, dtype=float)

    def log_event(self, t_ns: int, topic: str, message: dict[str, Any]) -> None:
        self.log.put([(topic, t_ns, message)])

    def event_ns(self, t: float) -> int:
        """The log time of an event at clock time ``t`` (s): never before the last tick's.
        A float of epoch seconds steps by 238 ns, so ``round(t * 1e9)`` can fall just before
        the exact ns of the frame the clock last waited for; a zeroed force logged there
        would sort before the tick's force it ends."""
        t_ns = round(t * 1e9)
        return t_ns if self.last_t_ns is None else max(t_ns, self.last_t_ns)

    def tick(self) -> Tick:
        # in virtual time the writer works beside the loop on the other core, so a tick's
        # work is this thread's CPU time (a wait for the interpreter lock is not work)
        pc = time.thread_time_ns if self.clock.virtual else time.perf_counter_ns
        if self.clock.virtual and self.ticks % DRAIN_TICKS == 0:
            self.log.drain()
        c0 = pc()
        frame = self.camera.read()
        t0 = pc()
        target = self.detector.detect(frame.image)
        t1 = pc()
        dt = 1.0 / self.rig.camera.fps if self.last_t is None else frame.t - self.last_t
        self.last_t = frame.t
        joy_xy = (self.joystick.x, self.joystick.y)
        guide_to = target if self.aim is None else self.aim(target)
        force = self.guidance.step(guide_to, joy_xy, dt, enabled=self.guided and self.teleop)
        t2 = pc()
        self.haptics.set_force(force.fx, force.fy)
        t3 = pc()
        self.joystick = self.haptics.read()
        t4 = pc()
        q = self.controller.step(target, self.joystick, dt, frame.t_ns) if self.teleop \
            else self.hold_q
        # a controller that drives the jaws too gives six angles; else they stay as they are
        # (np.concatenate: np.append's ravel and checks cost four times as much a tick)
        command = q if len(q) > 5 else np.concatenate((q, (self.gripper_rad,)))
        if self.disturb is not None and self.teleop:
            self.arm.command(command + np.concatenate((self.disturb(dt), (0.0,))))
        else:
            self.arm.command(command)
        arm_state = self.arm.state()
        self._q = np.asarray(arm_state.positions, dtype=float)
        t5 = pc()
        t_ns = self.last_t_ns = frame.t_ns
        items = self._messages(t_ns, frame, target, force, command, arm_state) \
            if self._builds else []
        if self.controller.outbox:
            items.extend(self.controller.outbox)
            self.controller.outbox.clear()
        t6 = pc()
        stages = {"capture": (t0 - c0) / 1e3, "detect": (t1 - t0) / 1e3,
                  "guidance": (t2 - t1) / 1e3, "force_write": (t3 - t2) / 1e3,
                  "joystick_read": (t4 - t3) / 1e3, "arm_write": (t5 - t4) / 1e3,
                  "log": (t6 - t5) / 1e3, "view": 0.0}
        tick = Tick(frame, target, force, self.joystick, command, arm_state, stages)
        if self.publish is not None:
            self.publish(tick)
            stages["view"] = (pc() - t6) / 1e3
        if self._builds:
            age_us = max(0.0, (self.clock.now() - frame.t) * 1e6) if not self.clock.virtual \
                else 0.0
            # the computer's cost of the tick: in the file with hardware; in virtual time only
            # in memory (the summary, bench loop), so that the file is what the seed makes of it
            timing: dict[str, Any] = {"frame_seq": frame.seq} if self.clock.virtual else {
                "stages_us": dict(stages), "work_us": tick.work_us, "frame_age_us": age_us,
                "frame_seq": frame.seq}
            items.append(("/loop/timing", t_ns, timing))
        t7 = pc()
        self.log.put(items)
        # the hand-over is the loop's work too (a queue's put with hardware; in virtual time
        # a writer process's: the lazily built messages built here, the frame copied out)
        stages["log"] += (pc() - t7) / 1e3
        for s in STAGES:
            self.stages_us[s].append(stages[s])
        self.work_us.append(tick.work_us)
        self.ticks += 1
        return tick

    def _messages(self, t_ns: int, frame: Frame, target: Target, force: GuidanceForce,
                  command: np.ndarray, arm_state: ArmState) -> list[Item]:
        names = self.arm.joint_names
        joy = self.joystick
        center, half = self.intrinsics.center, self.rig.vision.center_area_px
        state_q = arm_state.positions
        mount = self.mount
        steps = mount.arm.joint_transforms(state_q[:5])
        # built where they are encoded (the writer's thread, or its process from the
        # arguments, for those whose arguments cross for less than they do: writer_process),
        # from what they say now: nothing here changes them after the tick
        items: list[Item] = [
            ("/camera/image", t_ns, Image(frame.image, basis=frame.basis)),
            ("/camera/annotations", t_ns, partial(view_annotations, t_ns,
                                                  *paper_marks(center, half, target))),
            ("/vision/target", t_ns, partial(target_message, target, force.category)),
            ("/guidance/force", t_ns, partial(force_message, force, self.haptics.rendering)),
            ("/joystick/state", t_ns, {"x": joy.x, "y": joy.y, "twist": joy.twist,
                                       "throttle": joy.throttle, "buttons": list(joy.buttons)}),
            ("/arm/command", t_ns, partial(joint_states, t_ns, names, command.tolist())),
            ("/arm/state", t_ns, partial(joint_states, t_ns, names, state_q)),
            ("/tf", t_ns, partial(tf_message, t_ns, steps, mount.arm.links,
                                  mount.rows_in_gripper)),
            ("/scene", t_ns, partial(force_arrow, t_ns, force.fx, force.fy)),
        ]
        if self.truth is not None:
            items.append(("/sim/truth", t_ns, self.truth()))
        if self.last_seq is not None and frame.seq > self.last_seq + 1:
            lost = frame.seq - self.last_seq - 1
            items.append(("/log", t_ns, log_message(t_ns, "warning", f"dropped {lost} frame(s)",
                                                    "camera")))
        self.last_seq = frame.seq
        return items


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


class Disturbance:
    """A slow random disturbance of the arm's joints while a person drives it (each joint an
    Ornstein-Uhlenbeck process, ``std_deg``, 0.3 s), added to what the arm receives and not
    to what is logged as commanded. The person sees the arm off course and corrects it, so
    the recording shows corrections from states a little off the path, which is what a
    learned policy needs when it drives the arm itself (DART: Laskey et al., 2017)."""

    TAU_S = 0.3

    def __init__(self, std_deg: float, seed: int) -> None:
        self.std = math.radians(std_deg)
        self.rng = np.random.default_rng([seed, 0xDA27])
        self.x = np.zeros(5)

    def __call__(self, dt: float) -> np.ndarray:
        a = math.exp(-dt / self.TAU_S)
        self.x = a * self.x + self.std * math.sqrt(1 - a * a) * self.rng.standard_normal(5)
        return self.x
