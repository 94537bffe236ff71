"""P2OS byte for byte, and the driver against the pty-simulated controller through pyserial."""

import math
import time

import pytest
from conftest import wait_for
from hypothesis import given, settings
from hypothesis import strategies as st

from hgtool.drivers import p2os_protocol as p2
from hgtool.drivers.p2os import P2OSArm
from hgtool.errors import RunFault
from hgtool.rig import ArmCfg, Rig
from hgtool.sim.pty_arm import P2OSController


@pytest.mark.parametrize(("packet", "expected"), [
    (p2.command(p2.SYNC0), "FA FB 03 00 00 00"),
    (p2.command(p2.ARM_INFO), "FA FB 03 46 00 46"),
    (p2.command(p2.ARM_STATUS, 2), "FA FB 06 47 3B 02 00 49 3B"),
    (p2.command(p2.ARM_POS, p2.joint_arg(1, 128)), "FA FB 06 4D 3B 80 01 CD 3C"),
])
def test_reference_vectors(packet, expected):
    assert packet == bytes.fromhex(expected)


def test_checksum_even_and_odd_payloads():
    # even: words 0x0102 + 0x0304 = 0x0406; odd: 0x0102 + 0x0304 = 0x0406, then ^ 0x05
    assert p2.checksum(bytes([1, 2, 3, 4])) == 0x0406
    assert p2.checksum(bytes([1, 2, 3, 4, 5])) == 0x0403
    # the sum keeps 16 bits
    assert p2.checksum(bytes([0xFF, 0xFF, 0x00, 0x02])) == 0x0001


def test_negative_and_string_arguments():
    assert p2.command(5, -300)[3:7] == bytes([5, 0x1B, 0x2C, 0x01])
    assert p2.int_arg(bytes([5, 0x1B, 0x2C, 0x01])) == -300
    assert p2.command(9, "hi")[3:8] == bytes([9, 0x2B, 2]) + b"hi"


def test_a_fake_header_in_a_corrupted_packet_does_not_hold_back_the_next():
    # the corrupted packet's payload holds 0xFA 0xFB; the "length" after it is its checksum
    fake = p2.frame(b"\x08\xfa\xfb")
    fake = fake[:-1] + bytes([fake[-1] ^ 1])
    good = p2.frame(b"\x00")
    reader = p2.PacketReader()
    assert list(reader.feed(fake + good)) == [b"\x00"]
    assert reader.bad >= 1


def test_armpac_both_byte_orders():
    pac = p2.ArmPac(True, True, (True, False, True, False, False, False), (10, 20, 30, 40, 50, 60))
    for status_first in (True, False):
        raw = p2.encode_armpac(pac, status_first)
        payload = next(p2.PacketReader().feed(raw))
        assert p2.parse_armpac(payload, status_first) == pac
    manual = bytes([p2.ARMPAC, 0b11, 0b101, 10, 20, 30, 40, 50, 60])
    assert p2.parse_armpac(manual, status_first=True) == pac
    assert p2.frame(manual)[2] == 11  # N = 11, as the manual says


def test_arminfo_parsing():
    info = p2.ArmInfo("v1.2", tuple(p2.JointInfo(20, 128, 23, 127, 233, 105) for _ in range(6)))
    payload = next(p2.PacketReader().feed(p2.encode_arminfo(info)))
    assert p2.parse_arminfo(payload) == info
    no_arm = bytes([p2.ARMINFOPAC]) + b"No arm\0" + bytes([0])
    assert p2.parse_arminfo(no_arm).version == "No arm"


payloads = st.lists(st.binary(min_size=1, max_size=40), min_size=1, max_size=12)
garbage = st.binary(max_size=30).map(lambda b: bytes(x % 0xFA for x in b))  # no fake header


@settings(max_examples=300, deadline=None, derandomize=True)
@given(payloads, st.lists(garbage, min_size=13, max_size=13), st.data())
def test_reader_resyncs_after_garbage_and_corruption(packets, junk, data):
    stream = b""
    expected = []
    for i, payload in enumerate(packets):
        framed = p2.frame(payload)
        corrupt = data.draw(st.booleans(), label=f"corrupt {i}")
        if corrupt:  # flip one checksum bit: this packet must be dropped
            framed = framed[:-1] + bytes([framed[-1] ^ 1])
        else:
            expected.append(payload)
        stream += junk[i] + framed
    stream += junk[-1]
    reader = p2.PacketReader()
    got = []
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6), label="cuts"))
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got.extend(reader.feed(stream[a:b]))
    assert got == expected


FAST = {"init_wait_s": 0.06, "power_wait_s": 0.05, "reply_timeout_s": 0.5}


def fast_rig(**arm) -> Rig:
    rig = Rig()
    return rig.model_copy(update={"arm": rig.arm.model_copy(update=FAST | arm)})


@pytest.fixture
def controller():
    sim = P2OSController(fast_rig(), init_s=0.05).start()
    yield sim
    sim.stop()


def frames_sent(sim: P2OSController) -> list[bytes]:
    return list(p2.PacketReader().feed(bytes(sim.received)))


def frames_until_close(sim: P2OSController) -> list[bytes]:
    """Every frame, once the simulator (on its own thread) has read the driver's CLOSE."""
    assert wait_for(lambda: frames_sent(sim)[-1:] == [bytes([p2.CLOSE])])
    return frames_sent(sim)


def test_handshake_limits_and_state(controller):
    arm = P2OSArm(controller.path, fast_rig().arm, power=True).connect()
    try:
        time.sleep(0.1)  # let the simulator read the last commands
        sent = frames_sent(controller)
        assert sent[:4] == [b"\x00", b"\x01", b"\x02", b"\x01"]  # SYNC0-2, OPEN
        assert sent[4] == bytes([p2.ARM_INIT])
        assert bytes([p2.ARM_INFO]) in sent
        assert bytes([p2.ARM_POWER, 0x3B, 1, 0]) in sent
        assert bytes([p2.ARM_STATUS, 0x3B, 2, 0]) in sent
        # one ARM_SPEED per joint: low byte the ms per tick, high byte the joint
        speeds = [s for s in sent if s[0] == p2.ARM_SPEED]
        assert [(s[3], s[2]) for s in speeds] == [(j, 20) for j in range(1, 7)]
        # limits and conversion from the arm's own ARM_INFO (the elbow: centre 81)
        assert math.degrees(arm.limits.low[2]) == pytest.approx(-90 / 105 * (233 - 81))
        deadline = time.monotonic() + 1.0  # the stream starts before power: wait for the news
        while not (state := arm.state()).powered and time.monotonic() < deadline:
            time.sleep(0.02)
        assert math.degrees(state.positions[1]) == pytest.approx(15.43, abs=0.01)
        assert state.powered and arm.skipped > 0  # the standard SIPs were skipped
    finally:
        arm.close()


def test_the_step_and_limits_come_from_the_arm_not_the_rig_file():
    flash = fast_rig()  # this arm's FLASH: 100 ticks per 90° on the base
    joints = [j.model_copy(update={"ticks_per_90": 100}) if j.name == "j1" else j
              for j in flash.arm.joints]
    sim = P2OSController(flash.model_copy(update={"arm": flash.arm.model_copy(
        update={"joints": joints})}), init_s=0.05).start()
    arm = P2OSArm(sim.path, fast_rig().arm, power=True).connect()  # the rig file still says 105
    try:
        assert arm.step_rad == pytest.approx([math.radians(0.9)] + [math.radians(90 / 105)] * 4)
        assert math.degrees(arm.limits.high[0]) == pytest.approx(0.9 * (233 - 128))
    finally:
        arm.close()
        sim.stop()


def test_positions_are_clamped_and_sent_only_when_changed(controller):
    arm = P2OSArm(controller.path, fast_rig().arm, power=True).connect()
    try:
        start = len(frames_sent(controller))
        home = [math.radians(d) for d in (0, 15.8339, -69.1349, 0, -36.699)]
        arm.command([math.radians(150), *home[1:], 0.0])  # j1 far beyond +90°
        arm.command([math.radians(150), *home[1:], 0.0])  # nothing changed: nothing sent
        time.sleep(0.1)
        pos = [s for s in frames_sent(controller)[start:] if s[0] == p2.ARM_POS]
        by_joint = {s[3]: s[2] for s in pos}
        assert by_joint[1] == 23  # clamped to the joint's min tick (sign −1: +90° → 23)
        assert len(pos) == 6
    finally:
        arm.close()


def test_park_then_close_at_exit(controller):
    arm = P2OSArm(controller.path, fast_rig().arm, power=True).connect()
    arm.close()
    tail = frames_until_close(controller)[-3:]
    assert tail == [bytes([p2.ARM_PARK]), bytes([p2.ARM_STATUS, 0x3B, 0, 0]), bytes([p2.CLOSE])]
    # the controller homes the joints, then powers off
    assert wait_for(lambda: not controller.powered and not controller.open)


def test_connecting_without_power_moves_nothing(controller):
    arm = P2OSArm(controller.path, fast_rig().arm).connect()
    assert math.degrees(arm.limits.high[0]) == pytest.approx(90.0)  # ARM_INFO was read
    arm.close()
    sent = frames_until_close(controller)
    assert not any(s[0] in (p2.ARM_POWER, p2.ARM_POS, p2.ARM_PARK, p2.ARM_HOME) for s in sent)
    assert sent[-1] == bytes([p2.CLOSE])


def test_stop_instead_of_park(controller):
    arm = P2OSArm(controller.path, fast_rig(at_exit="stop").arm, power=True).connect()
    arm.close()
    assert frames_until_close(controller)[-3] == bytes([p2.ARM_STOP, 0x3B, 255, 0])


def test_no_controller_is_a_clear_fault(tmp_path):
    sim = P2OSController(fast_rig())  # a pty nobody answers on
    try:
        with pytest.raises(RunFault, match="no P2OS controller answers"):
            P2OSArm(sim.path, fast_rig().arm, power=True).connect()
    finally:
        sim.stop()
    with pytest.raises(RunFault, match=r"cannot open /nonexistent: No such file or directory$"):
        P2OSArm("/nonexistent", ArmCfg(), power=True).connect()


def test_an_arm_that_falls_silent_is_a_fault(controller):
    arm = P2OSArm(controller.path, fast_rig().arm, power=True).connect()
    try:
        controller.fault_silent = True
        time.sleep(0.7)
        with pytest.raises(RunFault, match="no status"):
            arm.state()
    finally:
        arm.close()


def test_latency_round_trip(controller):
    arm = P2OSArm(controller.path, fast_rig().arm, power=True).connect()
    try:
        assert 0 < arm.ping() < 0.5
    finally:
        arm.close()


@pytest.mark.parametrize("protocol", ["p2os", "ssc32", "feetech"])
def test_bench_arm_command(protocol, capsys):
    import json

    from conftest import run_cli

    code, out, err = run_cli(["bench", "arm", "--protocol", protocol, "--count", "20", "--json"],
                             capsys)
    assert code == 0, err
    data = json.loads(out)
    assert data["protocol"] == protocol and data["round_trip_ms"]["p50"] > 0
    assert set(data["arm_stage_ms"]) == {"driver", "in_process"}


def test_the_pulse_goes_on_through_the_power_wait(monkeypatch):
    """The controller's watchdog (about 2 s) runs from OPEN: a power wait as long as the
    watchdog must not leave it without a PULSE."""
    from hgtool.drivers import p2os as driver

    monkeypatch.setattr(driver, "PULSE_S", 0.1)
    sim = P2OSController(fast_rig(), init_s=0.05).start()
    try:
        arm = P2OSArm(sim.path, fast_rig(power_wait_s=0.5).arm, power=True).connect()
        arm.close()
        deadline = time.monotonic() + 3  # the simulator reads what was sent on its own thread
        while not any(s[0] == p2.ARM_SPEED for s in frames_sent(sim)) and \
                time.monotonic() < deadline:
            time.sleep(0.02)
        sent = frames_sent(sim)
    finally:
        sim.stop()
    power = sent.index(bytes([p2.ARM_POWER, 0x3B, 1, 0]))
    first_speed = next(i for i, s in enumerate(sent) if s[0] == p2.ARM_SPEED)
    assert sum(1 for s in sent[power:first_speed] if s == bytes([p2.PULSE])) >= 3


def open_fds() -> int:
    import os

    return len(os.listdir("/proc/self/fd"))


def test_with_connects_without_power_and_closes_everything(controller):
    import threading

    import hgtool

    before_fds, before_threads = open_fds(), threading.active_count()
    arm = hgtool.P2OSArm(controller.path, fast_rig().arm)
    assert not arm.connected  # constructing touches nothing
    with arm:
        assert arm.connected and not arm.powered and arm.info is not None
    assert bytes([p2.ARM_POWER, 0x3B, 1, 0]) not in frames_until_close(controller)  # unpowered
    assert open_fds() == before_fds and threading.active_count() == before_threads
    arm.close()  # twice is fine
