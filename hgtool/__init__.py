"""hgtool: haptically guided teleoperation, and learning manipulation tasks from it.

The names a script needs are here; each is imported when first used, so that
``import hgtool`` (and the command line) stays quick and torch is loaded only by what
needs it::

    import hgtool

    rig = hgtool.load_rig("sim")  # a shipped rig, or the path of your own
    result = hgtool.record(rig, "demo.mcap", trials=5)   # the simulated rig
    rec = hgtool.read_recording("demo.mcap")
    with hgtool.P2OSArm("/dev/ttyUSB0", rig.arm) as arm:  # connects; never powers
        print(arm.limits)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# name → the module that defines it
_API = {
    "Rig": "hgtool.rig",
    "load_rig": "hgtool.rig",
    "Detector": "hgtool.guidance.vision",
    "Target": "hgtool.guidance.vision",
    "DividedForceGuidance": "hgtool.guidance.divided_force",
    "GuidanceForce": "hgtool.guidance.divided_force",
    "GuidanceLaw": "hgtool.guidance.law",
    "P2OSArm": "hgtool.drivers.p2os",
    "SSC32Arm": "hgtool.drivers.ssc32",
    "FeetechArm": "hgtool.drivers.feetech",
    "EvdevHaptics": "hgtool.drivers.evdev_haptics",
    "find_device": "hgtool.drivers.evdev_haptics",
    "open_camera": "hgtool.drivers.camera",
    "McapLog": "hgtool.log.writer",
    "ProcessLog": "hgtool.log.writer_process",
    "Recording": "hgtool.log.reader",
    "read_recording": "hgtool.log.reader",
    "Policy": "hgtool.learn.policy",
    "load_policy": "hgtool.learn.policy",
    "RecordResult": "hgtool.session",
    "record": "hgtool.session",
    "HgtoolError": "hgtool.errors",
    "BadInput": "hgtool.errors",
    "RunFault": "hgtool.errors",
    "DeviceFault": "hgtool.errors",
    "CameraFault": "hgtool.errors",
    "ArmFault": "hgtool.errors",
    "JoystickFault": "hgtool.errors",
    "DiskFault": "hgtool.errors",
}
__all__ = [
    "ArmFault",
    "BadInput",
    "CameraFault",
    "Detector",
    "DeviceFault",
    "DiskFault",
    "DividedForceGuidance",
    "EvdevHaptics",
    "FeetechArm",
    "GuidanceForce",
    "GuidanceLaw",
    "HgtoolError",
    "JoystickFault",
    "McapLog",
    "P2OSArm",
    "Policy",
    "ProcessLog",
    "RecordResult",
    "Recording",
    "Rig",
    "RunFault",
    "SSC32Arm",
    "Target",
    "find_device",
    "load_policy",
    "load_rig",
    "open_camera",
    "read_recording",
    "record",
]

if TYPE_CHECKING:
    from hgtool.drivers.camera import open_camera
    from hgtool.drivers.evdev_haptics import EvdevHaptics, find_device
    from hgtool.drivers.feetech import FeetechArm
    from hgtool.drivers.p2os import P2OSArm
    from hgtool.drivers.ssc32 import SSC32Arm
    from hgtool.errors import (
        ArmFault,
        BadInput,
        CameraFault,
        DeviceFault,
        DiskFault,
        HgtoolError,
        JoystickFault,
        RunFault,
    )
    from hgtool.guidance.divided_force import DividedForceGuidance, GuidanceForce
    from hgtool.guidance.law import GuidanceLaw
    from hgtool.guidance.vision import Detector, Target
    from hgtool.learn.policy import Policy, load_policy
    from hgtool.log.reader import Recording, read_recording
    from hgtool.log.writer import McapLog
    from hgtool.log.writer_process import ProcessLog
    from hgtool.rig import Rig, load_rig
    from hgtool.session import RecordResult, record


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'hgtool' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return [*__all__, "__version__"]
