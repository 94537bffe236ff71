"""Opening a serial port for an arm driver, with a one-line reason when it fails."""

from __future__ import annotations

import os
from collections.abc import Callable

import serial

from hgtool.errors import RunFault


def open_port(port: str, baud: int, timeout_s: float,
              open_serial: Callable[..., serial.Serial] = serial.Serial) -> serial.Serial:
    try:
        return open_serial(port, baudrate=baud, timeout=timeout_s, write_timeout=1.0)
    except (serial.SerialException, OSError) as exc:
        reason = os.strerror(exc.errno) if getattr(exc, "errno", None) else str(exc)
        raise RunFault(f"arm: cannot open {port}: {reason}") from None
