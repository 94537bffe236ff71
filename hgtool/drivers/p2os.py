"""The Pioneer Arm through P2OS / ARCOS, over a serial port (pyserial).

Connecting: SYNC0, SYNC1, SYNC2 (each echoed; SYNC2 answered with the robot's name, class
and subclass), OPEN, then ARM_INIT, ARM_INFO (the arm's own per-joint speed, home, min,
center, max and ticks per 90°: the joint limits and the tick ↔ angle conversion),
ARM_POWER on, ARM_SPEED per joint, and ARM_STATUS continuous (an ARMpac every ~100 ms,
the arm's state). A PULSE every second keeps the controller's watchdog quiet.

A reader thread splits the incoming bytes into packets, skips the packet types it does not
use (the standard SIPs), and resynchronises after garbage. ``command`` sends ARM_POS only
for joints whose tick changed: at 9600 baud a full set every frame would not fit.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import serial

from hgtool.arm_model import JointLimits, Vector
from hgtool.drivers import p2os_protocol as p2
from hgtool.drivers.base import ArmState
from hgtool.drivers.serial_port import PORT_ERRORS, SerialLink
from hgtool.errors import ArmFault, RunFault
from hgtool.joints import deg_to_ticks, limits_deg, tick_rad, ticks_to_deg
from hgtool.rig import ArmCfg

log = logging.getLogger(__name__)

PULSE_S = 1.0


@dataclass(frozen=True)
class TickJoint:
    """A joint's tick conversion: the arm's FLASH values, the sign from the rig file."""

    center: int
    ticks_per_90: int
    min: int
    max: int
    sign: int

# a closed port's read may also raise TypeError (pyserial reading a None handle)
READ_FAILURES: tuple[type[BaseException], ...] = (*PORT_ERRORS, TypeError)


class P2OSArm(SerialLink):
    joint_names = ("j1", "j2", "j3", "j4", "j5", "gripper")

    def __init__(self, port: str, cfg: ArmCfg, *, baud: int | None = None,
                 speed_scale: float = 1.0, power: bool = False,
                 open_serial: Callable[..., serial.Serial] = serial.Serial) -> None:
        """Nothing is opened until :meth:`connect` (or ``with``), which does the handshake
        and reads ARM_INFO; the arm is powered only by :meth:`power_on` (or at connect with
        ``power=True``), so that a plan can be confirmed first. ``speed_scale`` scales the
        joint speeds.

        Raises (from ``connect``): ArmFault when the port cannot be opened or no P2OS
        controller answers."""
        super().__init__(port, baud or cfg.baud, 0.05, open_serial)
        self._power_at_connect, self.cfg, self.speed_scale = power, cfg, speed_scale
        self.timeout_s, self.status_first = cfg.reply_timeout_s, cfg.armpac_status_first
        self._replies: queue.Queue[bytes] = queue.Queue()
        self._state: tuple[float, p2.ArmPac] | None = None
        self.info: p2.ArmInfo | None = None
        self.joints: list[TickJoint] = []
        self.skipped = 0  # packets of types this driver does not use
        self._sent: list[int | None] = [None] * 6
        self.powered = False
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="p2os-reader", daemon=True)
        self._pulse = threading.Thread(target=self._pulse_loop, name="p2os-pulse", daemon=True)

    def connect(self) -> P2OSArm:
        """Open the port, sync, OPEN, ARM_INIT, read ARM_INFO and the first ARMpac."""
        if self.connected:
            return self
        self.open_link()
        self._reader.start()
        try:
            self._connect(self.cfg.init_wait_s)
            if self._power_at_connect:
                self.power_on()
        except BaseException:
            self._shutdown()
            raise
        return self

    # -- link ------------------------------------------------------------------------------

    def _send(self, cmd: int, arg: int | str | None = None) -> None:
        self._write(p2.command(cmd, arg))

    def _read_loop(self) -> None:
        reader = p2.PacketReader()
        while not self._stop.is_set():
            try:
                # one byte (or the timeout), then whatever else has arrived: no added latency
                data = self.serial.read(1)
                if data:
                    data += self.serial.read(self.serial.in_waiting)
            except READ_FAILURES as exc:
                if not self._stop.is_set():
                    self.fault = f"arm: serial port {self.port_name} failed: {exc}"
                return
            for payload in reader.feed(data):
                kind = payload[0]
                if kind == p2.ARMPAC:
                    self._state = (time.monotonic(), p2.parse_armpac(payload, self.status_first))
                elif kind in (p2.SYNC0, p2.SYNC1, p2.SYNC2, p2.ARMINFOPAC):
                    self._replies.put(payload)
                else:
                    self.skipped += 1

    def _await(self, wanted: int, timeout: float) -> bytes | None:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                payload = self._replies.get(timeout=left)
            except queue.Empty:
                return None
            if payload[0] == wanted:
                return payload
        return None

    def _ask(self, cmd: int, wanted: int, tries: int = 3) -> bytes | None:
        """Send ``cmd`` until a ``wanted`` packet comes back (None after ``tries``)."""
        for _ in range(tries):
            self._send(cmd)
            if (reply := self._await(wanted, self.timeout_s)) is not None:
                return reply
        return None

    def _connect(self, init_wait_s: float) -> None:
        for attempt in range(3):
            if all(self._ask(step, step, tries=1) is not None
                   for step in (p2.SYNC0, p2.SYNC1, p2.SYNC2)):
                break
            log.info("P2OS sync failed (attempt %d), retrying", attempt + 1)
        else:
            raise ArmFault(f"arm: no P2OS controller answers on {self.port_name}")
        self._send(p2.OPEN)
        # the controller's watchdog runs from OPEN on: the pulse must go on through every
        # wait that follows (ARM_INIT's reset, ARM_POWER's shaking, the plan's confirmation)
        self._pulse.start()
        self._send(p2.ARM_INIT)
        time.sleep(init_wait_s)  # the controller ignores arm commands while it resets
        reply = self._ask(p2.ARM_INFO, p2.ARMINFOPAC)
        if reply is None:
            raise ArmFault(f"arm: no ARMINFOpac from {self.port_name}")
        self.info, self.joints = read_arminfo(reply, self.cfg, self.port_name)
        self._send(p2.ARM_STATUS, 2)
        deadline = time.monotonic() + self.timeout_s
        while self._state is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._state is None:
            raise ArmFault(f"arm: no ARMpac from {self.port_name}")

    def power_on(self) -> None:
        """ARM_POWER on, then each joint's speed (the rig's, scaled)."""
        self._send(p2.ARM_POWER, 1)
        time.sleep(self.cfg.power_wait_s)  # the arm shakes for a moment after power-on
        for i, joint in enumerate(self.cfg.joints, start=1):
            speed = min(127, max(1, round(joint.speed_ms / max(self.speed_scale, 1e-3))))
            self._send(p2.ARM_SPEED, p2.joint_arg(i, speed))
        self.powered = True

    def _pulse_loop(self) -> None:
        while not self._stop.wait(PULSE_S):
            try:
                self._send(p2.PULSE)
            except RunFault:
                return

    # -- the Arm protocol --------------------------------------------------------------------

    @property
    def limits(self) -> JointLimits:
        """Joints 1-5's limits (rad), from the arm's own ARM_INFO."""
        lo, hi = zip(*(limits_deg(j) for j in self.joints[:5]), strict=True)
        return JointLimits(np.radians(lo), np.radians(hi))

    @property
    def step_rad(self) -> tuple[float, ...]:
        """One tick of each of joints 1-5 (rad), from the arm's own ARM_INFO."""
        return tuple(tick_rad(j) for j in self.joints[:5])

    def command(self, positions: Vector) -> None:
        self._check()
        for i, (rad, joint) in enumerate(zip(positions, self.joints, strict=False)):
            ticks = deg_to_ticks(math.degrees(rad), joint)  # clamped to the arm's min/max
            if ticks != self._sent[i]:
                self._send(p2.ARM_POS, p2.joint_arg(i + 1, ticks))
                self._sent[i] = ticks

    def state(self) -> ArmState:
        self._check()
        assert self._state is not None
        seen, pac = self._state
        if time.monotonic() - seen > self.timeout_s:
            self._fail(f"arm: no status from {self.port_name} for {self.timeout_s:.1f} s")
        return ArmState(tuple(math.radians(ticks_to_deg(t, j)) for t, j in zip(pac.ticks, self.joints,
                                                                                strict=False)),
                        pac.moving, pac.powered)

    def hold(self) -> None:
        self._send(p2.ARM_STOP, p2.ALL_JOINTS)
        self._sent = [None] * 6

    def ping(self) -> float:
        """Round trip of one status request, in seconds (see :func:`status_round_trip`)."""
        return status_round_trip(self)

    def close(self) -> None:
        """Park, stop or go home as the rig file says, stop the status stream, CLOSE."""
        if not self._begin_close():
            return
        try:
            if self.fault is None and self.powered:
                if self.cfg.at_exit == "park":
                    self._send(p2.ARM_PARK)
                elif self.cfg.at_exit == "home":
                    self._send(p2.ARM_HOME, p2.ALL_JOINTS)
                else:
                    self._send(p2.ARM_STOP, p2.ALL_JOINTS)
            if self.fault is None:
                self._send(p2.ARM_STATUS, 0)
                self._send(p2.CLOSE)
        except RunFault:
            pass
        finally:
            self._shutdown()

    def _shutdown(self) -> None:
        self._stop.set()
        for thread in (self._reader, self._pulse):  # they stop within a read timeout
            if thread.is_alive():
                thread.join(timeout=1)
        self.close_link()


def read_arminfo(reply: bytes, cfg: ArmCfg, port: str) -> tuple[p2.ArmInfo, list[TickJoint]]:
    """The arm's own joint table from its ARMINFOpac, with the rig file's signs."""
    info = p2.parse_arminfo(reply)
    if info.version.lower().startswith("no arm") or len(info.joints) < 6:
        raise ArmFault(f"arm: the controller on {port} reports {info.version!r}")
    return info, [TickJoint(j.center, j.ticks_per_90, j.min, j.max, c.sign)
                  for j, c in zip(info.joints, cfg.joints, strict=False)]


def status_round_trip(arm: P2OSArm) -> float:
    """Round trip of one ARM_STATUS(1) → ARMpac, in seconds (for benchmarks). A single
    status request ends the continuous stream, so the stream is asked for again."""
    before = arm._state
    t0 = time.perf_counter()
    arm._send(p2.ARM_STATUS, 1)
    try:
        while arm._state is before:
            if time.perf_counter() - t0 > arm.timeout_s:
                raise ArmFault(f"arm: no reply from {arm.port_name}")
            time.sleep(0.0002)
        return time.perf_counter() - t0
    finally:
        arm._send(p2.ARM_STATUS, 2)
