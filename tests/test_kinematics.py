"""Pioneer Arm kinematics, joint limits, tick conversions and the servos' stepping."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgtool.arm_model import (
    L1,
    L2,
    L4,
    L5,
    CameraMount,
    PlanarPose,
    camera_pose,
    end_effector,
    fingertip_height,
    fingertip_heights,
    planar_ik,
    planar_pose,
)
from hgtool.geometry import home_rad, rig_limits, rig_mount
from hgtool.joints import deg_to_ticks, limits_deg, tick_rad, ticks_to_deg
from hgtool.rig import JointCfg, Rig, load_rig
from hgtool.rig_file import RIGS
from hgtool.rotation import quaternion_of_rows
from hgtool.sim.servo import ServoBank

MOUNT = CameraMount()



def test_zero_pose_reaches_straight_forward():
    p = end_effector([0, 0, 0, 0, 0])[:3, 3]
    assert p == pytest.approx([0.47971, 0, 0], abs=1e-9)


def test_shoulder_up_points_the_arm_up():
    p = end_effector([0, math.pi / 2, 0, 0, 0])[:3, 3]
    assert p == pytest.approx([L1, 0, L2 + L4 + L5], abs=1e-9)


def test_base_yaw_turns_left():
    p = end_effector([math.pi / 2, 0, 0, 0, 0])[:3, 3]
    assert p == pytest.approx([0, 0.47971, 0], abs=1e-9)


def test_elbow_and_wrist_pitch():
    # elbow +90°: forearm and gripper go straight up from the elbow
    p = end_effector([0, 0, math.pi / 2, 0, 0])[:3, 3]
    assert p == pytest.approx([L1 + L2, 0, L4 + L5], abs=1e-9)
    # wrist pitch −90°: the gripper points down from the wrist
    p = end_effector([0, 0, 0, 0, -math.pi / 2])[:3, 3]
    assert p == pytest.approx([L1 + L2 + L4, 0, -L5], abs=1e-9)


def test_wrist_roll_turns_the_gripper_about_the_forearm():
    r0 = end_effector([0, 0, 0, 0, 0])[:3, :3]
    r1 = end_effector([0, 0, 0, math.pi / 2, 0])[:3, :3]
    assert r1[:, 0] == pytest.approx(r0[:, 0])  # approach direction unchanged
    assert not np.allclose(r1[:, 1], r0[:, 1])


def test_home_camera_looks_down_with_image_up_away_from_the_base():
    q = home_rad(Rig())
    pose = camera_pose(q, MOUNT)
    assert pose[:3, 2] == pytest.approx([0, 0, -1], abs=1e-4)  # optical axis down
    assert pose[:3, 1] == pytest.approx([-1, 0, 0], abs=1e-4)  # image down → toward base
    assert pose[:3, 0] == pytest.approx([0, -1, 0], abs=1e-4)  # image right → robot's right
    assert pose[:3, 3] == pytest.approx([0.34, 0, -0.15], abs=1e-5)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(yaw=st.floats(-1.2, 1.2), reach=st.floats(0.27, 0.38), height=st.floats(-0.16, -0.12))
def test_planar_ik_round_trip(yaw, reach, height):
    q = planar_ik(PlanarPose(yaw, reach, height), MOUNT)
    assert q is not None
    pose = camera_pose(q, MOUNT)
    assert pose[:3, 2] == pytest.approx([0, 0, -1], abs=1e-9)
    back = planar_pose(q, MOUNT)
    assert (back.yaw, back.reach, back.height) == pytest.approx((yaw, reach, height), abs=1e-9)


def test_planar_ik_out_of_reach():
    assert planar_ik(PlanarPose(0, 0.6, -0.15), MOUNT) is None


def test_limits_from_ticks():
    rig = Rig()
    limits = rig_limits(rig)
    assert np.degrees(limits.low[0]) == pytest.approx(-90.0)
    assert np.degrees(limits.high[0]) == pytest.approx(90.0)
    assert np.degrees(limits.low[2]) == pytest.approx(-90 / 105 * (233 - 81))  # elbow
    assert limits.contains(home_rad(rig))
    assert not limits.contains([0, 0, 0, 0, math.radians(95)])
    assert limits.clamp([0, 0, 0, 0, 2.0])[4] == pytest.approx(limits.high[4])
    # the edges (within 1e-9) are inside; NaN is not
    assert limits.contains(limits.low - 5e-10) and limits.contains(limits.high + 5e-10)
    assert not limits.contains(limits.high + 2e-9)
    assert not limits.contains([0, 0, math.nan, 0, 0])


def test_tick_conversion_matches_aria():
    j = JointCfg(name="j1", center=128, ticks_per_90=105, min=23, max=233, sign=-1)
    assert deg_to_ticks(0, j) == 128
    assert deg_to_ticks(90, j) == 23  # joints 1-3 count against the angle
    assert deg_to_ticks(-200, j) == 233  # clamped to max
    assert ticks_to_deg(23, j) == pytest.approx(90.0)
    assert limits_deg(j) == pytest.approx((-90.0, 90.0))
    assert tick_rad(j) == pytest.approx(math.radians(ticks_to_deg(127, j) - ticks_to_deg(128, j)))


def test_quaternion_of_known_rotations():
    assert quaternion_of_rows(np.eye(3).tolist()) == pytest.approx((0, 0, 0, 1))
    rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    s = math.sqrt(0.5)
    assert quaternion_of_rows(rz.tolist()) == pytest.approx((0, 0, s, s))
    flip = np.diag([1.0, -1, -1])
    assert quaternion_of_rows(flip.tolist()) == pytest.approx((1, 0, 0, 0))


class TestServos:
    def bank(self, speed_ms=20):
        j = JointCfg(name="j1", sign=1)
        return ServoBank([j], [speed_ms], [0.0], t0=0.0), j

    def test_steps_one_tick_per_period_never_jumps(self):
        bank, _j = self.bank()
        bank.set_target_ticks(0, 138)  # 10 ticks away
        seen = []
        for k in range(1, 30):
            bank.advance(k * 0.01)
            seen.append(bank.ticks[0])
        assert all(0 <= b - a <= 1 for a, b in itertools.pairwise(seen))
        bank2, _ = self.bank()
        bank2.set_target_ticks(0, 138)
        bank2.advance(0.1)  # 100 ms at 20 ms a tick: 5 ticks
        assert bank2.ticks[0] == 133
        bank2.advance(1.0)
        assert bank2.ticks[0] == 138 and bank2.moving == [False]

    def test_speed_in_degrees_per_second(self):
        bank, _j = self.bank(speed_ms=10)
        bank.set_targets_deg([60.0])
        bank.advance(0.5)
        # 1000/10 ticks/s × 90/105 °/tick = 85.7 °/s → 42.9° in 0.5 s
        assert bank.degrees[0] == pytest.approx(50 * 90 / 105, abs=90 / 105)

    def test_clamps_to_the_joints_range(self):
        bank, j = self.bank()
        bank.set_target_ticks(0, 255)
        bank.advance(100.0)
        assert bank.ticks[0] == j.max

    def test_stop_holds(self):
        bank, _ = self.bank()
        bank.set_target_ticks(0, 200)
        bank.advance(0.1)
        bank.stop()
        held = bank.ticks[0]
        bank.advance(5.0)
        assert bank.ticks[0] == held


def test_mount_from_rig_file():
    assert rig_mount(Rig()).offset == (-0.03, 0.035, 0.0)


def pioneer_closed_form(pose: PlanarPose, mount: CameraMount) -> np.ndarray | None:
    """The Pioneer Arm's planar IK written out for its own link lengths: the oracle the
    DH-general solution must equal."""
    mx, my, _ = mount.offset
    wrist_r, wrist_z = pose.reach - my - L1, pose.height + mx + L5
    d = (wrist_r**2 + wrist_z**2 - L2**2 - L4**2) / (2 * L2 * L4)
    if not -1.0 <= d <= 1.0:
        return None
    t3 = -math.acos(d)
    t2 = math.atan2(wrist_z, wrist_r) - math.atan2(L4 * math.sin(t3), L2 + L4 * math.cos(t3))
    return np.array([pose.yaw, t2, t3, 0.0, -math.pi / 2 - t2 - t3])


@settings(max_examples=100, deadline=None, derandomize=True)
@given(yaw=st.floats(-1.2, 1.2), reach=st.floats(0.2, 0.45), height=st.floats(-0.3, 0.0))
def test_the_general_planar_ik_is_the_pioneers_closed_form(yaw, reach, height):
    pose = PlanarPose(yaw, reach, height)
    general, written = planar_ik(pose, MOUNT), pioneer_closed_form(pose, MOUNT)
    assert (general is None) == (written is None)
    if general is not None:
        assert general == pytest.approx(written, abs=1e-9)


SO101 = load_rig(RIGS / "so101.toml")
SO101_MOUNT = rig_mount(SO101)


def test_so101_home_looks_down_from_its_published_geometry():
    pose = camera_pose(home_rad(SO101), SO101_MOUNT)
    assert pose[:3, 2] == pytest.approx([0, 0, -1], abs=1e-5)  # optical axis down
    assert pose[:3, 1] == pytest.approx([-1, 0, 0], abs=1e-5)  # image down → toward base
    assert pose[:3, 0] == pytest.approx([0, -1, 0], abs=1e-5)  # image right → robot's right
    assert pose[:3, 3] == pytest.approx([0.20, 0, 0.0], abs=1e-4)
    # stretched out level, the jaw tips are the sum of the links ahead of the pan axis
    tip = end_effector([0, 0, 0, 0, 0], rig_mount(SO101).arm)[:3, 3]
    assert tip == pytest.approx([0.0304 + 0.116 + 0.135 + 0.1592, 0, 0], abs=1e-9)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(yaw=st.floats(-1.5, 1.5), reach=st.floats(0.15, 0.26), height=st.floats(-0.085, 0.02))
def test_so101_planar_ik_round_trip(yaw, reach, height):
    q = planar_ik(PlanarPose(yaw, reach, height), SO101_MOUNT)
    assert q is not None and q[4] == 0.0  # the roll joint stays at 0
    pose = camera_pose(q, SO101_MOUNT)
    assert pose[:3, 2] == pytest.approx([0, 0, -1], abs=1e-9)
    back = planar_pose(q, SO101_MOUNT)
    assert (back.yaw, back.reach, back.height) == pytest.approx((yaw, reach, height), abs=1e-9)


def test_so101_limits_follow_the_servo_steps():
    limits = rig_limits(SO101)
    assert np.degrees(limits.low[1]) == pytest.approx((910 - 1024) * 360 / 4096)
    assert np.degrees(limits.high[2]) == pytest.approx((3152 - 3072) * 360 / 4096)
    assert limits.contains(home_rad(SO101))


@pytest.mark.parametrize(("change", "says"), [
    ({"pitch_joints": [2, 3, 3]}, "pitch_joints and roll_joint"),
    ({"camera_axes": ["x", "x", "z"]}, "three different axes"),
    ({"camera_axes": ["x", "z", "y"]}, "right-handed"),
    ({"dh": [[0, 0, 0.07, 0], [0, 0, 0.16, 0], [90, 0, 0, 90], [0, 0.14, 0, -90],
             [-90, 0, 0.11, 0]]}, "not a pitch joint"),
])
def test_a_kinematics_table_the_planar_mapping_cannot_use_is_one_clear_line(tmp_path, change,
                                                                             says):
    import tomli_w

    from hgtool.errors import BadInput

    path = tmp_path / "rig.toml"
    path.write_text(tomli_w.dumps({"arm": {"kinematics": change}}))
    with pytest.raises(BadInput) as err:
        load_rig(path)
    assert says in str(err.value) and "\n" not in str(err.value)
    assert "arm.kinematics" in str(err.value)


@pytest.mark.parametrize("rig", [Rig(), SO101], ids=["pioneer", "so101"])
def test_the_batched_kinematics_are_the_scalar_ones(rig):
    """Forward kinematics to the last bit; the IK within 1e-12 rad (numpy's arctan2 and
    arccos may differ from math's by an ulp)."""
    from hgtool.arm_model import camera_poses, planar_ik_batch, planar_poses

    mount = rig_mount(rig)
    q = np.random.default_rng(0).uniform(-1.2, 1.2, (50, 5))
    assert np.array_equal(camera_poses(q, mount), np.array([camera_pose(p, mount) for p in q]))
    yaw, reach, height = planar_poses(q, mount)
    singles = [planar_pose(p, mount) for p in q]
    assert np.array_equal(np.column_stack([yaw, reach, height]),
                          [[s.yaw, s.reach, s.height] for s in singles])
    home = planar_pose(home_rad(rig), mount)
    reaches = home.reach + np.linspace(-0.5, 0.1, 25)  # some beyond reach
    batch = planar_ik_batch(np.full(25, 0.2), reaches, np.full(25, home.height), mount)
    for r, row in zip(reaches, batch, strict=True):
        one = planar_ik(PlanarPose(0.2, float(r), home.height), mount)
        assert (one is None and np.isnan(row).all()) or np.allclose(row, one, rtol=0, atol=1e-12)


@pytest.mark.parametrize("rig", [Rig(), SO101], ids=["pioneer", "so101"])
def test_one_poses_fingertip_height_is_the_batchs_to_the_bit(rig):
    """The floor gate's scalar path must gate exactly where the batch (the teacher's) does."""
    arm = rig_mount(rig).arm
    q = np.random.default_rng(3).uniform(-2.5, 2.5, (2000, 6))  # a gripper angle after the joints
    batch = fingertip_heights(q, arm, -0.1)
    assert [fingertip_height(p, arm, -0.1) for p in q] == batch.tolist()
    frames = arm.link_frames(q[0, :5])
    assert not frames[-1].flags.writeable  # shared between a tick's callers: read-only
