"""The loop's sense of time: the wall clock with hardware, virtual time in simulation.

The loop and the simulated devices never call ``time`` themselves: they ask a clock, so a
simulated recording runs as fast as the computer allows, or paced like hardware, with the
same code. Times are seconds since the Unix epoch (log times are those, in ns).
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    virtual: bool

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """Epoch time that never steps backwards (monotonic, anchored to the epoch at start)."""

    virtual = False

    def __init__(self) -> None:
        self._epoch0 = time.time()
        self._mono0 = time.monotonic()

    def now(self) -> float:
        return self._epoch0 + (time.monotonic() - self._mono0)

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)


SIM_EPOCH = 1_767_225_600.0  # 2026-01-01 00:00:00 UTC: where a simulated session's time starts


class VirtualClock:
    """Time that moves only when the loop waits: waiting is instant. A simulated session
    starts it at :data:`SIM_EPOCH` whatever the date, so that its recording is the seed's
    alone, byte for byte (the file's own date says when it was made)."""

    virtual = True

    def __init__(self, start: float | None = None) -> None:
        self._t = float(round(time.time())) if start is None else float(start)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        self._t = max(self._t, t)
