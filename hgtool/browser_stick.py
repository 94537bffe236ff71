"""The stick of a person at a browser: the live view's page sends the keyboard (arrow keys
or WASD, space to start, X to abort, Q to end; for ``--task grasp`` R/F up and down, Z/C
turn the jaws, G grip) or a gamepad (the browser's Gamepad API: left stick, the right one
for turn and height, button A to start, B to abort, X grip) about 30 times a second, and this device hands
the newest to the loop. There is no force to render on a keyboard: the guidance is shown
as the view's arrow. An input that stops arriving (the tab closed, the network gone) is a
released stick after ``STALE_S``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from hgtool.drivers.base import Device, JoystickState
from hgtool.errors import BadInput
from hgtool.rig import JoystickCfg

STALE_S = 0.3  # no update for this long: the stick is let go
MAX_BUTTONS = 8


class BrowserStick(Device):
    """The Haptics of a browser operator (see the module's docs); thread-safe."""

    rendering = "none"  # a keyboard feels nothing: the page's arrow shows the force

    def __init__(self, cfg: JoystickCfg, clock: Callable[[], float] = time.monotonic,
                 grip_button: str = "BTN_TOP") -> None:
        self.cfg, self.clock = cfg, clock
        self.buttons = {"start": cfg.start_button, "abort": cfg.abort_button,
                        "end": cfg.end_button, "grip": grip_button}
        self._lock = threading.Lock()
        self._state = JoystickState()
        self._at = -math.inf
        self.force = (0.0, 0.0)  # what the guidance asks for (shown on the page, not felt)
        self.updates = 0

    def update(self, message: Any) -> None:
        """One message from the page: ``{"x": -1..1, "y": -1..1, "twist": -1..1,
        "throttle": -1..1, "buttons": ["start", ...]}`` (twist and throttle may be left out).

        Raises:
            BadInput: anything else (the handler answers 400)."""
        if not isinstance(message, dict):
            raise BadInput("expected a JSON object")
        axes = []
        for key in ("x", "y", "twist", "throttle"):
            v = message.get(key, 0.0)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise BadInput(f"{key}: expected a number in -1..1")
            axes.append(max(-1.0, min(1.0, float(v))))
        names = message.get("buttons", [])
        if not isinstance(names, list) or len(names) > MAX_BUTTONS or \
                not all(isinstance(n, str) and n in self.buttons for n in names):
            raise BadInput(f"buttons: expected a list of {', '.join(self.buttons)}")
        state = JoystickState(axes[0], axes[1], axes[2], axes[3],
                              buttons=tuple(self.buttons[n] for n in names))
        with self._lock:
            self._state, self._at = state, self.clock()
            self.updates += 1

    def read(self) -> JoystickState:
        with self._lock:
            if self.clock() - self._at > STALE_S:
                return JoystickState()
            return self._state

    def set_force(self, fx: float, fy: float) -> None:
        self.force = (fx, fy)

    def close(self) -> None:
        self.force = (0.0, 0.0)
