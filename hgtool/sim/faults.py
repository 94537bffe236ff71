"""Injected faults for the simulated devices: ``--fault DEVICE@TIME`` (``camera@5s``).

- ``camera``: stops delivering frames (the loop's camera timeout then fires);
- ``arm``: stops answering;
- ``joystick``: unplugged (its force goes with it);
- ``disk``: full (writes fail with ENOSPC).

TIME is seconds from the start of the session, on the session's clock.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from hgtool.errors import BadInput

DEVICES = ("camera", "arm", "joystick", "disk")
_SPEC = re.compile(r"^(?P<device>[a-z]+)@(?P<t>\d+(?:\.\d*)?)s?$")


@dataclass(frozen=True)
class Faults:
    at: dict[str, float] = field(default_factory=dict)

    @classmethod
    def parse(cls, specs: Iterable[str]) -> Faults:
        at: dict[str, float] = {}
        for spec in specs:
            m = _SPEC.match(spec.strip())
            if m is None or m["device"] not in DEVICES:
                raise BadInput(f"--fault {spec!r}: expected DEVICE@SECONDS with DEVICE one of "
                               f"{', '.join(DEVICES)} (e.g. camera@5s)")
            at[m["device"]] = float(m["t"])
        return cls(at)

    def due(self, device: str, elapsed_s: float) -> bool:
        t = self.at.get(device)
        return t is not None and elapsed_s >= t


class SimDisk:
    """A disk that fills up at a given time: writes then fail with ENOSPC, except into space
    that is freed afterwards (``free``). The time comes from ``clock_now``, or, without one,
    from :meth:`advance` (a writer process tells it each message's log time); ``t0`` is
    when it starts counting (default: the clock's now)."""

    def __init__(self, full_at: float | None, clock_now: Callable[[], float] | None = None,
                 t0: float | None = None) -> None:
        self.full_at, self.clock_now, self.spare = full_at, clock_now, 0
        self.t0 = t0 if t0 is not None else clock_now() if clock_now is not None else 0.0
        self.told = self.t0

    def advance(self, t: float) -> None:
        self.told = t

    def now(self) -> float:
        return self.clock_now() if self.clock_now is not None else self.told

    def take(self, size: int) -> None:
        import errno

        if self.full_at is None or self.now() - self.t0 < self.full_at:
            return
        if size > self.spare:
            raise OSError(errno.ENOSPC, "No space left on device (simulated)")
        self.spare -= size

    def free(self, size: int) -> None:
        self.spare += size
