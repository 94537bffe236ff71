"""Stick → arm: directions, constant camera height, deadzone, limits."""

import math

import numpy as np
import pytest

from hgtool.arm_model import camera_pose, planar_pose
from hgtool.drivers.base import JoystickState
from hgtool.geometry import home_rad, rig_limits, rig_mount
from hgtool.guidance.mapping import JointMapping, PlanarMapping, deadzone
from hgtool.rig import MappingCfg, Rig

DT = 1 / 30


@pytest.fixture
def planar():
    rig = Rig()
    m = PlanarMapping(rig.mapping, rig_mount(rig), rig_limits(rig))
    m.reset(home_rad(rig))
    return m


def test_deadzone_is_continuous():
    assert deadzone(0.05, 0.06) == 0.0
    assert deadzone(0.06 + 1e-9, 0.06) == pytest.approx(0.0, abs=1e-6)
    assert deadzone(1.0, 0.06) == 1.0
    assert deadzone(-0.53, 0.06) == pytest.approx(-0.5)


def test_stick_right_turns_the_camera_right(planar):
    q = planar.step(JoystickState(x=1.0), DT)
    assert q[0] < 0  # negative yaw = toward the robot's right
    assert math.degrees(-q[0]) == pytest.approx(16.0 * DT)


def test_stick_forward_reaches_out_at_constant_height(planar):
    mount = planar.mount
    h0 = camera_pose(planar.q, mount)[2, 3]
    r0 = planar.pose.reach
    for _ in range(10):
        q = planar.step(JoystickState(y=1.0), DT)
    pose = camera_pose(q, mount)
    assert pose[2, 3] == pytest.approx(h0, abs=1e-9)
    assert pose[:3, 2] == pytest.approx([0, 0, -1], abs=1e-9)  # still looking down
    assert planar_pose(q, mount).reach == pytest.approx(r0 + 10 * 0.08 * DT)


def test_limits_always_hold(planar):
    for js in (JoystickState(y=1.0), JoystickState(y=-1.0), JoystickState(x=1.0),
               JoystickState(x=-1.0, y=1.0)):
        for _ in range(600):
            q = planar.step(js, DT)
            assert planar.limits.contains(q)
    assert planar.pose.reach <= MappingCfg().reach_max_m + 1e-12


def test_inside_deadzone_nothing_moves(planar):
    q0 = planar.q.copy()
    assert np.array_equal(planar.step(JoystickState(x=0.05, y=-0.05), DT), q0)


def test_joint_mode_drives_the_chosen_joints_within_limits():
    rig = Rig()
    cfg = MappingCfg(mode="joint", joint_axes={"x": 1, "twist": 4})
    m = JointMapping(cfg, rig_limits(rig))
    m.reset(home_rad(rig))
    q = m.step(JoystickState(x=1.0, twist=-1.0), DT)
    assert math.degrees(q[0]) == pytest.approx(30 * DT)
    assert math.degrees(q[3]) == pytest.approx(-30 * DT)
    for _ in range(1000):
        q = m.step(JoystickState(x=1.0), DT)
    assert q[0] == pytest.approx(rig_limits(rig).high[0])
