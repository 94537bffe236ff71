"""The two kinds of failure a command reports, and their exit codes."""

from __future__ import annotations


class HgtoolError(Exception):
    """A failure that the CLI reports as one line, without a traceback."""

    exit_code = 1


class BadInput(HgtoolError):
    """Bad usage or bad input (a rig file, a recording, an option): exit 2."""

    exit_code = 2


class RunFault(HgtoolError):
    """A run-time failure (a device, the disk, an interrupted run): exit 1."""

    exit_code = 1


class DeviceFault(RunFault):
    """A device failed or vanished while in use: exit 1, after the safe ending."""


class CameraFault(DeviceFault):
    """The camera: cannot be opened, stopped delivering frames, or the video ended."""


class ArmFault(DeviceFault):
    """The arm or its controller: no answer, a serial port that failed, a refused state."""


class JoystickFault(DeviceFault):
    """The force-feedback joystick: not found, no force effect, unplugged."""


class DiskFault(DeviceFault):
    """The recording's disk: full, a file-size limit, a failed write."""


def portable(exc: BaseException) -> BaseException:
    """``exc``, or what it says as a RunFault if it cannot cross to another process
    (pickled there and back: the writer's and the replay peers' errors reach the caller)."""
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RunFault(f"{type(exc).__name__}: {exc}")
