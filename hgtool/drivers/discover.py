"""What is plugged in: cameras, input devices (axes, force feedback), serial ports.

What a person needs to fill in a rig file. Each list is empty where there is nothing (or
where the platform has no such devices: input devices need Linux's evdev).
"""

from __future__ import annotations

import glob
import logging
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SIDEWINDER_FF2 = (0x045E, 0x001B)


def cameras() -> list[dict[str, Any]]:
    out = []
    for node in sorted(glob.glob("/dev/video*")):
        name_file = Path("/sys/class/video4linux") / Path(node).name / "name"
        try:
            name = name_file.read_text().strip()
        except OSError:
            name = ""
        out.append({"path": node, "name": name})
    return out


def describe_input(dev: Any, ecodes: Any) -> dict[str, Any]:
    """An evdev device: identity, axes with their ranges, buttons, force-feedback effects."""
    caps = dev.capabilities(absinfo=True)
    axes = []
    for code, info in caps.get(ecodes.EV_ABS, []):
        name = ecodes.ABS.get(code, str(code))
        axes.append({"code": name if isinstance(name, str) else name[0], "min": info.min,
                     "max": info.max, "flat": info.flat, "fuzz": info.fuzz})
    ff = []
    for code in caps.get(ecodes.EV_FF, []):
        name = ecodes.FF.get(code, str(code))
        ff.append(name if isinstance(name, str) else name[0])
    ident = (dev.info.vendor, dev.info.product)
    return {"path": dev.path, "name": dev.name, "vendor": f"{ident[0]:04x}",
            "product": f"{ident[1]:04x}", "axes": axes,
            "buttons": len(caps.get(ecodes.EV_KEY, [])), "force_feedback": ff,
            "sidewinder_ff2": ident == SIDEWINDER_FF2, "constant_force": "FF_CONSTANT" in ff,
            "rumble": "FF_RUMBLE" in ff}


def input_devices() -> list[dict[str, Any]]:
    try:
        import evdev
        from evdev import ecodes
    except ImportError:
        return []
    out = []
    for path in evdev.list_devices():
        try:
            dev = evdev.InputDevice(path)
        except OSError as exc:
            out.append({"path": path, "error": exc.strerror})
            continue
        try:
            out.append(describe_input(dev, ecodes))
        finally:
            dev.close()
    return out


def serial_ports() -> list[dict[str, Any]]:
    from serial.tools import list_ports

    return [{"path": p.device, "description": p.description, "hwid": p.hwid,
             "vid": f"{p.vid:04x}" if p.vid is not None else None,
             "pid": f"{p.pid:04x}" if p.pid is not None else None}
            for p in sorted(list_ports.comports(), key=lambda p: p.device)]


def discover() -> dict[str, list[dict[str, Any]]]:
    return {"cameras": cameras(), "input_devices": input_devices(), "serial_ports": serial_ports()}
