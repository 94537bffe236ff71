"""A recording session: the devices wired into the loop, the trials run, everything logged.

This is the one place that assembles a rig. Whatever ends the session — the last trial, an
exception, Ctrl-C, a failed disk — it ends the same way: the force goes to zero, the arm
holds and then does what the rig file says, and the recording is closed as a valid file
(with a ``/trial`` abort event and a ``/log`` entry when something went wrong).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hgtool import __version__, devices, signals
from hgtool.affinity import cores_apart
from hgtool.clock import SIM_EPOCH, Clock, VirtualClock, WallClock
from hgtool.drivers.base import HasLimits, HasServoStep, Powered
from hgtool.errors import BadInput, HgtoolError
from hgtool.geometry import home_rad, rig_intrinsics, rig_limits, rig_mount
from hgtool.guidance.grasp_mapping import GraspMapping
from hgtool.guidance.law import make_law, provenance
from hgtool.joints import servo_params, ticks_to_deg
from hgtool.log import files
from hgtool.log.writer import McapLog, RunLog
from hgtool.log.writer_process import ProcessLog
from hgtool.log.writer_start import WriterDidNotStart, WriterProcess
from hgtool.loop import Disturbance, Loop, Teleop, Tick, percentile
from hgtool.record_options import RecordOptions
from hgtool.rig import PlaceCfg, Rig
from hgtool.sim.faults import Faults, SimDisk
from hgtool.sim.world import SimWorld
from hgtool.trial_runner import StatusFn, TrialResult, TrialRunner
from hgtool.trials import plan_trials, resolve_places

if TYPE_CHECKING:  # imported when used: the view and the Foxglove stream are optional
    from hgtool.log.foxglove_live import FoxgloveLive
    from hgtool.sim.grasp_task import Grasping
    from hgtool.view import LiveView

log = logging.getLogger(__name__)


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
    # for benchmarks and replays (not in the JSON): the writer thread's time per tick's
    # batch (µs: "encode", "write", "mirror"), the loop's per stage and tick (µs; a
    # simulated run's file does not hold them) and the controller that drove the trials
    writer_us: dict[str, list[float]] = field(default_factory=dict, repr=False)
    stages_us: dict[str, list[float]] = field(default_factory=dict, repr=False)
    controller: Any = field(default=None, repr=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "frames": self.frames,
            "dropped_frames": self.dropped_frames,
            "duration_s": round(self.duration_s, 3),
            "trials": [
                {"index": t.index, "place": t.place, "guidance": t.guidance,
                 "centered": t.centered, "time_ms": _round(t.time_ms, 1),
                 "reach_ms": _round(t.reach_ms, 1),
                 **({} if t.lifted is None else
                    {"lifted": t.lifted, "time_to_lift_ms": _round(t.time_to_lift_ms, 1)})}
                for t in self.trials
            ],
            "work_ms": {"p50": _round(self.work_ms_p50, 4), "p99": _round(self.work_ms_p99, 4)},
            "dropped_messages": self.dropped_messages,
            "wall_s": round(self.wall_s, 3),
        }


def _round(x: float, digits: int) -> float | None:
    return None if math.isnan(x) else round(x, digits)


def check_out(path: Path) -> None:
    files.check_new(path, forceable=False)


def log_metadata(rig: Rig, opts: RecordOptions,
                 arm_step: Sequence[float] | None = None) -> dict[str, str]:
    """What a recording says of itself: the version, the rig file, the command, the seed, and
    the arm's finest step per joint (``joint_step_rad``, where the arm tells it)."""
    metadata = {"version": __version__, "config": rig.to_toml(), "command": opts.command,
                "seed": str(opts.seed)}
    if opts.guidance_law is not None:
        metadata["guidance_law"] = provenance(opts.guidance_law)
    if arm_step is not None:
        metadata["joint_step_rad"] = json.dumps([float(s) for s in arm_step])
    return metadata


def by_writer_process(opts: RecordOptions, clock: Clock) -> bool:
    """Whether the recording is written by a process of its own: in virtual time, unless
    the Foxglove stream reads it as it is written (or the caller said not to)."""
    return clock.virtual and opts.writer_process and opts.foxglove_port is None


def open_log(path: Path, rig: Rig, opts: RecordOptions, clock: Clock,
             disk_full_at: float | None = None,
             arm_step: Sequence[float] | None = None,
             writer: WriterProcess | None = None) -> McapLog | ProcessLog:
    """The recording, with its metadata (:func:`log_metadata`): written by a process of its
    own (:class:`ProcessLog`, through ``writer`` if one was started ahead) where
    :func:`by_writer_process`; else (with hardware) by a thread that never makes the loop
    wait (:class:`McapLog`). ``disk_full_at``: a simulated disk that fills that many
    seconds in (``--fault disk@``)."""
    check_out(path)
    metadata = log_metadata(rig, opts, arm_step)
    try:
        if by_writer_process(opts, clock):
            try:  # the simulated disk told the time by the writer, from the messages' log times
                return ProcessLog(path, metadata, disk=None if disk_full_at is None else
                                  SimDisk(disk_full_at, t0=clock.now()), process=writer)
            except WriterDidNotStart as exc:
                log.warning("%s: a writer thread takes its place", exc)
        disk = None if disk_full_at is None else SimDisk(disk_full_at, clock.now)
        return McapLog(path, metadata, blocking=clock.virtual, disk=disk)
    except OSError as exc:
        raise BadInput(f"{path}: cannot create the recording: {exc.strerror}") from None


@dataclass(frozen=True)
class Hooks:
    """What a session other than a recording (a replay) brings: its controller and presenter,
    its own places and trial lengths, and a gate before the arm is powered."""

    controller: Callable[[Session], Any] | None = None  # replaces the person's teleoperation
    presenter: Callable[[Session], Any] | None = None  # replaces the presenter the devices imply
    places: list[PlaceCfg] | None = None
    steps: list[int] | None = None  # per trial: run exactly this many frames
    confirm: Callable[[Any], bool] | None = None  # given the session (arm open, limits read): go on?
    # what the run logs to instead of the MCAP file: given the file's name and metadata
    # (a dry run that only its caller reads: hgtool.log.memory.MemoryLog)
    log: Callable[[Path, dict[str, str]], RunLog] | None = None


class NotConfirmed(Exception):
    """The person declined the plan: nothing moved."""


class Session:
    """A recording session on the simulated rig, optionally with a real arm driver.
    ``writer``: a writer process started ahead (``hgtool record`` starts one before it
    imports this module), the caller's to close; the run writes through it, or closes it
    at once if it writes on a thread."""

    def __init__(self, rig: Rig, opts: RecordOptions, status: StatusFn | None = None,
                 hooks: Hooks = Hooks(), writer: WriterProcess | None = None) -> None:
        self.rig, self.opts, self.status, self.hooks = rig, opts, status, hooks
        self.writer = writer
        self.faults = Faults.parse(opts.faults)
        self.sources = devices.device_sources(rig, opts)
        real = sorted(d for d in self.faults.at if d != "disk" and self.sources.get(d) != "sim")
        if real:  # nothing can make a real device fail on cue: say so, do not ignore it
            raise BadInput(f"--fault {real[0]}@…: the {real[0]} is a real device "
                           f"({self.sources[real[0]]}); faults are injected into simulated ones")
        # real devices live in wall time, and so must the session with any of them
        simulated = all(v == "sim" for v in self.sources.values())
        self.clock: Clock = VirtualClock(SIM_EPOCH) if simulated and not opts.realtime \
            else WallClock()
        self.intrinsics = rig_intrinsics(rig)
        self.mount = rig_mount(rig)
        self.home = home_rad(rig)
        gripper = servo_params(rig.arm)[5]
        self.gripper_rad = math.radians(ticks_to_deg(gripper.max, gripper))  # open
        self._t0 = 0.0  # when the session began, on its clock
        self.view: LiveView | None = None
        self.foxglove: FoxgloveLive | None = None  # the live stream to the Foxglove app

    def _grasping(self) -> Grasping | None:
        """--task grasp: the jaws in the simulated world (lifting is judged by its truth)."""
        if self.opts.task != "grasp":
            return None
        if self.world is None or self.sources["camera"] != "sim":
            raise BadInput("--task grasp: runs on the simulated rig for now (whether the object "
                           "was lifted is judged by the simulation's truth): add --sim")
        return self.world.enable_grasp()

    def grasp_mapping(self) -> GraspMapping:
        """The stick with the grasp's extra axes (throttle, twist, grip button), on this
        session's arm: for the person (``--task grasp``) or a controller that picks."""
        assert self.world is not None and self.world.grasp is not None
        g = self.world.grasp
        return GraspMapping(self.rig.mapping, self.rig.grasp, self.mount, self.limits,
                            (g.closed_rad, g.open_rad), self.rig.sim.table_z_m,
                            self.rig.grasp.grip_button)

    def run(self) -> RecordResult:
        wall0 = time.monotonic()
        if self.hooks.log is None:  # a run kept in memory writes no file: out only names it
            check_out(self.opts.out)
        # a writer's interpreter (0.2–0.3 s of imports) starts before the world, if not ahead
        writer = None
        if self.hooks.log is None and by_writer_process(self.opts, self.clock):
            writer = self.writer
            if writer is None:  # one that cannot start: open_log tries again, and says so
                with contextlib.suppress(WriterDidNotStart):  # as a thread takes over
                    writer = WriterProcess()
        elif self.writer is not None:  # started ahead for a run that writes on a thread
            self.writer.close()
        try:
            with cores_apart(writer.proc.pid) if writer is not None else contextlib.nullcontext():
                return self._run(wall0, writer)
        finally:
            if writer is not None and writer is not self.writer:
                writer.close()  # the recording's is closed by then; one never used ends here

    def _run(self, wall0: float, writer: WriterProcess | None) -> RecordResult:
        guidance = make_law(self.opts.guidance_law, self.rig)  # before anything is opened
        t0 = self._t0 = self.clock.now()
        # the simulated world, only where some device is simulated
        self.world = SimWorld(self.rig, self.opts.seed, t0) \
            if "sim" in self.sources.values() else None
        grasping = self._grasping()
        self.arm = devices.open_arm(self.rig, self.opts, self.sources['arm'], self.world,
                                    self.clock, self.faults, gated=self.hooks.confirm is not None)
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
            self.camera, self.haptics, self.presenter = devices.open_camera_and_stick(
                self.rig, self.opts, self.sources, self.world, self.clock, self.faults)
            if self.hooks.presenter is not None:
                self.presenter = self.hooks.presenter(self)
            opened += [self.camera, self.haptics]
            # the view before the recording: a busy port must not leave an empty file behind
            self.view = devices.open_view(self.rig, self.opts, self.sources, self.intrinsics.center,
                                          self.haptics)
            self.foxglove = devices.open_foxglove(self.opts)
            step = self.arm.step_rad if isinstance(self.arm, HasServoStep) else None
            log_file: RunLog = self.hooks.log(self.opts.out, log_metadata(self.rig, self.opts, step)) \
                if self.hooks.log is not None else \
                open_log(self.opts.out, self.rig, self.opts, self.clock,
                         self.faults.at.get("disk"), step, writer)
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
        view, runner = self.view, None

        def publish(tick: Tick) -> None:  # the live view's caption comes from the runner
            assert view is not None and runner is not None
            view.publish(tick.frame, tick.target, tick.force, tick.joystick,
                         runner.view_state(tick))

        noise = self.opts.command_noise_deg
        loop = Loop(self.rig, self.camera, self.haptics, self.arm, self.clock, log_file,
                    self.intrinsics, self.mount, self.limits, self.gripper_rad,
                    truth=self.world.truth if self.world and self.sources["camera"] == "sim"
                    else None,
                    guidance=guidance,
                    controller=self.hooks.controller(self) if self.hooks.controller else
                    Teleop(self.grasp_mapping()) if grasping is not None else None,
                    publish=publish if view is not None else None,
                    disturb=Disturbance(noise, self.opts.seed) if noise > 0 else None)
        self.loop = loop
        runner = self.runner = TrialRunner(
            self.rig, loop, self.clock, self.arm, self.presenter, self.plan, self.places, self.home,
            out=self.opts.out, t0=t0, steps=self.hooks.steps, ramp_deg_s=self.opts.ramp_deg_s,
            # a benchmark's window starts once everything is open, not with the set-up
            deadline=None if self.opts.stop_after_s is None
            else time.monotonic() + self.opts.stop_after_s, status=self.status,
            dropped_frames=lambda: self.camera.dropped_frames, grasp=grasping)
        fault: str | None = None
        try:
            runner.run()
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
        result = RecordResult(
            out=self.opts.out, trials=runner.results, frames=loop.ticks,
            dropped_frames=self.camera.dropped_frames, dropped_messages=log_file.dropped,
            duration_s=self.clock.now() - t0, wall_s=time.monotonic() - wall0,
            work_ms_p50=percentile(work, 50) / 1e3, work_ms_p99=percentile(work, 99) / 1e3,
            fault=fault, writer_us={"encode": log_file.encode_us, "write": log_file.write_us,
                                    "mirror": log_file.mirror_us},
            stages_us=loop.stages_us, controller=loop.controller,
        )
        if log_file.error is not None and fault is None:
            result.fault = f"{self.opts.out}: recording failed: {log_file.error}"
        return result

    def _shutdown(self, loop: Loop, log_file: RunLog, fault: str | None) -> None:
        """Force to zero, arm held, then the rig file's ending; each step runs even if an
        earlier one fails (a device may be the reason we are here)."""
        t = self.clock.now()
        steps = [("zero the force", lambda: self.haptics.set_force(0.0, 0.0)),
                 ("log the zeroed force", lambda: self.runner.log_zero_force(t)),
                 ("hold the arm", self.arm.hold)]
        if fault is not None:
            steps.append(("log the abort", lambda: self.runner.abort(t, fault)))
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
