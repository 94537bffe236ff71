"""The Feetech STS3215 chain (SO-100/SO-101): packets, the driver over a simulated chain on a
pseudo-terminal, and the same safety and fault cases as the P2OS arm."""

import math
import os
import threading
import time

import numpy as np
import pytest
from conftest import wait_for
from hypothesis import given, settings
from hypothesis import strategies as st

from hgtool.drivers import feetech_protocol as ft
from hgtool.drivers.feetech import FeetechArm, rad_to_steps, steps_to_rad
from hgtool.errors import ArmFault
from hgtool.log.reader import read_recording
from hgtool.rig import Rig
from hgtool.rig_file import RIGS
from hgtool.session import RecordOptions, Session
from hgtool.sim.pty_feetech import FeetechController

RIG = Rig()
FAST = RIG.model_copy(update={"arm": RIG.arm.model_copy(update={
    "reply_timeout_s": 1.0, "home_timeout_s": 2.0})})


@pytest.fixture
def chain():
    sim = FeetechController(FAST).start()
    yield sim
    sim.stop()


def sent(sim) -> list[tuple[int, int, bytes]]:
    """Every packet, once the simulator (reading on its own thread) has gone quiet."""
    seen = -1
    while seen != len(sim.received):  # nothing new in 50 ms: it has read all there was
        seen = len(sim.received)
        time.sleep(0.05)
    return list(ft.PacketReader().feed(bytes(sim.received)))


def goal_of(sim, servo: int) -> int:
    return ft.from_sign_magnitude(ft.read_u16(sim.regs[servo], ft.GOAL_POSITION))


def test_reference_packets():
    # Feetech's manual: PING to servo 1, and a READ of 2 bytes at 56 from servo 1
    assert ft.packet(1, ft.PING) == bytes([0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB])
    assert ft.packet(1, ft.READ, bytes([56, 2])) == bytes([0xFF, 0xFF, 0x01, 0x04, 0x02,
                                                           0x38, 0x02, 0xBE])
    # SYNC_WRITE LEN = (L + 1)·N + 4
    p = ft.sync_write(ft.GOAL_POSITION, {1: ft.u16(2048), 2: ft.u16(1000)})
    assert p[3] == (2 + 1) * 2 + 4


@given(st.integers(-32767, 32767))
def test_sign_magnitude_round_trip(value):
    raw = ft.to_sign_magnitude(value)
    assert 0 <= raw < 1 << 16 and ft.from_sign_magnitude(raw) == value
    assert (raw >> 15) == (value < 0)


@settings(max_examples=60, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 253), st.binary(max_size=6)), min_size=1, max_size=5),
       st.binary(max_size=8), st.data())
def test_the_reader_resyncs_after_garbage_and_bad_checksums(packets, junk, data):
    stream = b""
    for servo, params in packets:
        bad = bytearray(ft.packet(servo, 0, params))
        bad[-1] ^= 0xFF  # a corrupted copy first: dropped
        stream += bytes(bad) + junk.replace(b"\xff", b"") + ft.packet(servo, 0, params)
    reader = ft.PacketReader()
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=5)))
    got = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += list(reader.feed(stream[a:b]))
    assert got == [(s, 0, p) for s, p in packets]


def test_steps_and_radians():
    j = RIG.arm.joints[1]  # sign −1
    assert steps_to_rad(rad_to_steps(0.3, j), j) == pytest.approx(0.3, abs=2 * math.pi / 4096)
    assert rad_to_steps(0.0, j) == 2048


def test_connect_reads_the_servos_own_limits_and_powers_nothing(chain):
    chain.regs[1][ft.MIN_POSITION_LIMIT:ft.MIN_POSITION_LIMIT + 4] = \
        ft.u16(1500) + ft.u16(2600)  # this servo is narrower than the rig file says
    arm = FeetechArm(chain.path, FAST.arm)
    assert not arm.connected
    with arm:
        assert arm.models == [ft.STS3215] * 6 and not arm.powered
        lo, hi = sorted((steps_to_rad(1500, FAST.arm.joints[0]),
                         steps_to_rad(2600, FAST.arm.joints[0])))
        assert arm.limits.low[0] == pytest.approx(lo) and arm.limits.high[0] == pytest.approx(hi)
        arm.command([1.0] * 6)  # not powered: nothing is sent
        assert not any(i == ft.SYNC_WRITE and p[0] == ft.GOAL_POSITION
                       for _, i, p in sent(chain))
    assert chain.torque_writes == []  # never powered, never released


def test_power_sets_goals_first_and_commands_stay_within_the_servos_limits(chain):
    with FeetechArm(chain.path, FAST.arm) as arm:
        arm.power_on()
        writes = [(p[0]) for _, i, p in sent(chain) if i == ft.SYNC_WRITE]
        assert writes.index(ft.GOAL_POSITION) < writes.index(ft.TORQUE_ENABLE)
        arm.command([math.radians(170), *arm.state().positions[1:]])
        lo, hi = (ft.read_u16(chain.regs[1], a) for a in (ft.MIN_POSITION_LIMIT,
                                                          ft.MAX_POSITION_LIMIT))
        # clamped by the driver, at the limit (once the simulator's thread has read it)
        assert wait_for(lambda: goal_of(chain, 1) in (lo, hi))
        # 1024 steps at 3000 steps/s, and the pty's pace; then it stands at the limit
        assert wait_for(lambda: abs(abs(arm.state().positions[0]) - math.radians(90)) < 0.01,
                        timeout=3)


@pytest.mark.parametrize("limit", [0.5, 0.3, None])
def test_the_grippers_torque_is_capped_before_torque_goes_on(chain, limit):
    cfg = FAST.arm.model_copy(update={"gripper_torque_limit": limit})
    with FeetechArm(chain.path, cfg) as arm:
        arm.power_on()
        packets = sent(chain)
        gripper = arm.ids[5]
        caps = [k for k, (servo, i, p) in enumerate(packets)
                if servo == gripper and i == ft.WRITE and p[0] == ft.TORQUE_LIMIT]
        torque_on = next(k for k, (_, i, p) in enumerate(packets)
                         if i == ft.SYNC_WRITE and p[0] == ft.TORQUE_ENABLE)
        held = [ft.read_u16(chain.regs[i], ft.TORQUE_LIMIT) for i in arm.ids]
        if limit is None:  # the servo's own, untouched
            assert caps == [] and arm.gripper_torque is None and held == [1000] * 6
        else:
            assert len(caps) == 1 and caps[0] < torque_on  # capped while it is still limp
            assert held == [1000] * 5 + [round(1000 * limit)]  # the gripper's alone
            assert arm.gripper_torque == round(1000 * limit)  # as read back


def test_a_gripper_that_keeps_another_torque_limit_is_a_fault(chain, monkeypatch):
    real = chain._write

    def stubborn(servo, address, data):  # a servo whose RAM limit does not take
        real(servo, address, ft.u16(1000) if address == ft.TORQUE_LIMIT else data)

    monkeypatch.setattr(chain, "_write", stubborn)
    with FeetechArm(chain.path, FAST.arm) as arm, \
            pytest.raises(ArmFault, match=r"keeps Torque_Limit 1000, not the 500"):
        arm.power_on()
    assert not any(v for s, v in chain.torque_writes)  # torque never went on


@pytest.mark.parametrize(("torque", "released"), [("hold", False), ("release", True)])
def test_the_end_goes_home_then_holds_or_releases(torque, released):
    rig = FAST.model_copy(update={"arm": FAST.arm.model_copy(update={"torque_at_exit": torque})})
    sim = FeetechController(rig).start()
    try:
        with FeetechArm(sim.path, rig.arm, power=True) as arm:
            arm.command([math.radians(30), *arm.state().positions[1:]])
            time.sleep(0.2)
        # the simulator reads the last writes on its own thread: wait for the torque write
        assert wait_for(lambda: bool(sim.torque_writes) and
                        (sim.torque_writes[-1][1] == 0) == released)
        home = rad_to_steps(math.radians(rig.arm.home_deg[0]), rig.arm.joints[0])
        assert abs(sim.position[1] - home) <= 2  # back home before anything else
    finally:
        sim.stop()


def test_a_silent_chain_is_a_fault_and_with_closes_everything(chain):
    fds = len(os.listdir("/proc/self/fd"))
    chain.fault_silent = True
    with pytest.raises(ArmFault, match="did not answer"):
        FeetechArm(chain.path, FAST.arm).connect()
    assert len(os.listdir("/proc/self/fd")) == fds


def test_a_session_through_the_driver_and_a_chain_that_falls_silent(tmp_path):
    sim = FeetechController(FAST).start()
    try:
        result = Session(FAST, RecordOptions(out=tmp_path / "r.mcap", trials=2, seed=2,
                                             command="test", view=False, arm_port=sim.path,
                                             arm_protocol="feetech")).run()
        assert result.fault is None and all(t.centered for t in result.trials)
        threading.Timer(1.0, lambda: setattr(sim, "fault_silent", True)).start()
        result = Session(FAST, RecordOptions(out=tmp_path / "f.mcap", trials=2, seed=2,
                                             command="test", view=False, arm_port=sim.path,
                                             arm_protocol="feetech")).run()
        assert result.fault is not None and "did not answer" in result.fault
        rec = read_recording(tmp_path / "f.mcap")
        assert rec.complete
        force = rec.topic("/guidance/force")[-1].data
        assert (force["fx"], force["fy"]) == (0.0, 0.0)
        assert np.isfinite([m.data["joints"][0]["position"] for m in rec.topic("/arm/state")]).all()
    finally:
        sim.stop()


def test_calibration_by_hand_writes_each_joints_range_and_zero(chain, tmp_path):
    """A scripted person: each joint swept by hand (the simulator's servo moved), then
    the arm at home; the calibrated rig is loaded back and drives within the range."""
    from hgtool.calibrate_arm import calibrate
    from hgtool.rig import load_rig

    sweeps = {servo: (1500 + 50 * servo, 2500 - 40 * servo) for servo in range(1, 7)}
    home_steps = {servo: 2000 + servo for servo in range(1, 7)}

    def script():
        """Between polls of 'Enter pressed?': each joint to one end, the other, Enter;
        then the arm at home, Enter."""
        for servo in range(1, 7):
            for p in sweeps[servo]:
                chain.position[servo] = p
                yield False
            yield True
        chain.position.update(home_steps)
        yield True

    moves = script()
    start = {servo: round(p) for servo, p in chain.position.items()}  # counts too: it was there

    def person() -> bool:
        return next(moves)

    with FeetechArm(chain.path, FAST.arm) as arm:
        calibrated = calibrate(FAST, arm, lambda s: None, person, poll_s=0.0)
    assert all(v == 0 for _, v in chain.torque_writes)  # torque off while it was measured
    path = tmp_path / "so101.toml"
    path.write_text(calibrated.to_toml())
    rig = load_rig(path)  # the written file is a valid rig file
    for i, joint in enumerate(rig.arm.joints):
        seen = (*sweeps[i + 1], start[i + 1])
        assert (joint.steps_min, joint.steps_max) == (min(seen), max(seen))
        if i < 5:  # at home, the joint reads the rig's home angle
            assert steps_to_rad(home_steps[i + 1], joint) == pytest.approx(
                math.radians(rig.arm.home_deg[i]), abs=2 * math.pi / 4096)
    with FeetechArm(chain.path, rig.arm, power=True) as arm:  # commands stay in the range
        arm.command([3.0] * 6)
        limits = (rig.arm.joints[0].steps_min, rig.arm.joints[0].steps_max)
        assert wait_for(lambda: goal_of(chain, 1) in limits)


def test_a_joint_not_moved_is_refused(chain):
    from hgtool.calibrate_arm import calibrate
    from hgtool.errors import BadInput

    with FeetechArm(chain.path, FAST.arm) as arm, pytest.raises(BadInput, match="moved 0 steps"):
        calibrate(FAST, arm, lambda s: None, lambda: True, poll_s=0.0)


def test_a_simulated_so101_records_through_the_driver_inside_every_servos_own_limits(tmp_path):
    """hgtool/rigs/so101.toml over a pty chain at 1,000,000 baud whose servos each have their
    own (uneven) limits: every id pinged, every servo's limits read, every goal inside
    them, and a clean end (home, torque held)."""

    from hgtool.rig import load_rig

    rig = load_rig(RIGS / "so101.toml")
    assert rig.arm.baud == 1_000_000
    sim = FeetechController(rig).start()
    narrowed = {1: (1400, 2700), 2: (950, 3000), 3: (1000, 3100), 4: (1100, 3000),
                5: (500, 3600), 6: (2000, 3100)}
    for servo, (lo, hi) in narrowed.items():
        sim.regs[servo][ft.MIN_POSITION_LIMIT:ft.MIN_POSITION_LIMIT + 4] = ft.u16(lo) + ft.u16(hi)
    try:
        result = Session(rig, RecordOptions(out=tmp_path / "so.mcap", trials=2, seed=3,
                                            command="test", view=False, arm_port=sim.path,
                                            arm_protocol="feetech")).run()
        packets = sent(sim)
    finally:
        sim.stop()
    assert result.fault is None and all(t.centered for t in result.trials)
    assert {i for i, ins, _ in packets if ins == ft.PING} == set(narrowed)
    limit_reads = {i for i, ins, p in packets if ins == ft.READ and p[0] == ft.MIN_POSITION_LIMIT}
    assert limit_reads == set(narrowed)
    goals = [(p[k], ft.from_sign_magnitude(ft.read_u16(p, k + 1)))
             for _, ins, p in packets if ins == ft.SYNC_WRITE and p[0] == ft.GOAL_POSITION
             for k in range(2, len(p), 3)]
    assert len(goals) > 100
    assert all(narrowed[servo][0] <= g <= narrowed[servo][1] for servo, g in goals)
    home = rad_to_steps(math.radians(rig.arm.home_deg[1]), rig.arm.joints[1])
    assert abs(sim.position[2] - home) <= 2 and sim.torque_writes[-1][1] == 1  # home, held
    rec = read_recording(tmp_path / "so.mcap")
    assert rec.complete
    names = [t["child_frame_id"] for t in rec.topic("/tf")[0].data["transforms"]]
    assert names == [*rig.arm.kinematics.links, "camera"]  # the SO-101's frames on /tf


def test_a_broadcast_ping_is_answered_by_every_servo_on_the_bus(chain):
    """The one broadcast a servo answers (what LeRobot's broadcast_ping relies on): a status
    packet from each id, and no error."""
    import termios
    import tty

    fd = os.open(chain.path, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        termios.tcflush(fd, termios.TCIOFLUSH)
        os.write(fd, ft.packet(ft.BROADCAST, ft.PING))
        reader, got = ft.PacketReader(), []
        deadline = time.monotonic() + 5
        while len(got) < len(chain.regs) and time.monotonic() < deadline:
            os.set_blocking(fd, False)
            try:
                got += list(reader.feed(os.read(fd, 256)))
            except BlockingIOError:
                time.sleep(0.01)
    finally:
        os.close(fd)
    assert [(servo, error) for servo, error, _ in got] == [(s, 0) for s in sorted(chain.regs)]
