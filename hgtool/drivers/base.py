"""What the loop needs of each device. Real drivers and simulated devices both fit these."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hgtool.arm_model import Vector


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # BGR, H×W×3, uint8
    t_ns: int  # capture time, ns since the Unix epoch (the recording's log time)
    seq: int  # the camera's frame number: gaps are dropped frames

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
    """The force-feedback joystick: the stick's state in, the guidance force out."""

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

    # Optional, read with getattr: ``limits`` (JointLimits, from the arm itself where it can
    # tell) and ``step_rad`` (j1..j5: the finest step each joint can be commanded by).
