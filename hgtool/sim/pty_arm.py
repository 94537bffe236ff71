"""Simulated arm controllers behind a pseudo-terminal: the real protocols, byte for byte.

``P2OSController`` answers like the Pioneer's P2OS / ARCOS controller: the SYNC0/1/2
handshake (SYNC2 with name, class and subclass), OPEN, a standard SIP every 100 ms (which
a driver must skip), ARMINFOpac from the rig's documented joint table, ARMpac (once or
every cycle), ARM_POS clamped to each joint's min/max, ARM_SPEED, ARM_HOME, ARM_PARK,
ARM_STOP, ARM_POWER (motion only when on), ARM_INIT (other arm commands ignored for its
~700 ms), and the ~2 s watchdog that stops the arm when the client falls silent.

``SSC32Controller`` answers like a Lynxmotion SSC-32: group moves ``#ch P… [S…] [T…]`` CR,
``Q`` ('.' done, '+' moving), ``QP ch`` (one byte: pulse width / 10), ``VER``, and ESC.

Both step their servos with :class:`hgtool.sim.servo.ServoBank` on the wall clock. The
Feetech chain of the SO-101 is :mod:`hgtool.sim.pty_feetech`'s.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import select
import threading
import time
import tty
from collections.abc import Callable

from hgtool.drivers import p2os_protocol as p2
from hgtool.joints import deg_to_ticks
from hgtool.rig import Rig
from hgtool.sim.servo import ServoBank

log = logging.getLogger(__name__)

SIP_PERIOD_S = 0.1
WATCHDOG_S = 2.0
STANDARD_SIP = 0x32  # a motor SIP: what every Pioneer sends; the arm driver must skip it
SERVO_MAX_US_S = 3000.0  # a hobby servo unleashed: about 270°/s


class PtyPort:
    """The controller's end of a pseudo-terminal; ``path`` is the device a driver opens."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # keep the slave open: the pty lives while the simulator does
        self.path = os.ttyname(self.slave)

    def read(self, timeout: float) -> bytes:
        ready, _, _ = select.select([self.master], [], [], max(timeout, 0.0))
        if not ready:
            return b""
        try:
            return os.read(self.master, 4096)
        except OSError:
            return b""

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class PtyController:
    """What both simulated controllers share: a pty, servos, a thread, a record of bytes."""

    def __init__(self, rig: Rig, clock: Callable[[], float] = time.monotonic) -> None:
        self.rig = rig
        self.clock = clock
        self.port = PtyPort()
        self.received = bytearray()  # every byte the driver sent, for tests
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.fault_silent = False  # injected fault: stop answering

    @property
    def path(self) -> str:
        return self.port.path

    def start(self) -> PtyController:
        self._thread = threading.Thread(target=self.run, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.port.close()

    def run(self) -> None:
        while not self._stop.is_set():
            data = self.port.read(self.poll_timeout())
            now = self.clock()
            with self.lock:
                self.advance(now)
                if data:
                    self.received += data
                    if not self.fault_silent:
                        self.on_bytes(data, now)
                if not self.fault_silent:
                    self.on_tick(now)

    def poll_timeout(self) -> float:
        return 0.01

    def advance(self, now: float) -> None:
        """Move the servos on to ``now``."""

    def on_bytes(self, data: bytes, now: float) -> None:
        raise NotImplementedError

    def on_tick(self, now: float) -> None:
        pass


class P2OSController(PtyController):
    def __init__(self, rig: Rig, clock: Callable[[], float] = time.monotonic,
                 init_s: float = 0.7, status_first: bool = True) -> None:
        super().__init__(rig, clock)
        joints = rig.arm.joints
        self.home_ticks = [deg_to_ticks(d, j) for d, j in zip(rig.arm.home_deg, joints, strict=False)]
        self.home_ticks.append(joints[5].max)  # the gripper parks open
        self.servos = ServoBank(joints, [j.speed_ms for j in joints], [0.0] * 6, t0=clock())
        for servo, ticks in zip(self.servos.servos, self.home_ticks, strict=True):
            servo.position = servo.target = ticks
        self.reader = p2.PacketReader()
        self.init_s = init_s
        self.status_first = status_first
        self.synced = 0  # SYNC steps seen
        self.open = False
        self.powered = False
        self.parking = False
        self.status_mode = 0
        self.busy_until = 0.0
        self.next_sip = 0.0
        self.last_heard = clock()
        self.commands: list[tuple[int, int | None]] = []  # (command, argument) as decoded

    def advance(self, now: float) -> None:
        self.servos.advance(now)

    def info(self) -> p2.ArmInfo:
        joints = self.rig.arm.joints
        return p2.ArmInfo("hgtool sim arm 1", tuple(
            p2.JointInfo(j.speed_ms, home, j.min, j.center, j.max, j.ticks_per_90)
            for j, home in zip(joints, self.home_ticks, strict=True)))

    def armpac(self) -> bytes:
        s = self.servos
        return p2.encode_armpac(p2.ArmPac(self.powered, True, tuple(s.moving), tuple(s.ticks)),
                                self.status_first)

    def on_bytes(self, data: bytes, now: float) -> None:
        for payload in self.reader.feed(data):
            self.last_heard = now
            self.handle(payload, now)

    def handle(self, payload: bytes, now: float) -> None:
        cmd, arg = payload[0], p2.int_arg(payload)
        self.commands.append((cmd, arg))
        if not self.open:
            if cmd == p2.OPEN and self.synced == 3:  # OPEN and SYNC1 share the number 1
                self.open = True
                self.next_sip = now
            elif cmd in (p2.SYNC0, p2.SYNC1):
                self.synced = cmd + 1
                self.port.write(p2.frame(bytes([cmd])))
            elif cmd == p2.SYNC2:
                self.synced = 3
                self.port.write(p2.frame(b"\x02hgtool-sim\0Pioneer\0p3at\0"))
            return
        if cmd == p2.CLOSE:
            self.open, self.synced, self.status_mode = False, 0, 0
            self.servos.stop()
            return
        if cmd == p2.PULSE:
            return
        if cmd == p2.ARM_INIT:
            self.busy_until = now + self.init_s
            self.servos.stop()
            return
        if now < self.busy_until and p2.ARM_INFO <= cmd <= p2.ARM_GRIPPARK:
            return  # the controller is resetting: arm commands are ignored
        if cmd == p2.ARM_INFO:
            self.port.write(p2.encode_arminfo(self.info()))
        elif cmd == p2.ARM_STATUS:
            self.status_mode = arg or 0
            if arg == 1:
                self.port.write(self.armpac())
        elif cmd == p2.ARM_POWER:
            self.powered = bool(arg)
            if not self.powered:
                self.servos.stop()
        elif cmd == p2.ARM_POS and arg is not None and self.powered:
            joint, ticks = arg >> 8, arg & 0xFF
            if 1 <= joint <= 6:
                self.servos.set_target_ticks(joint - 1, ticks)  # clamped to min/max
        elif cmd == p2.ARM_SPEED and arg is not None:
            joint, speed = arg >> 8, arg & 0xFF
            if 1 <= joint <= 6 and 1 <= speed <= 127:
                self.servos.set_speed_ms(joint - 1, speed)
        elif cmd == p2.ARM_HOME and self.powered:
            for j in range(6) if arg == p2.ALL_JOINTS else [(arg or 1) - 1]:
                self.servos.set_target_ticks(j, self.home_ticks[j])
        elif cmd == p2.ARM_PARK and self.powered:
            for j in range(6):
                self.servos.set_target_ticks(j, self.home_ticks[j])
            self.parking = True
        elif cmd == p2.ARM_STOP:
            self.servos.stop()

    def on_tick(self, now: float) -> None:
        if self.parking and not any(self.servos.moving):
            self.powered, self.parking = False, False
        if not self.open:
            return
        if now - self.last_heard > WATCHDOG_S:  # the client went silent: stop, as P2OS does
            self.servos.stop()
        if now >= self.next_sip:
            self.next_sip += SIP_PERIOD_S
            if self.next_sip < now:
                self.next_sip = now + SIP_PERIOD_S
            self.port.write(p2.frame(bytes([STANDARD_SIP]) + bytes(20)))
            if self.status_mode == 2:
                self.port.write(self.armpac())


_MOVE = re.compile(rb"#\s*(\d+)\s*P\s*(\d+)(?:\s*S\s*(\d+))?")
_TIME = re.compile(rb"T\s*(\d+)")
_QP = re.compile(rb"QP\s*(\d+)")


class SSC32Controller(PtyController):
    """Channels 0-5 carry joints 1-5 and the gripper (by the rig's ``channel`` keys)."""

    def __init__(self, rig: Rig, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(rig, clock)
        self.line = bytearray()
        self.pulse = {}  # channel → (current µs, target µs, µs per second)
        self.last_t = clock()
        self.channels = {j.channel if j.channel is not None else i: i
                         for i, j in enumerate(rig.arm.joints)}
        for ch in self.channels:
            self.pulse[ch] = [1500.0, 1500.0, 0.0]
        self.lines: list[bytes] = []

    def on_bytes(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == 27:  # ESC cancels the command being typed
                self.line.clear()
            elif byte == 13:
                self.lines.append(bytes(self.line))
                self.handle(bytes(self.line), now)
                self.line.clear()
            else:
                self.line.append(byte)

    def handle(self, line: bytes, now: float) -> None:
        text = line.strip().upper()
        if text == b"VER":
            self.port.write(b"SSC32-V2.50USB (hgtool sim)\r")
            return
        if text == b"Q":
            moving = any(abs(c - t) > 0.5 for c, t, _ in self.pulse.values())
            self.port.write(b"+" if moving else b".")
            return
        if text.startswith(b"QP"):
            out = bytes(round(self.pulse.get(int(ch), [0])[0] / 10) & 0xFF
                        for ch in _QP.findall(text))
            self.port.write(out)
            return
        moves = _MOVE.findall(text)
        if not moves:
            return
        group = _TIME.search(text.rsplit(b"#", 1)[-1])
        group_s = int(group.group(1)) / 1000.0 if group else 0.0
        for ch_s, pw_s, speed_s in moves:
            ch, pw = int(ch_s), min(max(int(pw_s), 500), 2500)
            cur = self.pulse.setdefault(ch, [float(pw), float(pw), 0.0])
            # the move takes the longer of its speed (S, µs/s) and the group's time (T)
            duration = max(abs(pw - cur[0]) / int(speed_s) if speed_s else 0.0, group_s)
            cur[1] = float(pw)
            cur[2] = abs(pw - cur[0]) / duration if duration > 0 else SERVO_MAX_US_S

    def advance(self, now: float) -> None:
        dt, self.last_t = now - self.last_t, now
        for cur in self.pulse.values():
            gap = cur[1] - cur[0]
            if abs(gap) <= cur[2] * dt:
                cur[0] = cur[1]
            else:
                cur[0] += cur[2] * dt * (1 if gap > 0 else -1)

    def degrees(self) -> list[float]:
        """The joints' angles now, through the rig's µs calibration."""
        out = [0.0] * 6
        for ch, i in self.channels.items():
            j = self.rig.arm.joints[i]
            out[i] = j.sign * 90.0 * (self.pulse[ch][0] - j.us_center) / j.us_per_90
        return out
