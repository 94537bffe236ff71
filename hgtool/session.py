"""A recording session: the devices wired into the loop, the trials run, everything logged.

This is the one place that assembles a rig. Whatever ends the session — the last trial, an
exception, Ctrl-C, a failed disk — it ends the same way: the force goes to zero, the arm
holds and then does what the rig file says, and the recording is closed as a valid file
(with a ``/trial`` abort event and a ``/log`` entry when something went wrong).
"""

from __future__ import annotations

import json
import logging
import math
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hgtool import __version__, signals
from hgtool.clock import Clock, VirtualClock, WallClock
from hgtool.drivers.base import Arm, Camera, Haptics, HasLimits, HasServoStep, JoystickState, Powered
from hgtool.errors import BadInput, HgtoolError, RunFault
from hgtool.geometry import home_rad, rig_intrinsics, rig_limits, rig_mount
from hgtool.guidance.divided_force import GuidanceForce
from hgtool.joints import ticks_to_deg
from hgtool.log import files
from hgtool.log.schemas import log_message
from hgtool.log.writer import McapLog
from hgtool.loop import Loop, Tick, force_message, percentile
from hgtool.rig import PlaceCfg, Rig
from hgtool.sim.devices import SimArm, SimCamera, SimHaptics
from hgtool.sim.faults import Faults, SimDisk
from hgtool.sim.world import SimWorld
from hgtool.stage import HumanStage, SessionEnded, SimStage, Stage
from hgtool.trials import GuidanceMode, TrialClock, TrialSpec, plan_trials, resolve_places

if TYPE_CHECKING:  # imported when used: the view and the Foxglove stream are optional
    from hgtool.log.foxglove_live import FoxgloveLive
    from hgtool.view import LiveView

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecordOptions:
    out: Path
    trials: int = 20
    places: int | None = None
    guidance: GuidanceMode = "on"
    seed: int = 0
    realtime: bool = False
    command: str = field(default_factory=lambda: shlex.join(["hgtool", *sys.argv[1:]]))
    sim: bool = True  # simulate every device not named below (False: the rig file's devices)
    camera: str | None = None  # overrides the rig file: device index, /dev/videoN or a file
    joystick: str | None = None  # overrides the rig file: auto or /dev/input/eventN
    arm_port: str | None = None  # a real arm driver on this port (with sim: a pty simulator)
    arm_protocol: str | None = None  # p2os or ssc32 (default: the rig file's)
    baud: int | None = None
    faults: tuple[str, ...] = ()
    say: Callable[[str], None] | None = None  # how the session talks to a person
    stop_after_s: float | None = None  # end the session after this much wall time (benchmarks)
    speed: float = 1.0  # scales the real arm's joint speeds (replay runs slower)
    ramp_deg_s: float | None = None  # move to the start pose no faster than this
    view: bool | None = None  # the live view in the browser (None: on with any real device)
    command_noise_deg: float = 0.0  # disturb the arm's commands during trials (see Disturbance)
    view_host: str = "127.0.0.1"
    view_port: int = 8090  # 0: any free port
    foxglove_port: int | None = None  # stream the topics live to the Foxglove app (0: any port)
    foxglove_host: str = "127.0.0.1"


@dataclass(frozen=True)
class TrialResult:
    index: int
    place: int
    guidance: bool
    centered: bool
    time_ms: float  # time to centre; NaN when the trial timed out or was aborted
    outcome: str


@dataclass
class RecordResult:
    out: Path
    trials: list[TrialResult]
    frames: int
    dropped_frames: int
    dropped_messages: int
    duration_s: float  # on the loop's clock (virtual in a simulated run)
    wall_s: float
    work_ms_p50: float
    work_ms_p99: float
    fault: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "frames": self.frames,
            "dropped_frames": self.dropped_frames,
            "duration_s": round(self.duration_s, 3),
            "trials": [
                {"index": t.index, "place": t.place, "guidance": t.guidance,
                 "centered": t.centered, "time_ms": _round(t.time_ms, 1)}
                for t in self.trials
            ],
            "work_ms": {"p50": _round(self.work_ms_p50, 4), "p99": _round(self.work_ms_p99, 4)},
            "dropped_messages": self.dropped_messages,
            "wall_s": round(self.wall_s, 3),
        }


def _round(x: float, digits: int) -> float | None:
    return None if math.isnan(x) else round(x, digits)


@dataclass(frozen=True)
class Status:
    """What the terminal's live line shows."""

    trial: int
    trials: int
    place: int
    guided: bool
    elapsed_s: float
    fps: float
    dropped_frames: int
    phase: str


StatusFn = Callable[[Status], None]


def check_out(path: Path) -> None:
    files.check_new(path, forceable=False)


def open_log(path: Path, rig: Rig, opts: RecordOptions, clock: Clock, disk: Any = None,
             arm_step: Sequence[float] | None = None) -> McapLog:
    """The recording, with its metadata: the version, the rig file, the command, the seed,
    and the arm's finest step per joint (``joint_step_rad``, where the arm tells it)."""
    check_out(path)
    metadata = {"version": __version__, "config": rig.to_toml(), "command": opts.command,
                "seed": str(opts.seed)}
    if arm_step is not None:
        metadata["joint_step_rad"] = json.dumps([float(s) for s in arm_step])
    try:
        return McapLog(path, metadata, blocking=clock.virtual, disk=disk)
    except OSError as exc:
        raise BadInput(f"{path}: cannot create the recording: {exc.strerror}") from None


def device_sources(rig: Rig, opts: RecordOptions) -> dict[str, str]:
    """Each device's source: command-line options first, then (without --sim) the rig file;
    with --sim, whatever the command line does not name is simulated."""
    camera = opts.camera or ("sim" if opts.sim else rig.camera.source)
    joystick = opts.joystick or ("sim" if opts.sim else rig.joystick.device)
    if opts.arm_port is not None:
        arm = opts.arm_protocol or rig.arm.protocol
        if arm == "sim":
            raise BadInput("--arm-port: say which protocol with --arm-protocol p2os|ssc32")
    else:
        arm = "sim" if opts.sim else rig.arm.protocol
        if arm != "sim" and not rig.arm.port:
            raise BadInput(f"[arm] port: the {arm} arm needs a serial port (or --arm-port)")
    if arm not in ("sim", "p2os", "ssc32"):
        raise BadInput(f"--arm-protocol: expected p2os or ssc32, got {arm!r}")
    if joystick == "sim" and camera != "sim":
        raise BadInput("the simulated person (joystick \"sim\") watches the simulated camera: "
                       "give a real joystick with a real camera")
    return {"camera": camera, "joystick": joystick, "arm": arm}


@dataclass(frozen=True)
class Hooks:
    """What a session other than a recording (a replay) brings: its controller and stage,
    its own places and trial lengths, and a gate before the arm is powered."""

    controller: Callable[[Session], Any] | None = None  # replaces the person's teleoperation
    stage: Callable[[Session], Any] | None = None  # replaces the stage the devices imply
    places: list[PlaceCfg] | None = None
    steps: list[int] | None = None  # per trial: run exactly this many frames
    confirm: Callable[[Any], bool] | None = None  # given the arm (limits read): go on?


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


class NotConfirmed(Exception):
    """The person declined the plan: nothing moved."""


class Session:
    """A recording session on the simulated rig, optionally with a real arm driver."""

    def __init__(self, rig: Rig, opts: RecordOptions, status: StatusFn | None = None,
                 hooks: Hooks = Hooks()) -> None:
        self.rig, self.opts, self.status, self.hooks = rig, opts, status, hooks
        self.faults = Faults.parse(opts.faults)
        self.sources = device_sources(rig, opts)
        real = sorted(d for d in self.faults.at if d != "disk" and self.sources.get(d) != "sim")
        if real:  # nothing can make a real device fail on cue: say so, do not ignore it
            raise BadInput(f"--fault {real[0]}@…: the {real[0]} is a real device "
                           f"({self.sources[real[0]]}); faults are injected into simulated ones")
        # real devices live in wall time, and so must the session with any of them
        simulated = all(v == "sim" for v in self.sources.values())
        self.clock: Clock = VirtualClock() if simulated and not opts.realtime else WallClock()
        self.intrinsics = rig_intrinsics(rig)
        self.mount = rig_mount(rig)
        self.home = home_rad(rig)
        gripper = rig.arm.joints[5]
        self.gripper_rad = math.radians(ticks_to_deg(gripper.max, gripper))  # open
        self.results: list[TrialResult] = []
        self._status_due = 0.0
        self._status_mark = (0.0, 0)  # (wall time, frames) at the last status line
        self._spec: TrialSpec | None = None
        self._started = False  # the trial in _spec has logged its start
        self._phase = "starting"
        self._trial_t0 = 0.0
        self._t0 = 0.0  # when the session began, on its clock
        self.view: LiveView | None = None
        self.foxglove: FoxgloveLive | None = None  # the live stream to the Foxglove app

    def _open_arm(self) -> Arm:
        rig, kind = self.rig, self.sources["arm"]
        if kind == "sim":
            return SimArm(self.world, self.clock, self.faults)
        port = self.opts.arm_port or rig.arm.port
        gated = self.hooks.confirm is not None
        if kind == "p2os":
            from hgtool.drivers.p2os import P2OSArm

            arm: Arm = P2OSArm(port, rig.arm, baud=self.opts.baud, speed_scale=self.opts.speed,
                               power=not gated).connect()
        else:
            from hgtool.drivers.ssc32 import SSC32Arm

            arm = SSC32Arm(port, rig.arm, baud=self.opts.baud,
                           speed_scale=self.opts.speed).connect()
        # a simulated camera sees the arm where the real driver reports it
        self.world.arm_source = lambda: arm.state().positions
        return arm

    def _open_devices(self) -> None:
        """Camera, joystick and arm as chosen, and who presents the trials."""
        rig, src = self.rig, self.sources
        if src["camera"] == "sim":
            self.camera: Camera = SimCamera(self.world, self.clock, rig.camera.fps, self.faults,
                                            rig.camera.timeout_s)
        else:
            from hgtool.drivers.camera import open_camera

            self.camera = open_camera(src["camera"], rig.camera.width, rig.camera.height,
                                      rig.camera.fps, rig.camera.timeout_s, self.clock)
        try:
            if src["joystick"] == "sim":
                self.haptics: Haptics = SimHaptics(self.world, self.clock, self.faults)
                self.stage: Stage = SimStage(self.world)
            else:
                from hgtool.drivers.evdev_haptics import EvdevHaptics, find_device

                self.haptics = EvdevHaptics(find_device(src["joystick"]), rig.joystick)
                world = self.world if src["camera"] == "sim" else None
                self.stage = HumanStage(rig.joystick, self.opts.say or log.warning, world)
        except BaseException:
            self.camera.close()
            raise

    def _open_view(self) -> LiveView | None:
        on = self.opts.view
        if on is None:
            on = any(v != "sim" for v in self.sources.values())
        if not on:
            return None
        from hgtool.view import LiveView

        try:
            view = LiveView(self.opts.view_host, self.opts.view_port, self.intrinsics.center,
                            self.rig.vision.center_area_px, self.rig.camera.fps)
        except OSError as exc:
            raise BadInput(f"--view-port {self.opts.view_port}: cannot serve the live view: "
                           f"{exc.strerror}") from None
        (self.opts.say or log.warning)(f"live view: {view.url}")
        return view

    def _open_foxglove(self) -> FoxgloveLive | None:
        if self.opts.foxglove_port is None:
            return None
        from hgtool.log.foxglove_live import FoxgloveLive

        live = FoxgloveLive(self.opts.foxglove_host, self.opts.foxglove_port)
        (self.opts.say or log.warning)(
            f"Foxglove: {live.url} (in the app: Open connection, Foxglove WebSocket)")
        return live

    def run(self) -> RecordResult:
        wall0 = time.monotonic()
        self._deadline = None if self.opts.stop_after_s is None else wall0 + self.opts.stop_after_s
        check_out(self.opts.out)
        t0 = self._t0 = self.clock.now()
        self.world = SimWorld(self.rig, self.opts.seed, t0)
        self.arm = self._open_arm()
        self.limits = self.arm.limits if isinstance(self.arm, HasLimits) else rig_limits(self.rig)
        opened: list[Any] = [self.arm]
        try:
            if self.hooks.confirm is not None:
                if not self.hooks.confirm(self):
                    raise NotConfirmed
                if isinstance(self.arm, Powered) and not self.arm.powered:  # it waits for it
                    self.arm.power_on()
            self.places = self.hooks.places or resolve_places(
                self.rig, self.opts.places, self.opts.seed, self.intrinsics, self.mount,
                self.limits)
            self.plan = plan_trials(self.opts.trials, len(self.places), self.opts.guidance)
            self._open_devices()
            if self.hooks.stage is not None:
                self.stage = self.hooks.stage(self)
            opened += [self.camera, self.haptics]
            # the view before the recording: a busy port must not leave an empty file behind
            self.view = self._open_view()
            self.foxglove = self._open_foxglove()
            disk = SimDisk(self.faults.at.get("disk"), self.clock.now) if "disk" in \
                self.faults.at else None
            log_file = open_log(self.opts.out, self.rig, self.opts, self.clock, disk,
                                self.arm.step_rad if isinstance(self.arm, HasServoStep) else None)
        except BaseException:
            with signals.deferred(self.opts.say):
                for device in reversed(opened):
                    device.close()
                for stream in (self.view, self.foxglove):
                    if stream is not None:
                        stream.close()
            raise
        if self.foxglove is not None:
            log_file.mirror = self.foxglove.publish
        loop = Loop(self.rig, self.camera, self.haptics, self.arm, self.clock, log_file,
                    self.intrinsics, self.mount, self.limits, self.gripper_rad,
                    truth=self.world.truth if self.sources["camera"] == "sim" else None)
        self.loop = loop
        if self.view is not None:
            loop.publish = self._publish
        if self.hooks.controller is not None:
            loop.controller = self.hooks.controller(self)
        if self.opts.command_noise_deg > 0:
            loop.disturb = Disturbance(self.opts.command_noise_deg, self.opts.seed)
        fault: str | None = None
        try:
            for spec in self.plan:
                self._run_trial(loop, spec)
        except SessionEnded:
            self._end_by_person(loop)
        except KeyboardInterrupt:
            fault = signals.reason()
        except HgtoolError as exc:
            fault = str(exc)
        except Exception as exc:  # any bug must still end safely
            log.exception("the loop failed")
            fault = f"unexpected error: {type(exc).__name__}: {exc}"
        finally:
            self._shutdown(loop, log_file, fault)
        work = loop.work_us
        self.loop, self.log_file = loop, log_file  # for benchmarks to read their timings
        result = RecordResult(
            out=self.opts.out, trials=self.results, frames=loop.ticks,
            dropped_frames=self.camera.dropped_frames, dropped_messages=log_file.dropped,
            duration_s=self.clock.now() - t0, wall_s=time.monotonic() - wall0,
            work_ms_p50=percentile(work, 50) / 1e3, work_ms_p99=percentile(work, 99) / 1e3,
            fault=fault,
        )
        if log_file.error is not None and fault is None:
            result.fault = f"{self.opts.out}: recording failed: {log_file.error}"
        return result

    def _shutdown(self, loop: Loop, log_file: McapLog, fault: str | None) -> None:
        """Force to zero, arm held, then the rig file's ending; each step runs even if an
        earlier one fails (a device may be the reason we are here)."""
        t = self.clock.now()
        steps = [("zero the force", lambda: self.haptics.set_force(0.0, 0.0)),
                 ("log the zeroed force", lambda: self._log_zero_force(loop, t)),
                 ("hold the arm", self.arm.hold)]
        if fault is not None:
            steps.append(("log the abort", lambda: self._abort(loop, t, fault)))
        if self.view is not None:
            steps.append(("close the live view", self.view.close))
        steps += [("release the joystick", self.haptics.close),
                  ("end the arm's session", self.arm.close),
                  ("close the camera", self.camera.close),
                  ("close the recording", log_file.close)]
        if self.foxglove is not None:  # after the recording: it streams the last messages too
            steps.append(("stop the Foxglove stream", self.foxglove.close))
        interrupted = False
        with signals.deferred(self.opts.say):  # a second Ctrl-C: the safe ending first
            for what, step in steps:
                try:
                    step()
                except KeyboardInterrupt:  # raised by a step itself: the rest still run
                    interrupted = True
                except Exception as exc:
                    log.warning("shutdown: could not %s: %s", what, exc)
        if interrupted:
            raise KeyboardInterrupt

    def _log_zero_force(self, loop: Loop, t: float) -> None:
        """The file shows the force going to zero at the end, whatever ended the run."""
        t_ns = round(t * 1e9)
        off = GuidanceForce(False, 0.0, 0.0, "none", (0.0, 0.0), (0.0, 0.0),
                            self.rig.guidance.sigma)
        loop.log_event(t_ns, "/guidance/force", force_message(off))

    def _abort_pending_trial(self, loop: Loop, t_ns: int) -> None:
        """The trial under way, if it has not ended yet, ends as aborted."""
        spec = self._spec
        if spec is None or not self._started or len(self.results) != spec.index:
            return  # none under way (a fault while the person was getting ready, say)
        self.results.append(TrialResult(spec.index, spec.place, spec.guided, False, math.nan,
                                        "abort"))
        loop.log_event(t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                        "guidance": spec.guided, "event": "abort",
                                        "elapsed_ms": None})

    def _abort(self, loop: Loop, t: float, fault: str) -> None:
        t_ns = round(t * 1e9)
        self._abort_pending_trial(loop, t_ns)
        loop.log_event(t_ns, "/log", log_message(t_ns, "error", f"session aborted: {fault}"))

    def _check(self, loop: Loop) -> None:
        if loop.log.error is not None:
            raise RunFault(f"{self.opts.out}: recording failed: {loop.log.error}")

    def _tick(self, loop: Loop) -> Tick:
        if self._deadline is not None and time.monotonic() >= self._deadline:
            raise SessionEnded  # a benchmark's time is up: end as if the person had
        tick = loop.tick()
        self._check(loop)
        self._report(tick)
        return tick

    def _publish(self, tick: Tick) -> None:
        """Hand the tick to the live view (inside the loop's timed work: its cost shows)."""
        spec = self._spec
        assert self.view is not None  # set as the loop's publisher only with a view
        self.view.publish(tick.frame, tick.target, tick.force, tick.joystick, {
            "trial": spec.index + 1 if spec else 0, "trials": len(self.plan),
            "place": spec.place + 1 if spec else 0, "guided": bool(spec and spec.guided),
            "phase": self._phase, "elapsed_s": tick.frame.t - self._trial_t0})

    def _go_home(self, loop: Loop) -> None:
        """Command home and run the loop (logging, no guidance) until the arm is there; with
        ``ramp_deg_s``, the command itself moves toward home no faster than that."""
        self._phase = "homing"
        tolerance = math.radians(self.rig.trials.home_tolerance_deg)
        deadline = self.clock.now() + self.rig.arm.home_timeout_s
        ramp = self.opts.ramp_deg_s
        start = np.asarray(self.arm.state().positions[:5]) if ramp else self.home
        t0 = self.clock.now()
        if ramp:
            distance = float(np.max(np.abs(self.home - start)))
            deadline += math.degrees(distance) / ramp
        loop.hold(start)
        while True:
            if ramp:
                step = math.radians(ramp) * (self.clock.now() - t0)
                loop.hold(start + np.clip(self.home - start, -step, step))
            tick = self._tick(loop)
            err = np.abs(np.asarray(tick.arm.positions[:5]) - self.home)
            if (not any(tick.arm.moving[:5]) and np.all(err <= tolerance)) or (
                    tick.frame.t >= deadline):
                return

    def _idle_until(self, loop: Loop, done: Callable[[JoystickState], bool]) -> None:
        """Run the loop (arm held, no force, logging) until ``done(stick)``."""
        while not done(self._tick(loop).joystick):
            pass

    def _run_trial(self, loop: Loop, spec: TrialSpec) -> None:
        self._spec, self._started = spec, False
        self._go_home(loop)
        self._phase = "waiting for the person"
        self.stage.prepare(spec.index, len(self.plan), spec.place, self.places[spec.place],
                           lambda done: self._idle_until(loop, done))
        steps = self.hooks.steps[spec.index] if self.hooks.steps else None
        clock = TrialClock(self.rig.vision.center_area_px, self.rig.trials.hold_s,
                           self.rig.trials.timeout_s if steps is None
                           else (steps - 0.5) / self.rig.camera.fps,
                           stop_when_centred=steps is None)
        self._phase = "centring"
        # the trial begins with its first frame: everything starts at that time
        tick = loop.tick()
        clock.start(tick.frame.t)
        self._trial_t0 = tick.frame.t
        self.stage.begin(tick.frame.t, spec.guided)
        loop.start_teleop(self.home, spec.guided)
        loop.log_event(tick.frame.t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                                   "guidance": spec.guided, "event": "start",
                                                   "elapsed_ms": 0.0})
        self._started = True
        self._check(loop)
        outcome: str | None = clock.update(tick.frame.t, tick.target)
        while outcome is None:
            tick, asked = self._tick_asking(loop)
            outcome = "abort" if asked == "abort" else clock.update(tick.frame.t, tick.target)
        centered = outcome == "centered"
        time_ms = clock.time_to_center_ms if centered else math.nan
        if centered and steps is None:
            tick = self._settle(loop, tick.frame.t + self.rig.trials.settle_s, tick)
        self.stage.end()
        elapsed = time_ms if centered else clock.elapsed_ms(tick.frame.t)
        loop.log_event(tick.frame.t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                                   "guidance": spec.guided, "event": outcome,
                                                   "elapsed_ms": round(elapsed, 3)})
        self.results.append(TrialResult(spec.index, spec.place, spec.guided, centered, time_ms,
                                        outcome))
        loop.hold(self.home)

    def _settle(self, loop: Loop, until: float, tick: Tick) -> Tick:
        """The trial's tail after centring (``trials.settle_s``): the loop runs on as before
        while the person comes to rest; an abort button ends the tail early."""
        self._phase = "settling"
        while tick.frame.t < until - 1e-9:
            tick, asked = self._tick_asking(loop)
            if asked == "abort":
                break
        return tick

    def _tick_asking(self, loop: Loop) -> tuple[Tick, str | None]:
        """One tick of a trial, and what the person asked for with the buttons (an end of
        the session is raised as :class:`SessionEnded`)."""
        tick = self._tick(loop)
        asked = self.stage.during(tick.joystick)
        if asked == "end":
            raise SessionEnded
        return tick, asked

    def _end_by_person(self, loop: Loop) -> None:
        """The person ended the session: a trial that had begun is aborted."""
        if loop.teleop:
            self._abort_pending_trial(loop, round(self.clock.now() * 1e9))
        loop.hold(self.home)

    def _report(self, tick: Tick) -> None:
        if self.status is None or self._spec is None:
            return
        now = time.monotonic()
        if now < self._status_due:
            return
        self._status_due = now + 0.25
        # frames per second of wall time: ~30 when paced, the simulation's speed when not
        mark_t, mark_n = self._status_mark
        fps = (tick.frame.seq - mark_n) / (now - mark_t) if mark_t else 0.0
        self._status_mark = (now, tick.frame.seq)
        spec = self._spec
        self.status(Status(spec.index + 1, len(self.plan), spec.place + 1, spec.guided,
                           tick.frame.t - self._t0, fps, self.camera.dropped_frames,
                           self._phase))


def record(rig: Rig | None = None, out: Path | str = "hgtool.mcap", *, trials: int = 20,
           seed: int = 0, **options: Any) -> RecordResult:
    """Record guided teleoperation trials, as ``hgtool record`` does.

    Args:
        rig: the rig (``load_rig``); None: the simulated rig.
        out: the MCAP file to write; it must not exist.
        trials: how many trials.
        seed: the simulation's seed.
        **options: any other :class:`RecordOptions` field (``sim=False`` for the rig
            file's devices, ``guidance="alternate"``, ``faults=("camera@5s",)``, ...).

    Returns:
        The session's result: each trial's outcome, the loop's timings, and the fault
        that ended it, if one did (the recording is complete either way).

    Raises:
        BadInput: a bad option, or ``out`` exists or cannot be written.
    """
    opts = RecordOptions(out=Path(out), trials=trials, seed=seed,
                         command=options.pop("command", "hgtool.record()"), **options)
    return Session(rig or Rig(), opts).run()
