"""A recording session: the devices wired into the loop, the trials run, everything logged.

This is the one place that assembles a rig. Whatever ends the session — the last trial, an
exception, Ctrl-C, a failed disk — it ends the same way: the force goes to zero, the arm
holds and then does what the rig file says, and the recording is closed as a valid file
(with a ``/trial`` abort event and a ``/log`` entry when something went wrong).
"""

from __future__ import annotations

import logging
import math
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hgtool import __version__
from hgtool.clock import Clock, VirtualClock, WallClock
from hgtool.errors import BadInput, HgtoolError, RunFault
from hgtool.joints import ticks_to_deg
from hgtool.log.schemas import log_message
from hgtool.log.writer import McapLog
from hgtool.loop import Loop, Tick, percentile
from hgtool.rig import Rig
from hgtool.sim.devices import SimArm, SimCamera, SimHaptics
from hgtool.sim.world import SimWorld, home_rad, rig_intrinsics, rig_limits, rig_mount
from hgtool.trials import GuidanceMode, TrialClock, TrialSpec, plan_trials, resolve_places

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


def open_log(path: Path, rig: Rig, opts: RecordOptions, clock: Clock) -> McapLog:
    if path.exists():
        raise BadInput(f"{path}: already exists; choose another --out (nothing was overwritten)")
    if not path.parent.is_dir():
        raise BadInput(f"{path}: folder {path.parent} does not exist")
    metadata = {"version": __version__, "config": rig.to_toml(), "command": opts.command,
                "seed": str(opts.seed)}
    try:
        return McapLog(path, metadata, blocking=clock.virtual)
    except OSError as exc:
        raise BadInput(f"{path}: cannot create the recording: {exc.strerror}") from None


class Session:
    """The simulated rig's recording session (real rigs plug their devices in the same way)."""

    def __init__(self, rig: Rig, opts: RecordOptions, status: StatusFn | None = None) -> None:
        self.rig, self.opts, self.status = rig, opts, status
        self.clock: Clock = WallClock() if opts.realtime else VirtualClock()
        self.intrinsics = rig_intrinsics(rig)
        self.mount = rig_mount(rig)
        self.limits = rig_limits(rig)
        self.places = resolve_places(rig, opts.places, opts.seed, self.intrinsics, self.mount,
                                     self.limits)
        self.plan = plan_trials(opts.trials, len(self.places), opts.guidance)
        self.home = home_rad(rig)
        self.world = SimWorld(rig, opts.seed, self.clock.now())
        self.camera = SimCamera(self.world, self.clock, rig.camera.fps)
        self.haptics = SimHaptics(self.world, self.clock)
        self.arm = SimArm(self.world, self.clock)
        gripper = rig.arm.joints[5]
        self.gripper_rad = math.radians(ticks_to_deg(gripper.max, gripper))  # open
        self.results: list[TrialResult] = []
        self._status_due = 0.0
        self._status_mark = (0.0, 0)  # (wall time, frames) at the last status line
        self._spec: TrialSpec | None = None
        self._phase = "starting"

    def run(self) -> RecordResult:
        wall0 = time.monotonic()
        t0 = self.clock.now()
        log_file = open_log(self.opts.out, self.rig, self.opts, self.clock)
        loop = Loop(self.rig, self.camera, self.haptics, self.arm, self.clock, log_file,
                    self.intrinsics, self.mount, self.limits, self.gripper_rad,
                    truth=self.world.truth)
        fault: str | None = None
        try:
            for spec in self.plan:
                self._run_trial(loop, spec)
        except KeyboardInterrupt:
            fault = "interrupted (Ctrl-C)"
        except HgtoolError as exc:
            fault = str(exc)
        except Exception as exc:  # any bug must still end safely
            log.exception("the loop failed")
            fault = f"unexpected error: {type(exc).__name__}: {exc}"
        finally:
            self._shutdown(loop, log_file, fault)
        work = loop.work_us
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
        t = self.clock.now()
        try:
            self.haptics.set_force(0.0, 0.0)
        finally:
            try:
                self.arm.hold()
            finally:
                if fault is not None:
                    self._abort(loop, t, fault)
                self.haptics.close()
                self.arm.close()
                self.camera.close()
                log_file.close()

    def _abort(self, loop: Loop, t: float, fault: str) -> None:
        t_ns = round(t * 1e9)
        spec = self._spec
        if spec is not None and len(self.results) == spec.index:
            self.results.append(TrialResult(spec.index, spec.place, spec.guided, False,
                                            math.nan, "abort"))
            loop.log_event(t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                            "guidance": spec.guided, "event": "abort",
                                            "elapsed_ms": None})
        loop.log_event(t_ns, "/log", log_message(t_ns, "error", f"session aborted: {fault}"))

    def _check(self, loop: Loop) -> None:
        if loop.log.error is not None:
            raise RunFault(f"{self.opts.out}: recording failed: {loop.log.error}")

    def _tick(self, loop: Loop) -> Tick:
        tick = loop.tick()
        self._check(loop)
        self._report(tick)
        return tick

    def _go_home(self, loop: Loop) -> None:
        """Command home and run the loop (logging, no guidance) until the arm is there."""
        loop.hold(self.home)
        self._phase = "homing"
        tolerance = math.radians(self.rig.trials.home_tolerance_deg)
        deadline = self.clock.now() + self.rig.arm.home_timeout_s
        while True:
            tick = self._tick(loop)
            err = np.abs(np.asarray(tick.arm.positions[:5]) - self.home)
            if (not any(tick.arm.moving[:5]) and np.all(err <= tolerance)) or (
                    tick.frame.t >= deadline):
                return

    def _run_trial(self, loop: Loop, spec: TrialSpec) -> None:
        self._spec = spec
        self._go_home(loop)
        self.world.place_object(self.places[spec.place])
        clock = TrialClock(self.rig.vision.center_area_px, self.rig.trials.hold_s,
                           self.rig.trials.timeout_s)
        self._phase = "centring"
        first = True
        while True:
            if first:
                # the trial begins with its first frame: start everything at that time
                tick = loop.tick()
                t = tick.frame.t
                clock.start(t)
                self.world.operator.start_trial(t, spec.guided)
                loop.start_teleop(self.home, spec.guided)
                loop.log_event(tick.frame.t_ns, "/trial",
                               {"trial": spec.index, "place": spec.place,
                                "guidance": spec.guided, "event": "start", "elapsed_ms": 0.0})
                self._check(loop)
                first = False
                outcome = clock.update(t, tick.target)
            else:
                tick = self._tick(loop)
                outcome = clock.update(tick.frame.t, tick.target)
            if outcome is not None:
                break
        t = tick.frame.t
        self.world.operator.end_trial()
        centered = outcome == "centered"
        time_ms = clock.time_to_center_ms if centered else math.nan
        loop.log_event(tick.frame.t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                                   "guidance": spec.guided, "event": outcome,
                                     "elapsed_ms": round(time_ms if centered
                                                         else clock.elapsed_ms(t), 3)})
        self.results.append(TrialResult(spec.index, spec.place, spec.guided, centered, time_ms,
                                        outcome))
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
                           tick.frame.t - self.camera.t0, fps, self.camera.dropped_frames,
                           self._phase))
