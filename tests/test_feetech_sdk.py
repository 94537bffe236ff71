"""hgtool's Feetech packets and simulated chain checked against Feetech's own SCServo SDK
(``feetech-servo-sdk``, the one LeRobot drives the SO-101 with): every packet the driver
sends is the SDK's for the same operation, byte for byte, and the SDK, talking to the
simulated chain as it would to an SO-101, gets the answers a chain of STS3215s gives."""

import math
import time

import pytest
from conftest import wait_for
from hypothesis import given, settings
from hypothesis import strategies as st

from hgtool.drivers import feetech_protocol as ft
from hgtool.drivers.feetech import FeetechArm, servo_ids
from hgtool.rig import Rig
from hgtool.sim.pty_feetech import FeetechController

scs = pytest.importorskip("scservo_sdk")

RIG = Rig()
FAST = RIG.model_copy(update={"arm": RIG.arm.model_copy(update={
    "reply_timeout_s": 0.3, "home_timeout_s": 2.0})})
LITTLE_ENDIAN = 0  # the STS series' byte order (SCS servos are big-endian: 1)


class CapturePort:
    """What the SDK's packet handler needs of a port (its names), keeping what it writes; nothing
    ever answers (a broadcast needs no answer; the rest time out at once)."""

    def __init__(self) -> None:
        self.is_using = False
        self.written: list[bytes] = []

    def clearPort(self) -> None:
        pass

    def writePort(self, packet: list[int]) -> int:
        self.written.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> bytes:
        return b""

    def setPacketTimeout(self, length: int) -> None:
        pass

    def isPacketTimeout(self) -> bool:
        return True


def sdk_bytes(instruction: int, servo: int, params: bytes) -> bytes:
    """The packet the SDK's own call for this operation writes."""
    ph, port = scs.PacketHandler(LITTLE_ENDIAN), CapturePort()
    if instruction == ft.PING:
        ph.ping(port, servo)
    elif instruction == ft.READ:
        ph.readTx(port, servo, params[0], params[1])
    elif instruction == ft.WRITE:
        ph.writeTxOnly(port, servo, params[0], len(params) - 1, list(params[1:]))
    elif instruction == ft.SYNC_READ:
        ph.syncReadTx(port, params[0], params[1], list(params[2:]), len(params) - 2)
    elif instruction == ft.SYNC_WRITE:
        group = scs.GroupSyncWrite(port, ph, params[0], params[1])
        for k in range(2, len(params), params[1] + 1):
            assert group.addParam(params[k], list(params[k + 1:k + 1 + params[1]]))
        group.txPacket()
    else:
        raise AssertionError(f"an instruction the SDK's calls were not asked for: {instruction}")
    assert len(port.written) == 1
    return port.written[0]


def split(stream: bytes) -> list[bytes]:
    """A byte stream as its packets' bytes (each checked by hgtool's reader)."""
    out, at = [], 0
    for servo, instruction, params in ft.PacketReader().feed(stream):
        size = 6 + len(params)
        assert stream[at:at + size] == ft.packet(servo, instruction, params)
        out.append(stream[at:at + size])
        at += size
    assert at == len(stream)
    return out


@settings(max_examples=80, derandomize=True)
@given(st.integers(0, 253), st.integers(0, 255), st.integers(1, 8),
       st.dictionaries(st.integers(0, 253), st.integers(0, 65535), min_size=1, max_size=6))
def test_each_packet_builder_gives_the_sdks_bytes(servo, address, size, goals):
    assert ft.packet(servo, ft.PING) == sdk_bytes(ft.PING, servo, b"")
    assert ft.packet(servo, ft.READ, bytes([address, size])) == \
        sdk_bytes(ft.READ, servo, bytes([address, size]))
    write = bytes([address]) + ft.u16(goals[next(iter(goals))])
    assert ft.packet(servo, ft.WRITE, write) == sdk_bytes(ft.WRITE, servo, write)
    ids = list(goals)
    assert ft.sync_read(address, size, ids) == \
        sdk_bytes(ft.SYNC_READ, ft.BROADCAST, bytes([address, size, *ids]))
    packet = ft.sync_write(address, {i: ft.u16(v) for i, v in goals.items()})
    assert packet == sdk_bytes(ft.SYNC_WRITE, ft.BROADCAST, packet[5:-1])


@given(st.integers(-32767, 32767))
def test_sign_magnitude_is_the_sdks(value):
    raw = ft.to_sign_magnitude(value)
    assert raw == scs.SCS_TOSCS(value, ft.POSITION_SIGN_BIT)
    assert ft.from_sign_magnitude(raw) == scs.SCS_TOHOST(raw, ft.POSITION_SIGN_BIT) == value


def test_every_packet_the_driver_sends_is_the_sdks():
    """A whole life of the driver (connect, power, commands, the ending): its stream split
    into packets, each rebuilt by the SDK's call for that operation."""
    sim = FeetechController(FAST).start()
    try:
        with FeetechArm(sim.path, FAST.arm, power=True) as arm:
            for k in range(5):
                arm.command([math.radians(5.0 * k), *arm.state().positions[1:]])
                time.sleep(0.02)
        assert wait_for(lambda: bool(sim.torque_writes))  # the ending reached the chain
        time.sleep(0.1)
        with sim.lock:
            stream = bytes(sim.received)
    finally:
        sim.stop()
    packets = split(stream)
    seen = {p[4] for p in packets}
    assert {ft.PING, ft.READ, ft.WRITE, ft.SYNC_READ, ft.SYNC_WRITE} <= seen
    for p in packets:
        assert p == sdk_bytes(p[4], p[2], p[5:-1])


@pytest.fixture
def sdk_on_chain(monkeypatch):
    """Feetech's SDK on the simulated chain's pty, as on an SO-101's bus adapter. Two
    allowances for a simulator that shares the SDK's process on a busy machine, neither
    touching a byte on the bus: a reply may take 0.2 s rather than the 34 ms a USB
    adapter's latency timer allows, and a read with nothing to read waits a millisecond
    for it (the SDK's spins, holding the interpreter's lock the simulator's thread needs)."""
    monkeypatch.setattr(scs.port_handler, "LATENCY_TIMER", 100)
    sim = FeetechController(FAST).start()
    port = scs.PortHandler(sim.path)
    assert port.openPort() and port.getBaudRate() == 1_000_000
    port.ser.timeout = 0.001
    try:
        yield sim, port, scs.PacketHandler(LITTLE_ENDIAN)
    finally:
        port.closePort()
        sim.stop()


def test_the_sdk_finds_and_reads_each_servo(sdk_on_chain):
    sim, port, ph = sdk_on_chain
    for servo in servo_ids(FAST.arm):
        model, result, error = ph.ping(port, servo)
        assert (model, result, error) == (ft.STS3215, scs.COMM_SUCCESS, 0)
        for address in (ft.MIN_POSITION_LIMIT, ft.MAX_POSITION_LIMIT, ft.TORQUE_LIMIT):
            value, result, error = ph.read2ByteTxRx(port, servo, address)
            assert (result, error) == (scs.COMM_SUCCESS, 0)
            assert value == ft.read_u16(sim.regs[servo], address)
    _, result, _ = ph.ping(port, 200)  # no servo of that id on the bus: it times out
    assert result == scs.COMM_RX_TIMEOUT


def test_the_sdk_powers_and_moves_the_chain(sdk_on_chain):
    sim, port, ph = sdk_on_chain
    ids = servo_ids(FAST.arm)
    reader = scs.GroupSyncRead(port, ph, ft.PRESENT_POSITION, 2)
    for servo in ids:
        assert reader.addParam(servo)
    assert reader.txRxPacket() == scs.COMM_SUCCESS
    start = {s: scs.SCS_TOHOST(reader.getData(s, ft.PRESENT_POSITION, 2), 15) for s in ids}
    assert start == {s: round(sim.position[s]) for s in ids}  # at home, as the sim put them

    goals = {s: start[s] + (40 if s % 2 else -40) for s in ids}  # inside every joint's range
    writer = scs.GroupSyncWrite(port, ph, ft.GOAL_POSITION, 2)
    for servo, goal in goals.items():
        raw = scs.SCS_TOSCS(goal, 15)
        assert writer.addParam(servo, [scs.SCS_LOBYTE(raw), scs.SCS_HIBYTE(raw)])
    assert writer.txPacket() == scs.COMM_SUCCESS
    time.sleep(0.1)
    assert {s: round(sim.position[s]) for s in ids} == start  # limp: goals alone move nothing

    for servo in ids:
        assert ph.write1ByteTxRx(port, servo, ft.TORQUE_ENABLE, 1) == (scs.COMM_SUCCESS, 0)

    def arrived() -> bool:
        assert reader.txRxPacket() == scs.COMM_SUCCESS
        return all(scs.SCS_TOHOST(reader.getData(s, ft.PRESENT_POSITION, 2), 15) == goals[s]
                   for s in ids)

    assert wait_for(arrived, timeout=3)
    moving, result, _ = ph.read1ByteTxRx(port, ids[0], ft.MOVING)
    assert (moving, result) == (0, scs.COMM_SUCCESS)
