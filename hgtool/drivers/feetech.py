"""A chain of Feetech STS3215 serial-bus servos (the SO-100/SO-101 arm) over pyserial.

Our own code over pyserial rather than Feetech's SDK: the SDK's packet handler is a thin
layer over the same serial calls, and hgtool needs what it does not give — a driver that
constructs without touching the port, typed faults, sign-magnitude positions, and the
same safety gates as the other arms. The packets are :mod:`feetech_protocol`'s.

- ``connect()`` pings every servo (ids from the rig file's joints, 1–6 by default), reads
  each one's model number and its own Min/Max_Position_Limit, and the present positions;
  torque is left as it is (off, on a freshly powered arm).
- ``power_on()`` (after the plan is confirmed) sets each goal to where the servo stands,
  caps the gripper's torque (``gripper_torque_limit``, read back), and only then enables
  torque, so nothing jumps and jaws closed on an object do not stall at full current.
- ``command()`` sync-writes goal positions, each clamped to that servo's own limits;
  ``state()`` sync-reads the present ones.
- ``close()`` goes to the rest pose (the rig's home; ``at_exit = "stop"`` holds where it
  is), then keeps or releases torque as ``torque_at_exit`` says — an SO-101 without torque
  falls under gravity.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import serial

from hgtool.arm_model import JointLimits, Vector
from hgtool.drivers import feetech_protocol as ft
from hgtool.drivers.base import ArmState
from hgtool.drivers.serial_port import PORT_ERRORS, SerialLink
from hgtool.errors import ArmFault
from hgtool.rig import ArmCfg, JointCfg

log = logging.getLogger(__name__)

STEP_RAD = 2 * math.pi / ft.STEPS_PER_TURN
MOVING_STEPS = 10  # a servo this far from its goal is still moving


def servo_ids(cfg: ArmCfg) -> list[int]:
    return [j.servo_id if j.servo_id is not None else i + 1 for i, j in enumerate(cfg.joints)]


def steps_to_rad(steps: int, joint: JointCfg) -> float:
    return joint.sign * (steps - joint.steps_center) * STEP_RAD


def rad_to_steps(rad: float, joint: JointCfg) -> int:
    return round(joint.steps_center + joint.sign * rad / STEP_RAD)


class FeetechArm(SerialLink):
    joint_names = ("j1", "j2", "j3", "j4", "j5", "gripper")

    def __init__(self, port: str, cfg: ArmCfg, *, baud: int | None = None,
                 speed_scale: float = 1.0, power: bool = False,
                 open_serial: Callable[..., serial.Serial] = serial.Serial) -> None:
        """Nothing is opened until :meth:`connect` (or ``with``); torque is enabled only by
        :meth:`power_on` (or at connect with ``power=True``).

        Raises (from ``connect``): ArmFault when the port cannot be opened or a servo does
        not answer."""
        super().__init__(port, baud or cfg.baud, cfg.reply_timeout_s, open_serial)
        self.cfg, self.timeout_s, self._power_at_connect = cfg, cfg.reply_timeout_s, power
        self.ids = servo_ids(cfg)
        self.speed_scale = speed_scale
        self.models: list[int] = []
        self.step_limits: list[tuple[int, int]] = []
        self._present: list[int] = []
        self._goal: list[int] | None = None
        self.powered = False
        self.gripper_torque: int | None = None  # per mille, as the gripper servo reads it

    # -- link ----------------------------------------------------------------------------

    def _ask(self, data: bytes, replies: int) -> list[tuple[int, int, bytes]]:
        """Send one packet and collect ``replies`` status packets (ArmFault if they do not
        all come within the reply timeout)."""
        reader = ft.PacketReader()
        got: list[tuple[int, int, bytes]] = []
        with self._lock:
            try:
                self.serial.reset_input_buffer()
                self.serial.write(data)
                deadline = time.monotonic() + self.timeout_s
                while len(got) < replies and time.monotonic() < deadline:
                    chunk = self.serial.read(max(1, self.serial.in_waiting))
                    got += [p for p in reader.feed(chunk) if p[0] != ft.BROADCAST]
            except PORT_ERRORS as exc:
                self._fail(f"arm: serial port {self.port_name} failed: {exc}")
        if len(got) < replies:
            self._fail(f"arm: {replies - len(got)} of {replies} servos on {self.port_name} did "
                       "not answer")
        return got

    def _read(self, servo: int, address: int, size: int) -> bytes:
        (_, error, data), = self._ask(ft.packet(servo, ft.READ, bytes([address, size])), 1)
        if error:  # the status's error bits: voltage, angle, overheat, overload…
            log.warning("arm: servo %d reports error bits 0x%02x", servo, error)
        if len(data) != size:
            self._fail(f"arm: servo {servo} answered {len(data)} bytes, not {size}")
        return data

    def connect(self) -> FeetechArm:
        if self.connected:
            return self
        self.open_link()
        try:
            for servo in self.ids:
                self._ask(ft.packet(servo, ft.PING), 1)
            for servo in self.ids:
                self.models.append(ft.read_u16(self._read(servo, ft.MODEL_NUMBER, 2)))
                lim = self._read(servo, ft.MIN_POSITION_LIMIT, 4)
                lo, hi = ft.read_u16(lim, 0), ft.read_u16(lim, 2)
                if not lo < hi:
                    self._fail(f"arm: servo {servo} reports limits {lo}..{hi}")
                joint = self.cfg.joints[len(self.step_limits)]
                if joint.steps_min is not None and joint.steps_max is not None:
                    # the calibrated range, inside the servo's own limits
                    lo, hi = max(lo, joint.steps_min), min(hi, joint.steps_max)
                self.step_limits.append((lo, hi))
            self._present = self._read_positions()
            if self._power_at_connect:
                self.power_on()
        except BaseException:
            self.close_link()
            self._closed = True
            raise
        return self

    def _read_positions(self) -> list[int]:
        replies = self._ask(ft.sync_read(ft.PRESENT_POSITION, 2, self.ids), len(self.ids))
        by_id = {servo: ft.from_sign_magnitude(ft.read_u16(data)) for servo, _, data in replies}
        return [by_id[i] for i in self.ids]

    def _write_goals(self, steps: Sequence[int]) -> None:
        self._write(ft.sync_write(ft.GOAL_POSITION, {
            i: ft.u16(ft.to_sign_magnitude(s)) for i, s in zip(self.ids, steps, strict=True)}))
        self._goal = list(steps)

    def power_on(self) -> None:
        """Goals where the servos stand, their speed (the rig's, scaled), then torque on."""
        self._check()
        self._write_goals(self._read_positions())
        speed = max(1, round(3000 * min(self.speed_scale, 1.0)))
        self._write(ft.sync_write(ft.GOAL_SPEED, {i: ft.u16(speed) for i in self.ids}))
        self._limit_gripper()
        self._write(ft.sync_write(ft.TORQUE_ENABLE, {i: b"\x01" for i in self.ids}))
        self.powered = True

    def _limit_gripper(self) -> None:
        """The gripper servo's Torque_Limit, as the rig file asks, and what it then reads
        (``gripper_torque``, per mille; a servo that keeps another value is an arm fault:
        it would grip harder than the rig file allows)."""
        if self.cfg.gripper_torque_limit is None or len(self.ids) < 6:
            return
        gripper, want = self.ids[5], round(1000 * self.cfg.gripper_torque_limit)
        self._ask(ft.packet(gripper, ft.WRITE, bytes([ft.TORQUE_LIMIT]) + ft.u16(want)), 1)
        self.gripper_torque = ft.read_u16(self._read(gripper, ft.TORQUE_LIMIT, 2))
        if self.gripper_torque != want:
            self._fail(f"arm: the gripper (servo {gripper}) keeps Torque_Limit "
                       f"{self.gripper_torque}, not the {want} asked for ([arm] "
                       "gripper_torque_limit)")

    def release(self) -> None:
        """Torque off on every servo (calibration: the person moves the joints by hand)."""
        self._write(ft.sync_write(ft.TORQUE_ENABLE, {i: b"\x00" for i in self.ids}))
        self.powered = False

    def raw_positions(self) -> list[int]:
        """Each servo's present position, in steps."""
        self._check()
        return self._read_positions()

    # -- the Arm protocol ------------------------------------------------------------------

    @property
    def limits(self) -> JointLimits:
        """Joints 1-5's limits (rad), from each servo's own Min/Max_Position_Limit."""
        ends = [sorted((steps_to_rad(lo, j), steps_to_rad(hi, j)))
                for (lo, hi), j in zip(self.step_limits[:5], self.cfg.joints, strict=False)]
        return JointLimits(np.array([e[0] for e in ends]), np.array([e[1] for e in ends]))

    @property
    def step_rad(self) -> tuple[float, ...]:
        return (STEP_RAD,) * 5

    def command(self, positions: Vector) -> None:
        self._check()
        if not self.powered:
            return  # nothing moves before the plan is confirmed
        steps = [min(max(rad_to_steps(float(q), j), lo), hi) for q, j, (lo, hi)
                 in zip(positions, self.cfg.joints, self.step_limits, strict=False)]
        if steps != self._goal:
            self._write_goals(steps)

    def state(self) -> ArmState:
        self._check()
        self._present = self._read_positions()
        goal = self._goal or self._present
        return ArmState(tuple(steps_to_rad(s, j) for s, j in zip(self._present, self.cfg.joints,
                                                                 strict=False)),
                        tuple(abs(p - g) > MOVING_STEPS for p, g in zip(self._present, goal,
                                                                        strict=True)),
                        self.powered)

    def ping(self) -> float:
        """Round trip of one PING to the first servo (seconds), for benchmarks."""
        self._check()
        t0 = time.perf_counter()
        self._ask(ft.packet(self.ids[0], ft.PING), 1)
        return time.perf_counter() - t0

    def hold(self) -> None:
        if self.powered and self._present:
            self._write_goals(self._present)

    def close(self) -> None:
        """The rest pose (home, unless at_exit is stop), then torque as torque_at_exit says."""
        if not self._begin_close():
            return
        try:
            if self.fault is None and self.powered:
                if self.cfg.at_exit != "stop":
                    home = [*np.radians(self.cfg.home_deg), steps_to_rad(
                        self.step_limits[5][1], self.cfg.joints[5])]
                    self.command(home)
                    deadline = time.monotonic() + self.cfg.home_timeout_s
                    while any(self.state().moving) and time.monotonic() < deadline:
                        time.sleep(0.02)
                else:
                    self.hold()
                if self.cfg.torque_at_exit == "release":
                    self._write(ft.sync_write(ft.TORQUE_ENABLE, {i: b"\x00" for i in self.ids}))
        except ArmFault:
            pass
        finally:
            self.close_link()
