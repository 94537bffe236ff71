"""Opening a serial port for an arm driver, with a one-line reason when it fails."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from typing import NoReturn

import serial

from hgtool.drivers.base import Device
from hgtool.errors import ArmFault

try:
    import termios
except ImportError:  # pragma: no cover - not on Windows
    termios = None  # type: ignore[assignment]

# What a serial port raises when it fails or vanishes: termios.error (a vanished pty or
# USB adapter, from tcflush and friends) is not an OSError.
PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError) + (
    (termios.error,) if termios is not None else ())


def open_port(port: str, baud: int, timeout_s: float,
              open_serial: Callable[..., serial.Serial] = serial.Serial) -> serial.Serial:
    try:
        return open_serial(port, baudrate=baud, timeout=timeout_s, write_timeout=1.0)
    except PORT_ERRORS as exc:
        errno = getattr(exc, "errno", None)
        reason = os.strerror(errno) if isinstance(errno, int) and errno else str(exc)
        raise ArmFault(f"arm: cannot open {port}: {reason}") from None


class SerialLink(Device):
    """What both arm drivers keep about their port: the lock around writes, and the fault
    that, once set (by any thread), every later call reports. Constructing one touches
    nothing; :meth:`open_link` (from the driver's ``connect``) opens the port."""

    def __init__(self, port: str, baud: int, timeout_s: float,
                 open_serial: Callable[..., serial.Serial] = serial.Serial) -> None:
        self.port_name, self._baud, self._timeout_s = port, baud, timeout_s
        self._open_serial = open_serial
        self.connected = False
        self._closed = False
        self._lock = threading.Lock()
        self.fault: str | None = None

    serial: serial.Serial  # from open_link on

    def open_link(self) -> None:
        if not self.connected:
            self.serial = open_port(self.port_name, self._baud, self._timeout_s, self._open_serial)
            self.connected = True

    def _begin_close(self) -> bool:
        """True the first time a connected link is closed: ``close()`` is safe to call twice,
        and before ``connect()``."""
        if self._closed:
            return False
        self._closed = True
        return self.connected

    def close_link(self) -> None:
        """Close the port, never under a write in progress on another thread (pyserial's
        write on a port closed under it fails with a TypeError, not a SerialException)."""
        with self._lock, contextlib.suppress(*PORT_ERRORS):
            self.serial.close()

    def _write(self, data: bytes) -> None:
        try:
            with self._lock:
                self.serial.write(data)
        except PORT_ERRORS as exc:
            self._fail(f"arm: serial write failed on {self.port_name}: {exc}")

    def _fail(self, message: str) -> NoReturn:
        self.fault = message
        raise ArmFault(message)

    def _check(self) -> None:
        if self.fault:
            raise ArmFault(self.fault)
