"""The trials of a session, one after another: home, wait for the person, run the trial
until its judge (:class:`hgtool.trials.TrialJudge`) ends it, settle, log its events.

The runner owns nothing: the loop, the arm, the presenter of the trials and the
status line are given to it; :class:`hgtool.session.Session` opens and closes them."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hgtool.clock import Clock
from hgtool.drivers.base import Arm, JoystickState
from hgtool.errors import RunFault
from hgtool.grasp_trial import GraspTrial, pick, until_lifted
from hgtool.guidance.divided_force import GuidanceForce
from hgtool.log.schemas import log_message
from hgtool.loop import Loop, Tick, force_message
from hgtool.presenter import SessionEnded, TrialPresenter
from hgtool.rig import PlaceCfg, Rig
from hgtool.trials import TrialJudge, TrialSpec


@dataclass(frozen=True)
class TrialResult:
    index: int
    place: int
    guidance: bool
    centered: bool
    time_ms: float  # time to centre; NaN when the trial timed out or was aborted
    outcome: str
    lifted: bool | None = None  # --task grasp: picked up and held (None: a centring task)
    time_to_lift_ms: float = math.nan
    reach_ms: float = math.nan  # to the first frame in '□', for a centred trial (≤ time_ms)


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


class StatusLine:
    """The terminal's live line, at most four times a second."""

    def __init__(self, status: StatusFn) -> None:
        self.status = status
        self._due, self._mark = 0.0, (0.0, 0)  # (wall time, frames) last shown

    def show(self, runner: TrialRunner, tick: Tick) -> None:
        now = time.monotonic()
        if now < self._due or runner.spec is None:
            return
        self._due = now + 0.25
        # frames per second of wall time: ~30 when paced, the simulation's speed when not
        mark_t, mark_n = self._mark
        fps = (tick.frame.seq - mark_n) / (now - mark_t) if mark_t else 0.0
        self._mark = (now, tick.frame.seq)
        spec = runner.spec
        self.status(Status(spec.index + 1, len(runner.plan), spec.place + 1, spec.guided,
                           tick.frame.t - runner.t0, fps, runner.dropped_frames(), runner.phase))


class TrialRunner:
    """Runs ``plan`` on ``loop``: each trial's events go to the loop's log, its outcome to
    :attr:`results`. ``steps``: per trial, run exactly that many frames (a replay);
    ``ramp_deg_s``: go home no faster than this; ``deadline``: a wall time (monotonic)
    at which the session ends as if the person had ended it (benchmarks); ``grasp``: a
    grasp trial's pick after centring (:mod:`hgtool.grasp_trial`)."""

    def __init__(self, rig: Rig, loop: Loop, clock: Clock, arm: Arm, presenter: TrialPresenter,
                 plan: Sequence[TrialSpec], places: Sequence[PlaceCfg], home: np.ndarray, *,
                 out: Path, t0: float, steps: Sequence[int] | None = None,
                 ramp_deg_s: float | None = None, deadline: float | None = None,
                 status: StatusFn | None = None, dropped_frames: Callable[[], int] = lambda: 0,
                 grasp: GraspTrial | None = None) -> None:
        self.rig, self.loop, self.clock, self.arm, self.presenter = rig, loop, clock, arm, presenter
        self.plan, self.places, self.home, self.out, self.t0 = plan, places, home, out, t0
        self.steps, self.ramp_deg_s, self.deadline = steps, ramp_deg_s, deadline
        self.dropped_frames, self.grasp = dropped_frames, grasp
        self.results: list[TrialResult] = []
        self.spec: TrialSpec | None = None
        self.started = False  # the trial in ``spec`` has logged its start
        self.phase, self.trial_t0 = "starting", 0.0
        self._line = StatusLine(status) if status is not None else None

    def run(self) -> None:
        """Every trial of the plan; the person ending the session ends it here."""
        try:
            for spec in self.plan:
                self.run_trial(spec)
        except SessionEnded:
            if self.loop.teleop:  # a trial that had begun is aborted
                self.abort_pending_trial(self.loop.event_ns(self.clock.now()))
            self.loop.hold(self.home)

    # -- one tick ---------------------------------------------------------------------------

    def check(self) -> None:
        if self.loop.log.error is not None:
            raise RunFault(f"{self.out}: recording failed: {self.loop.log.error}")

    def tick(self) -> Tick:
        if self.deadline is not None and time.monotonic() >= self.deadline:
            raise SessionEnded  # a benchmark's time is up: end as if the person had
        tick = self.loop.tick()
        self.check()
        if self._line is not None and self.spec is not None:
            self._line.show(self, tick)
        return tick

    def tick_asking(self) -> tuple[Tick, str | None]:
        """One tick of a trial, and what the person asked for with the buttons (an end of
        the session is raised as :class:`SessionEnded`)."""
        tick = self.tick()
        asked = self.presenter.during(tick.joystick)
        if asked == "end":
            raise SessionEnded
        return tick, asked

    # -- the phases of a trial --------------------------------------------------------------

    def go_home(self) -> None:
        """Command home and run the loop (logging, no guidance) until the arm is there; with
        ``ramp_deg_s``, the command itself moves toward home no faster than that."""
        self.phase = "homing"
        tolerance = math.radians(self.rig.trials.home_tolerance_deg)
        deadline = self.clock.now() + self.rig.arm.home_timeout_s
        ramp = self.ramp_deg_s
        start = np.asarray(self.arm.state().positions[:5]) if ramp else self.home
        t0 = self.clock.now()
        if ramp:
            distance = float(np.max(np.abs(self.home - start)))
            deadline += math.degrees(distance) / ramp
        self.loop.hold(start)
        while True:
            if ramp:
                step = math.radians(ramp) * (self.clock.now() - t0)
                self.loop.hold(start + np.clip(self.home - start, -step, step))
            tick = self.tick()
            err = np.abs(np.asarray(tick.arm.positions[:5]) - self.home)
            if (not any(tick.arm.moving[:5]) and np.all(err <= tolerance)) or (
                    tick.frame.t >= deadline):
                return

    def idle_until(self, done: Callable[[JoystickState], bool]) -> None:
        """Run the loop (arm held, no force, logging) until ``done(stick)``."""
        while not done(self.tick().joystick):
            continue

    def run_trial(self, spec: TrialSpec) -> None:
        loop, rig = self.loop, self.rig
        self.spec, self.started = spec, False
        self.go_home()
        self.phase = "waiting for the person"
        self.presenter.prepare(spec.index, len(self.plan), spec.place, self.places[spec.place],
                           self.idle_until)
        steps = self.steps[spec.index] if self.steps else None
        clock = TrialJudge(rig.vision.center_area_px, rig.trials.hold_s,
                           rig.trials.timeout_s if steps is None
                           else (steps - 0.5) / rig.camera.fps,
                           stop_when_centered=steps is None)
        self.phase = "centring"
        # the trial begins with its first frame: everything starts at that time
        tick = loop.tick()
        clock.start(tick.frame.t)
        self.trial_t0 = tick.frame.t
        self.presenter.begin(tick.frame.t, spec.guided)
        loop.start_teleop(self.home, spec.guided)
        loop.log_event(tick.frame.t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                                   "guidance": spec.guided, "event": "start",
                                                   "elapsed_ms": 0.0,
                                                   **({"task": "grasp"} if self.grasp else {})})
        self.started = True
        self.check()
        lift_ms = math.nan
        if self.grasp is not None and steps is not None:  # a replay: its controller picks
            self.grasp.events()  # nothing before the trial counts
            tick, outcome, lift_ms = until_lifted(self, spec, tick,
                                                  self.trial_t0 + (steps - 0.5) / rig.camera.fps)
            centered, time_ms = False, math.nan
        else:
            tick, outcome, time_ms = self.centre(clock, tick)
            centered = outcome == "centered"
        if centered and self.grasp is not None:
            self.event(tick.frame.t_ns, spec, "centered", time_ms)
            self.presenter.tell("centered")
            tick, outcome, lift_ms = pick(self, spec, tick)
        elif centered and steps is None:
            tick = self.settle(tick.frame.t + rig.trials.settle_s, tick)
        self.presenter.end()
        elapsed = lift_ms if outcome == "lifted" else time_ms if outcome == "centered" \
            else clock.elapsed_ms(tick.frame.t)
        self.event(tick.frame.t_ns, spec, outcome, elapsed)
        self.results.append(TrialResult(spec.index, spec.place, spec.guided, centered, time_ms,
                                        outcome, None if self.grasp is None else
                                        outcome == "lifted", lift_ms,
                                        clock.time_to_reach_ms if centered else math.nan))
        loop.hold(self.home)

    def centre(self, clock: TrialJudge, tick: Tick) -> tuple[Tick, str, float]:
        """Run the trial until its judge ends it: (the last tick, the outcome, the time to
        centre in ms)."""
        outcome: str | None = clock.update(tick.frame.t, tick.target)
        while outcome is None:
            tick, asked = self.tick_asking()
            outcome = "abort" if asked == "abort" else clock.update(tick.frame.t, tick.target)
        return tick, outcome, clock.time_to_center_ms if outcome == "centered" else math.nan

    def event(self, t_ns: int, spec: TrialSpec, event: str, elapsed_ms: float) -> None:
        self.loop.log_event(t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                             "guidance": spec.guided, "event": event,
                                             "elapsed_ms": round(elapsed_ms, 3)})

    def settle(self, until: float, tick: Tick) -> Tick:
        """The trial's tail after centring (``trials.settle_s``): the loop runs on as before
        while the person comes to rest; an abort button ends the tail early."""
        self.phase = "settling"
        while tick.frame.t < until - 1e-9:
            tick, asked = self.tick_asking()
            if asked == "abort":
                break
        return tick

    # -- endings ----------------------------------------------------------------------------

    def abort_pending_trial(self, t_ns: int) -> None:
        """The trial under way, if it has not ended yet, ends as aborted."""
        spec = self.spec
        if spec is None or not self.started or len(self.results) != spec.index:
            return  # none under way (a fault while the person was getting ready, say)
        self.results.append(TrialResult(spec.index, spec.place, spec.guided, False, math.nan,
                                        "abort"))
        self.loop.log_event(t_ns, "/trial", {"trial": spec.index, "place": spec.place,
                                             "guidance": spec.guided, "event": "abort",
                                             "elapsed_ms": None})

    def abort(self, t: float, fault: str) -> None:
        t_ns = self.loop.event_ns(t)
        self.abort_pending_trial(t_ns)
        self.loop.log_event(t_ns, "/log", log_message(t_ns, "error", f"session aborted: {fault}"))

    def log_zero_force(self, t: float) -> None:
        """The file shows the force going to zero at the end, whatever ended the run."""
        t_ns = self.loop.event_ns(t)
        off = GuidanceForce(False, 0.0, 0.0, "none", (0.0, 0.0), (0.0, 0.0),
                            self.rig.guidance.sigma)
        self.loop.log_event(t_ns, "/guidance/force",
                            force_message(off, self.loop.haptics.rendering))

    # -- what a person watches --------------------------------------------------------------

    def view_state(self, tick: Tick) -> dict[str, object]:
        """The live view's caption for this tick, and what its page shows beside the image:
        the object's offset from the centre (px; None when not seen) and the force."""
        spec, target = self.spec, tick.target
        return {"trial": spec.index + 1 if spec else 0, "trials": len(self.plan),
                "place": spec.place + 1 if spec else 0, "guided": bool(spec and spec.guided),
                "phase": self.phase, "elapsed_s": tick.frame.t - self.trial_t0,
                "offset_px": [round(target.offset_u, 1), round(target.offset_v, 1)]
                if target.detected else None,
                "force": [round(tick.force.fx, 3), round(tick.force.fy, 3)]}
