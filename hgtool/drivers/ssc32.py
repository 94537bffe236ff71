"""A hobby arm on a Lynxmotion SSC-32 / SSC-32U servo controller, over a serial port.

Moves are group moves, one line for all joints that changed: ``#ch P<µs> S<µs/s> … CR``;
the first move to a channel carries no S (the controller does not know where the servo is
yet). The speed follows the rig's joint speeds. Angles ↔ pulse widths through each joint's
calibration in the rig file (``us_center``, ``us_per_90``, ``sign``, clamped to
``us_min``..``us_max``). The state comes from ``QP`` queries (one byte a channel: the pulse
width / 10), polled on a thread: at 9600 baud one query of six channels takes ~30 ms.

The SSC-32 cannot power the servos down safely (a pulse of 0 lets the arm fall), so
``park`` goes home and holds.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np
import serial

from hgtool.arm_model import JointLimits, Vector
from hgtool.drivers.base import ArmState
from hgtool.drivers.serial_port import PORT_ERRORS, SerialLink
from hgtool.errors import ArmFault, RunFault
from hgtool.rig import ArmCfg, JointCfg

log = logging.getLogger(__name__)

POLL_S = 0.05


def deg_to_us(deg: float, j: JointCfg) -> int:
    us = j.us_center + j.sign * j.us_per_90 * deg / 90.0
    return round(min(max(us, j.us_min), j.us_max))


def us_to_deg(us: float, j: JointCfg) -> float:
    return j.sign * 90.0 * (us - j.us_center) / j.us_per_90


def channels(cfg: ArmCfg) -> list[int]:
    return [j.channel if j.channel is not None else i for i, j in enumerate(cfg.joints)]

POLL_FAILURES: tuple[type[BaseException], ...] = (RunFault, *PORT_ERRORS)


class SSC32Arm(SerialLink):
    joint_names = ("j1", "j2", "j3", "j4", "j5", "gripper")

    def __init__(self, port: str, cfg: ArmCfg, *, baud: int | None = None,
                 speed_scale: float = 1.0,
                 open_serial: Callable[..., serial.Serial] = serial.Serial) -> None:
        """Nothing is opened until :meth:`connect` (or ``with``). An SSC-32 has no power
        switch of its own: servos hold once they are commanded.

        Raises (from ``connect``): ArmFault when the port cannot be opened or no SSC-32
        answers ``VER``."""
        self.cfg, self.timeout_s = cfg, cfg.reply_timeout_s
        self.channels = channels(cfg)
        # the rig's speed (ms per 0.86° tick) as µs per second, scaled
        self.speed_us_s = [
            max(1, round(j.us_per_90 / 90.0 * (90.0 / j.ticks_per_90) * 1000.0 / j.speed_ms
                         * speed_scale)) for j in cfg.joints]
        super().__init__(port, baud or cfg.baud, self.timeout_s, open_serial)
        self._sent: list[int | None] = [None] * 6
        self._us: list[int] | None = None
        self._seen = 0.0
        self.version = ""
        self._stop = threading.Event()
        self._poller = threading.Thread(target=self._poll_loop, name="ssc32-poll", daemon=True)

    def connect(self) -> SSC32Arm:
        """Open the port, ask ``VER``, read every channel's position, start polling."""
        if self.connected:
            return self
        self.open_link()
        self.version = self._query(b"VER\r", until=b"\r").decode("ascii", "replace").strip()
        if not self.version:
            self.close_link()
            self._closed = True
            raise ArmFault(f"arm: no SSC-32 answers on {self.port_name}")
        self._poll_once()
        self._poller.start()
        return self

    def _query(self, data: bytes, size: int = 0, until: bytes = b"") -> bytes:
        with self._lock:
            self.serial.reset_input_buffer()
            self.serial.write(data)
            return self.serial.read_until(until) if until else self.serial.read(size)

    def _poll_once(self) -> None:
        query = b" ".join(b"QP %d" % ch for ch in self.channels) + b"\r"
        reply = self._query(query, size=len(self.channels))
        if len(reply) != len(self.channels):
            raise ArmFault(f"arm: the SSC-32 on {self.port_name} did not answer QP")
        self._us, self._seen = [b * 10 for b in reply], time.monotonic()

    def _poll_loop(self) -> None:
        while not self._stop.wait(POLL_S):
            try:
                self._poll_once()
            except POLL_FAILURES as exc:
                if not self._stop.is_set():
                    self.fault = str(exc) if isinstance(exc, RunFault) else \
                        f"arm: serial port {self.port_name} failed: {exc}"
                return

    def ping(self) -> float:
        """Round trip of one ``Q`` query (seconds), for benchmarks."""
        t0 = time.perf_counter()
        if self._query(b"Q\r", size=1) not in (b".", b"+"):
            raise ArmFault(f"arm: no reply to Q from {self.port_name}")
        return time.perf_counter() - t0

    @property
    def limits(self) -> JointLimits:
        lo, hi = [], []
        for j in self.cfg.joints[:5]:
            a, b = us_to_deg(j.us_min, j), us_to_deg(j.us_max, j)
            lo.append(min(a, b))
            hi.append(max(a, b))
        return JointLimits(np.radians(lo), np.radians(hi))

    @property
    def step_rad(self) -> tuple[float, ...]:
        """One µs of pulse width on each of joints 1-5 (rad), the finest step a move can
        ask for (positions read back with QP are coarser: 10 µs)."""
        return tuple(math.radians(90.0 / j.us_per_90) for j in self.cfg.joints[:5])

    def command(self, positions: Vector) -> None:
        self._check()
        parts = []
        for i, (rad, joint) in enumerate(zip(positions, self.cfg.joints, strict=False)):
            us = deg_to_us(math.degrees(rad), joint)
            if us == self._sent[i]:
                continue
            first = self._sent[i] is None
            parts.append(b"#%d P%d" % (self.channels[i], us) +
                         (b"" if first else b" S%d" % self.speed_us_s[i]))
            self._sent[i] = us
        if parts:
            self._write(b" ".join(parts) + b"\r")

    def state(self) -> ArmState:
        self._check()
        if self._us is None or time.monotonic() - self._seen > self.timeout_s:
            self._fail(f"arm: no answer from the SSC-32 on {self.port_name}")
        us = self._us
        degs = [us_to_deg(u, j) for u, j in zip(us, self.cfg.joints, strict=False)]
        moving = tuple(s is not None and abs(u - s) > 10 for u, s in zip(us, self._sent, strict=False))
        return ArmState(tuple(math.radians(d) for d in degs), moving, True)

    def hold(self) -> None:
        """Command every servo to where it is now."""
        if self._us is None:
            return
        parts = [b"#%d P%d" % (ch, u) for ch, u in zip(self.channels, self._us, strict=False)]
        self._write(b" ".join(parts) + b"\r")
        self._sent = list(self._us)

    def close(self) -> None:
        """Home (``park``/``home``) or hold as the rig file says, stop polling, close the port."""
        if not self._begin_close():
            return
        try:
            if self.fault is None:
                if self.cfg.at_exit in ("home", "park"):
                    home = [*np.radians(self.cfg.home_deg), math.radians(
                        us_to_deg(self.cfg.joints[5].us_max, self.cfg.joints[5]))]
                    self.command(home)
                else:
                    self.hold()
        except RunFault:
            pass
        finally:
            self._stop.set()
            if self._poller.is_alive():
                self._poller.join(timeout=1)
            self.close_link()
