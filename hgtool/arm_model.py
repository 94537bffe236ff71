"""Pioneer Arm kinematics: forward kinematics of the end-effector and the eye-in-hand camera,
inverse kinematics for the planar centring motion, and joint limits.

Joints (radians, standard DH, Player's ``kinecalc`` link lengths): θ1 base yaw, θ2 shoulder
pitch, θ3 elbow pitch, θ4 wrist roll, θ5 wrist pitch. Positive θ2, θ3, θ5 raise the arm.

    i | θ          | d       | a       | α
    1 | θ1         | 0       | 0.06875 | +90°
    2 | θ2         | 0       | 0.16    | 0
    3 | θ3 + 90°   | 0       | 0       | +90°
    4 | θ4         | 0.13775 | 0       | −90°
    5 | θ5 − 90°   | 0       | 0.11321 | 0

Base frame: x forward, y left, z up, origin on the base's yaw axis at shoulder height. At
the zero pose the arm points straight forward (reach 0.480 m). The end-effector frame (5)
has x along the gripper's approach direction. The camera looks along that direction; its
image "up" is the gripper frame's −y, so that with the gripper pointing down the image's
up is away from the base and the image's right is the robot's right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# joint angles (rad) or any such vector: a list, a tuple or an array
Vector = Sequence[float] | np.ndarray

L1, L2, L3, L4, L5 = 0.06875, 0.16, 0.0, 0.13775, 0.11321
# (θ offset, d, a, α) per joint
DH = (
    (0.0, 0.0, L1, math.pi / 2),
    (0.0, 0.0, L2, 0.0),
    (math.pi / 2, 0.0, 0.0, math.pi / 2),
    (0.0, L4, 0.0, -math.pi / 2),
    (-math.pi / 2, 0.0, L5, 0.0),
)
LINKS = ("link1", "link2", "link3", "link4", "gripper")

# Camera axes in the gripper frame: x_cam = z5, y_cam = −y5, z_cam (optical axis) = x5.
R_GRIPPER_CAMERA = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Rz(θ) · Tz(d) · Tx(a) · Rx(α)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def link_frames(q: Vector) -> list[np.ndarray]:
    """Poses (4×4, base frame) of frames 1..5 for joint angles ``q`` (rad, 5 values)."""
    frames = []
    pose = np.eye(4)
    for qi, (offset, d, a, alpha) in zip(q, DH, strict=True):
        pose = pose @ dh_transform(qi + offset, d, a, alpha)
        frames.append(pose)
    return frames


def end_effector(q: Vector) -> np.ndarray:
    """Pose (4×4) of the gripper frame in the base frame."""
    return link_frames(q)[-1]


@dataclass(frozen=True)
class CameraMount:
    """Where the camera sits in the gripper frame (m)."""

    offset: tuple[float, float, float] = (-0.03, 0.035, 0.0)

    def in_gripper(self) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = R_GRIPPER_CAMERA
        pose[:3, 3] = self.offset
        return pose


def camera_pose(q: Vector, mount: CameraMount) -> np.ndarray:
    """Pose (4×4) of the camera frame (x right, y down in the image, z optical axis)."""
    return end_effector(q) @ mount.in_gripper()


@dataclass(frozen=True)
class PlanarPose:
    """The planar task's coordinates: base yaw, and the camera's reach and height."""

    yaw: float  # rad
    reach: float  # m, camera position along the arm's vertical plane
    height: float  # m, camera z in the base frame


def planar_pose(q: Vector, mount: CameraMount) -> PlanarPose:
    """The planar coordinates of pose ``q`` (exact when the camera looks straight down)."""
    p = camera_pose(q, mount)[:3, 3]
    yaw = q[0]
    return PlanarPose(yaw=yaw, reach=p[0] * math.cos(yaw) + p[1] * math.sin(yaw), height=p[2])


def planar_ik(pose: PlanarPose, mount: CameraMount) -> np.ndarray | None:
    """Joint angles (rad) that put the camera at ``pose`` looking straight down, elbow up.

    With the gripper pointing down (θ4 = 0, θ2 + θ3 + θ5 = −90°) the gripper frame's x is
    world-down and its y points away from the base, so the camera offset (m_x, m_y, m_z)
    is m_y outward and m_x down; the wrist sits L5 above the gripper frame's origin. The
    shoulder-elbow-wrist triangle is then solved in the arm's vertical plane. ``None``
    when the pose is out of reach.
    """
    mx, my, _ = mount.offset
    wrist_r = pose.reach - my - L1
    wrist_z = pose.height + mx + L5
    d = (wrist_r**2 + wrist_z**2 - L2**2 - L4**2) / (2 * L2 * L4)
    if not -1.0 <= d <= 1.0:
        return None
    t3 = -math.acos(d)  # elbow up: the forearm bends down from the upper arm
    t2 = math.atan2(wrist_z, wrist_r) - math.atan2(L4 * math.sin(t3), L2 + L4 * math.cos(t3))
    t5 = -math.pi / 2 - t2 - t3
    return np.array([pose.yaw, t2, t3, 0.0, t5])


@dataclass(frozen=True)
class JointLimits:
    """Per-joint angle limits (rad), lowest and highest."""

    low: np.ndarray
    high: np.ndarray

    def contains(self, q: Vector) -> bool:
        q = np.asarray(q)
        return bool(np.all(q >= self.low - 1e-9) and np.all(q <= self.high + 1e-9))

    def clamp(self, q: Vector) -> np.ndarray:
        return np.clip(np.asarray(q, dtype=float), self.low, self.high)


def rotation_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix as a unit quaternion (x, y, z, w)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        return ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    i = int(np.argmax([r[0, 0], r[1, 1], r[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
    quat = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
    quat[i] = s / 4
    quat[j] = (r[j, i] + r[i, j]) / s
    quat[k] = (r[k, i] + r[i, k]) / s
    return (quat[0], quat[1], quat[2], quat[3])
