"""The SSC-32 driver against the pty-simulated controller, through pyserial."""

import json
import math
import time

import pytest

from hgtool.drivers.ssc32 import SSC32Arm, deg_to_us, us_to_deg
from hgtool.log.reader import read_recording
from hgtool.rig import load_rig
from hgtool.rig_file import RIGS
from hgtool.sim.pty_arm import SSC32Controller

RIG = load_rig(RIGS / "ssc32.toml")


@pytest.fixture
def controller():
    sim = SSC32Controller(RIG).start()
    yield sim
    sim.stop()


def test_calibration_round_trip():
    j = RIG.arm.joints[0]
    assert deg_to_us(0, j) == 1500
    assert deg_to_us(45, j) == 1000  # sign −1: +45° → 1500 − 500 µs
    assert deg_to_us(-200, j) == j.us_max  # clamped
    assert us_to_deg(1000, j) == pytest.approx(45.0)


def test_group_moves_first_without_speed_then_with(controller):
    arm = SSC32Arm(controller.path, RIG.arm).connect()
    try:
        assert arm.version.startswith("SSC32")
        home = [math.radians(d) for d in RIG.arm.home_deg] + [0.0]
        arm.command(home)
        arm.command([math.radians(10), *home[1:]])
        time.sleep(0.05)
        moves = [line for line in controller.lines if line.startswith(b"#")]
        assert moves[0].count(b"#") == 6 and b"S" not in moves[0]  # first: no S
        assert moves[1] == b"#0 P1389 S476"  # only the joint that changed, at the rig's speed
        time.sleep(0.5)
        state = arm.state()
        assert math.degrees(state.positions[0]) == pytest.approx(10, abs=1.0)  # QP: 10 µs steps
        assert not any(state.moving)
    finally:
        arm.close()


def test_close_goes_home(controller):
    arm = SSC32Arm(controller.path, RIG.arm).connect()
    arm.command([0.5, 0.3, -1.0, 0.0, -0.5, 0.0])
    arm.close()
    time.sleep(0.05)
    home_us = [deg_to_us(d, j) for d, j in zip(RIG.arm.home_deg, RIG.arm.joints, strict=False)]
    # every servo is on its way home (the move carries only the joints that changed)
    assert [controller.pulse[ch][1] for ch in range(5)] == home_us


def test_a_session_through_the_real_driver(tmp_path):
    from hgtool.session import RecordOptions, Session

    sim = SSC32Controller(RIG).start()
    try:
        result = Session(RIG, RecordOptions(out=tmp_path / "r.mcap", trials=2, seed=1, sim=True,
                                            arm_port=sim.path, arm_protocol="ssc32",
                                            command="test", view=False)).run()
        assert result.fault is None
        assert [t.centered for t in result.trials] == [True, True]
        # the finest step a move can ask for, one µs, goes with the recording
        meta = read_recording(tmp_path / "r.mcap", topics=()).metadata["hgtool"]
        assert json.loads(meta["joint_step_rad"]) == pytest.approx(
            [math.radians(90 / j.us_per_90) for j in RIG.arm.joints[:5]])
    finally:
        sim.stop()


def test_a_port_that_vanishes_is_a_fault_not_a_traceback(controller, capfd):
    """A USB adapter pulled out: pyserial's tcflush raises termios.error (not an OSError)."""
    import termios

    import serial

    from hgtool.errors import RunFault

    gone = {"now": False}

    class Vanishing(serial.Serial):
        def reset_input_buffer(self):
            if gone["now"]:
                raise termios.error(5, "Input/output error")
            super().reset_input_buffer()

    arm = SSC32Arm(controller.path, RIG.arm, open_serial=Vanishing).connect()
    try:
        gone["now"] = True
        deadline = time.monotonic() + 3
        while arm.fault is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert arm.fault is not None and "failed" in arm.fault
        with pytest.raises(RunFault):
            arm.state()
    finally:
        arm.close()
    assert "Traceback" not in capfd.readouterr().err


def test_with_connects_and_closes_everything(controller):
    import os
    import threading

    import hgtool

    fds, threads = len(os.listdir("/proc/self/fd")), threading.active_count()
    with hgtool.SSC32Arm(controller.path, RIG.arm) as arm:
        assert arm.connected and arm.version
    assert len(os.listdir("/proc/self/fd")) == fds and threading.active_count() == threads
