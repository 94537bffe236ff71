"""Who presents each trial: the simulated person, or a real one.

Between trials the loop keeps running (camera, log, arm held at home, no force). A presenter
sets up the next trial (the object at its place), says when it begins, and, during the
trial, may ask to abort it or to end the session (buttons on a real stick).
"""

from __future__ import annotations

import select
import sys
from collections.abc import Callable
from typing import Protocol

from hgtool.drivers.base import JoystickState
from hgtool.rig import JoystickCfg, PlaceCfg
from hgtool.sim.world import SimWorld


class SessionEnded(Exception):
    """The person ended the session (a button, or end of input)."""


class TrialPresenter(Protocol):
    def prepare(self, index: int, total: int, place_index: int, place: PlaceCfg,
                wait: Callable[[Callable[[JoystickState], bool]], None]) -> None:
        """Set up the trial; ``wait(done)`` runs idle loop ticks until ``done(stick)``."""
        ...

    def begin(self, t: float, guided: bool) -> None: ...

    def during(self, stick: JoystickState) -> str | None:
        """``abort`` (this trial) or ``end`` (the session), or None to go on."""
        ...

    def tell(self, event: str) -> None:
        """A grasp trial's phase changed (``centered``, ``grasped``, ``missed``, ...)."""
        ...

    def end(self) -> None: ...


class SimPresenter:
    """The simulated rig: the object is put at its place, the simulated person acts."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def prepare(self, index, total, place_index, place, wait) -> None:
        self.world.place_object(place)

    def begin(self, t: float, guided: bool) -> None:
        self.world.operator.start_trial(t)  # the person knows only what the force tells

    def during(self, stick: JoystickState) -> str | None:
        return None

    def tell(self, event: str) -> None:
        pass  # the simulated person sees and feels for themself

    def end(self) -> None:
        self.world.operator.end_trial()


def enter_pressed() -> bool:
    """Enter on the terminal, without blocking (False when there is no terminal)."""
    if not sys.stdin or not sys.stdin.isatty():
        return False
    ready, _, _ = select.select([sys.stdin], [], [], 0)
    if ready:
        if not sys.stdin.readline():
            raise SessionEnded
        return True
    return False


# what a person at a real stick is told as a grasp trial goes on
PHASES = {
    "centered": "centred: bring it between the jaws, square them (twist), go down "
                "(throttle), then {grip} to grip",
    "grasped": "gripped: lift it (throttle up) and hold it",
    "missed": "missed: {grip} to open, rise, and try again",
    "pushed": "a finger pushed it: find it again",
    "dropped": "it slipped out: {grip} to open, rise, and try again",
}


class HumanPresenter:
    """A person at a real stick: told where to put the object, starts each trial with the
    start button (or Enter); the abort button ends the trial, the end button the session.
    With a simulated camera the object is placed in the simulation instead."""

    def __init__(self, cfg: JoystickCfg, say: Callable[[str], None], world: SimWorld | None = None,
                 enter: Callable[[], bool] = enter_pressed, start_label: str | None = None,
                 grip_label: str = "the grip button") -> None:
        self.cfg, self.say, self.world, self.enter = cfg, say, world, enter
        self.grip_label = grip_label
        self.start_label = start_label or cfg.start_button  # what the person is told to press
        self._armed = False

    def _pressed(self, stick: JoystickState, button: str) -> bool:
        return button in stick.buttons

    def prepare(self, index, total, place_index, place, wait) -> None:
        if self.world is not None:
            self.world.place_object(place)
            where = "the object is in place"
        else:
            where = (f"put the object at place {place_index + 1} (x {place.x_m:.3f} m, "
                     f"y {place.y_m:.3f} m)")
        self.say(f"trial {index + 1}/{total}: {where}; press {self.start_label} or "
                 "Enter to start")
        # a press must begin after the prompt: a button still held from before does not count
        released = {"ok": False}

        def ready(stick: JoystickState) -> bool:
            if self._pressed(stick, self.cfg.end_button):
                raise SessionEnded
            down = self._pressed(stick, self.cfg.start_button)
            if not down:
                released["ok"] = True
            return (released["ok"] and down) or self.enter()

        wait(ready)

    def begin(self, t: float, guided: bool) -> None:
        self.say("go: centre the object" + (" (guided)" if guided else ""))

    def during(self, stick: JoystickState) -> str | None:
        if self._pressed(stick, self.cfg.end_button):
            return "end"
        if self._pressed(stick, self.cfg.abort_button):
            return "abort"
        return None

    def tell(self, event: str) -> None:
        line = PHASES.get(event)
        if line is not None:
            self.say(line.format(grip=self.grip_label))

    def end(self) -> None:
        pass
