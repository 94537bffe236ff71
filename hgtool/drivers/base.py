"""What the loop needs of each device. Real drivers and simulated devices both fit these.

The contract: a device is constructed from its configuration without touching anything;
``connect()`` (or ``with``) opens it; an arm is powered only by ``power_on()``, after the
plan is confirmed; ``close()`` ends it safely and may be called twice; a failure while in
use is a :class:`hgtool.errors.DeviceFault` (``CameraFault``, ``ArmFault``,
``JoystickFault``, ``DiskFault``). Optional abilities are protocols of their own
(:class:`HasLimits`, :class:`HasServoStep`, :class:`Powered`), checked with ``isinstance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import TracebackType
from typing import NamedTuple, Protocol, TypeVar, runtime_checkable

import numpy as np

from hgtool.arm_model import JointLimits, Vector
from hgtool.pinhole import Box


def deadzone(value: float, width: float) -> float:
    """A stick axis with its dead centre removed: 0 within ±``width``, then rescaled so
    that full deflection is still ±1."""
    if abs(value) <= width:
        return 0.0
    return math.copysign((abs(value) - width) / (1.0 - width), value)


_D = TypeVar("_D", bound="Device")


class Device:
    """``with`` for any device: ``__enter__`` connects (a no-op for devices that are open
    from construction), ``__exit__`` closes, whatever happened in the block."""

    def connect(self: _D) -> _D:
        return self

    def close(self) -> None:
        pass

    def __enter__(self: _D) -> _D:
        return self.connect()

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class FrameBasis(NamedTuple):
    """How a frame was made: frame ``which`` of ``bank`` with the box ``x0, y0, x1, y1``
    drawn over it (the simulated camera's, whose table looks the same from every pose).
    A writer in another process given the bank once is handed only the box's pixels.
    (A named tuple: one is made every frame, in a quarter of a frozen dataclass's time.)"""

    bank: np.ndarray  # N×H×W×3, uint8; not to be changed
    which: int
    box: Box  # the region drawn over the bank's frame


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # BGR, H×W×3, uint8
    t_ns: int  # capture time, ns since the Unix epoch (the recording's log time)
    seq: int  # the camera's frame number: gaps are dropped frames
    basis: FrameBasis | None = None  # what it was made from, where a camera knows (read-only)

    @property
    def t(self) -> float:
        """Capture time in seconds on the loop's clock."""
        return self.t_ns / 1e9


@dataclass(frozen=True)
class JoystickState:
    """Axes normalised to −1..1: x right, y forward (away from the person)."""

    x: float = 0.0
    y: float = 0.0
    twist: float = 0.0
    throttle: float = 0.0
    buttons: tuple[str, ...] = ()


@dataclass(frozen=True)
class ArmState:
    positions: tuple[float, ...]  # rad, j1..j5 then the gripper
    moving: tuple[bool, ...] = field(default=())
    powered: bool = True


class Camera(Protocol):
    width: int
    height: int

    def read(self) -> Frame:
        """The next frame (blocks until it is there)."""
        ...

    @property
    def dropped_frames(self) -> int: ...

    def close(self) -> None: ...


class Haptics(Protocol):
    """The force-feedback joystick: the stick's state in, the guidance force out.
    ``rendering``: how the force reaches the hand (``constant``: a directed force;
    ``rumble``: its magnitude only; ``none``: not at all, the live view's arrow shows it)."""

    rendering: str

    def set_force(self, fx: float, fy: float) -> None:
        """The force to render, as fractions (−1..1) of the device's maximum."""
        ...

    def read(self) -> JoystickState: ...

    def close(self) -> None:
        """Zero the force and release the device."""
        ...


class Arm(Protocol):
    @property
    def joint_names(self) -> tuple[str, ...]: ...

    def command(self, positions: Vector) -> None:
        """Move toward joint positions (rad, j1..j5 and the gripper) at the servo speed."""
        ...

    def state(self) -> ArmState: ...

    def hold(self) -> None:
        """Stop every joint where it is."""
        ...

    def close(self) -> None:
        """End the session as the rig file says (park, stop or home), then release."""
        ...



@runtime_checkable
class HasLimits(Protocol):
    """An arm that tells its own joint limits (P2OS: ARM_INFO)."""

    @property
    def limits(self) -> JointLimits: ...


@runtime_checkable
class HasServoStep(Protocol):
    """An arm that tells the finest step each of j1..j5 can be commanded by (rad)."""

    @property
    def step_rad(self) -> tuple[float, ...]: ...


@runtime_checkable
class Powered(Protocol):
    """An arm whose motors are powered apart from connecting (after the plan is confirmed)."""

    powered: bool

    def power_on(self) -> None: ...
