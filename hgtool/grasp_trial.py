"""A grasp trial's second half (``--task grasp``): once the object is centred, the pick runs
until the jaws' events say it was lifted, the time is up, or the person aborts."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

from hgtool.guidance.vision import Target

if TYPE_CHECKING:
    from hgtool.loop import Tick
    from hgtool.trial_runner import TrialRunner
    from hgtool.trials import TrialSpec


class GraspTrial(Protocol):
    """What a grasp trial needs beyond centring (``--task grasp``): the pick begins once the
    object is centred; the events of the jaws (``grasped``, ``missed``, ``dropped``,
    ``pushed``, ``lifted``: judged by the simulation's truth) with their times; where the
    guidance leads the object from then on (the grasp point)."""

    timeout_s: float

    def begin(self, t: float) -> None: ...

    def end(self) -> None:
        """The trial is over: the person lets go of the pick."""
        ...

    def events(self) -> list[tuple[str, float]]: ...

    def aim(self, target: Target) -> Target: ...


def pick(runner: TrialRunner, spec: TrialSpec, tick: Tick) -> tuple[Tick, str, float]:
    """After centring (``--task grasp``): the person descends, aligns, closes and lifts;
    each event of the jaws goes to ``/trial``. (the last tick, the outcome — lifted,
    timeout or abort —, the time to lift in ms)."""
    assert runner.grasp is not None
    grasp, loop = runner.grasp, runner.loop
    runner.phase = "picking"
    grasp.begin(tick.frame.t)
    loop.aim = grasp.aim  # the guidance now leads the object to the grasp point
    try:
        return until_lifted(runner, spec, tick, runner.trial_t0 + grasp.timeout_s)
    finally:
        loop.aim = None
        grasp.end()


def until_lifted(runner: TrialRunner, spec: TrialSpec, tick: Tick,
                 deadline: float) -> tuple[Tick, str, float]:
    """Run the loop until the jaws' events say lifted, the ``deadline`` (loop time) passes
    or the person aborts, each event going to ``/trial``: what :func:`pick` runs once the
    person picks, and a replay (whose controller does the whole task) from the start."""
    assert runner.grasp is not None
    grasp = runner.grasp
    while True:
        for event, t in grasp.events():
            elapsed = (t - runner.trial_t0) * 1000
            runner.presenter.tell(event)
            if event == "lifted":
                return tick, "lifted", elapsed
            runner.event(round(t * 1e9), spec, event, elapsed)
        if tick.frame.t >= deadline:
            return tick, "timeout", math.nan
        tick, asked = runner.tick_asking()
        if asked == "abort":
            return tick, "abort", math.nan
