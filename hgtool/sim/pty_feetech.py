"""A simulated chain of Feetech STS3215 servos (the SO-101) behind a pseudo-terminal, for
the real Feetech driver to talk to (:class:`hgtool.sim.pty_arm.PtyController`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from hgtool.joints import STS3215_STEPS_S, limits_deg, servo_params
from hgtool.rig import Rig
from hgtool.sim.pty_arm import PtyController


class FeetechController(PtyController):
    """A chain of STS3215 servos on one bus (ids from the rig's joints, 1–6 by default): the
    control table's registers, each servo's own position limits (from the rig's joint
    ranges), goals reached at the servo's speed while torque is on."""

    SPEED_STEPS_S = STS3215_STEPS_S

    def __init__(self, rig: Rig, clock: Callable[[], float] = time.monotonic) -> None:
        from hgtool.drivers import feetech_protocol as ft
        from hgtool.drivers.feetech import rad_to_steps, servo_ids

        super().__init__(rig, clock)
        self.ft = ft
        self.reader = ft.PacketReader()
        self.last_t = clock()
        self.regs: dict[int, bytearray] = {}
        self.position: dict[int, float] = {}
        joints = rig.arm.joints
        for servo, joint, params, home in zip(servo_ids(rig.arm), joints, servo_params(rig.arm),
                                              [*rig.arm.home_deg, 0.0], strict=False):
            lo_deg, hi_deg = limits_deg(params)
            ends = sorted((rad_to_steps(math.radians(lo_deg), joint),
                           rad_to_steps(math.radians(hi_deg), joint)))
            regs = bytearray(256)
            regs[ft.MODEL_NUMBER:ft.MODEL_NUMBER + 2] = ft.u16(ft.STS3215)
            regs[ft.TORQUE_LIMIT:ft.TORQUE_LIMIT + 2] = ft.u16(1000)  # as from its EEPROM
            regs[ft.MIN_POSITION_LIMIT:ft.MIN_POSITION_LIMIT + 2] = ft.u16(max(0, ends[0]))
            regs[ft.MAX_POSITION_LIMIT:ft.MAX_POSITION_LIMIT + 2] = ft.u16(min(4095, ends[1]))
            self.regs[servo] = regs
            self.position[servo] = float(rad_to_steps(math.radians(home), joint))
            self._store(servo, ft.GOAL_POSITION, round(self.position[servo]))
        self.torque_writes: list[tuple[int, int]] = []  # (servo, value), for tests

    def _store(self, servo: int, address: int, value: int) -> None:
        self.regs[servo][address:address + 2] = self.ft.u16(self.ft.to_sign_magnitude(value))

    def _value(self, servo: int, address: int) -> int:
        return self.ft.from_sign_magnitude(self.ft.read_u16(self.regs[servo], address))

    def advance(self, now: float) -> None:
        dt, self.last_t = now - self.last_t, now
        for servo, regs in self.regs.items():
            if not regs[self.ft.TORQUE_ENABLE]:
                continue  # limp: it stays where it is (no gravity in this simulation)
            goal = self._value(servo, self.ft.GOAL_POSITION)
            gap = goal - self.position[servo]
            step = self.SPEED_STEPS_S * dt
            self.position[servo] = goal if abs(gap) <= step else \
                self.position[servo] + math.copysign(step, gap)
            self._store(servo, self.ft.PRESENT_POSITION, round(self.position[servo]))
            regs[self.ft.MOVING] = int(abs(goal - self.position[servo]) > 0.5)

    def on_bytes(self, data: bytes, now: float) -> None:
        ft = self.ft
        for servo, instruction, params in self.reader.feed(data):
            if instruction == ft.SYNC_WRITE and servo == ft.BROADCAST:
                address, size = params[0], params[1]
                for k in range(2, len(params), size + 1):
                    target = params[k]
                    if target in self.regs:
                        self._write(target, address, params[k + 1:k + 1 + size])
            elif instruction == ft.PING and servo == ft.BROADCAST:
                for target in sorted(self.regs):  # each servo answers a broadcast ping
                    self.port.write(ft.packet(target, 0))
            elif instruction == ft.SYNC_READ and servo == ft.BROADCAST:
                address, size = params[0], params[1]
                for target in params[2:]:
                    if target in self.regs:
                        self._refresh(target)
                        self.port.write(ft.packet(target, 0, bytes(
                            self.regs[target][address:address + size])))
            elif servo in self.regs:
                if instruction == ft.PING:
                    self.port.write(ft.packet(servo, 0))
                elif instruction == ft.READ:
                    self._refresh(servo)
                    address, size = params[0], params[1]
                    self.port.write(ft.packet(servo, 0, bytes(self.regs[servo][address:address + size])))
                elif instruction == ft.WRITE:
                    self._write(servo, params[0], params[1:])
                    self.port.write(ft.packet(servo, 0))

    def _refresh(self, servo: int) -> None:
        self._store(servo, self.ft.PRESENT_POSITION, round(self.position[servo]))

    def _write(self, servo: int, address: int, data: bytes) -> None:
        ft = self.ft
        if address == ft.TORQUE_ENABLE:
            self.torque_writes.append((servo, data[0]))
        if address == ft.TORQUE_LIMIT and len(data) >= 2:  # a servo keeps it within 0-1000
            data = ft.u16(min(ft.read_u16(data), 1000)) + bytes(data[2:])
        if address == ft.GOAL_POSITION and len(data) >= 2:  # a servo clamps to its limits
            lo, hi = (ft.read_u16(self.regs[servo], a) for a in (ft.MIN_POSITION_LIMIT,
                                                                 ft.MAX_POSITION_LIMIT))
            goal = min(max(ft.from_sign_magnitude(ft.read_u16(data)), lo), hi)
            data = ft.u16(ft.to_sign_magnitude(goal)) + bytes(data[2:])
        self.regs[servo][address:address + len(data)] = data
