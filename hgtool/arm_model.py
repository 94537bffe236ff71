"""Arm kinematics from a DH table: forward kinematics of the links and the eye-in-hand
camera, the closed-form inverse kinematics of the planar centring motion, joint limits.

Any 5-joint arm of the shape hgtool drives: joint 1 turns the base about the vertical,
three parallel horizontal "pitch" joints (shoulder, elbow, wrist) fold the arm in the
vertical plane, one "roll" joint turns the gripper about its axis. The rig file's
``[arm.kinematics]`` gives its standard DH table, which joints pitch and roll, and how the
camera's axes sit in the last frame; the default is the Pioneer Arm's.

The Pioneer Arm (radians, standard DH, Player's ``kinecalc`` link lengths): θ1 base yaw,
θ2 shoulder pitch, θ3 elbow pitch, θ4 wrist roll, θ5 wrist pitch. Positive θ2, θ3, θ5
raise the arm.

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
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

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


Rows = tuple[tuple[float, ...], ...]  # a 4×4 pose as plain floats, row by row


def _dh_rows(theta: float, d: float, a: float, alpha: float) -> Rows:
    """Rz(θ) · Tz(d) · Tx(a) · Rx(α), as the rows of a 4×4 matrix."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return (
        (ct, -st * ca, st * sa, a * ct),
        (st, ct * ca, -ct * sa, a * st),
        (0.0, sa, ca, d),
        (0.0, 0.0, 0.0, 1.0),
    )


def axes_matrix(axes: Sequence[str]) -> np.ndarray:
    """The camera's axes (x right, y down, z optical) named in the gripper frame's: e.g.
    ("z", "-y", "x") is x_cam = z, y_cam = −y, z_cam = x, as a rotation (columns)."""
    r = np.zeros((3, 3))
    for col, name in enumerate(axes):
        sign = -1.0 if name.startswith("-") else 1.0
        r["xyz".index(name.lstrip("+-"))][col] = sign
    if not math.isclose(float(np.linalg.det(r)), 1.0):
        raise ValueError(f"camera axes {list(axes)} are not a right-handed frame")
    return r


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class ArmKinematics:
    """One arm's geometry: its DH table (θ offset, d, a, α per joint, rad and m), the
    names of its link frames, which joints pitch (shoulder, elbow, wrist) and roll (all
    0-based), and the camera's axes in the last frame."""

    dh: tuple[tuple[float, float, float, float], ...] = DH
    links: tuple[str, ...] = LINKS
    pitch_joints: tuple[int, int, int] = (1, 2, 4)
    roll_joint: int = 3
    camera_axes: tuple[str, str, str] = ("z", "-y", "x")

    def joint_transforms(self, q: Vector) -> tuple[Rows, ...]:
        """Each frame's pose in the one before it, for joint angles ``q`` (rad), as plain
        floats (what /tf is made of: a writer process takes them for a tenth of what it
        costs to pickle arrays)."""
        return _chain(self.dh, _angles(q))[0]

    def link_frames(self, q: Vector) -> list[np.ndarray]:
        """Poses (4×4, base frame, read-only) of frames 1..n for joint angles ``q`` (rad)."""
        return list(_chain(self.dh, _angles(q))[1])

    def link_frames_batch(self, q: np.ndarray) -> np.ndarray:
        """:meth:`link_frames` for many poses at once: ``q`` (T, n) → (T, n, 4, 4)."""
        q = np.asarray(q, dtype=float)
        pose = np.broadcast_to(np.eye(4), (len(q), 4, 4))
        out = np.empty((len(q), len(self.dh), 4, 4))
        for i, (offset, d, a, alpha) in enumerate(self.dh):
            ct, st = np.cos(q[:, i] + offset), np.sin(q[:, i] + offset)
            ca, sa = math.cos(alpha), math.sin(alpha)
            step = np.zeros((len(q), 4, 4))
            step[:, 0, 0], step[:, 0, 1], step[:, 0, 2], step[:, 0, 3] = ct, -st * ca, st * sa, a * ct
            step[:, 1, 0], step[:, 1, 1], step[:, 1, 2], step[:, 1, 3] = st, ct * ca, -ct * sa, a * st
            step[:, 2, 1], step[:, 2, 2], step[:, 2, 3], step[:, 3, 3] = sa, ca, d, 1.0
            pose = pose @ step
            out[:, i] = pose
        return out

    @cached_property
    def r_gripper_camera(self) -> np.ndarray:
        return axes_matrix(self.camera_axes)


PIONEER = ArmKinematics()


def _compose(dh: tuple[tuple[float, float, float, float], ...], q: tuple[float, ...]
             ) -> tuple[tuple[Rows, ...], tuple[np.ndarray, ...]]:
    """The DH steps for joint angles ``q`` (rows) and the link frames they compose to,
    read-only (every caller of :data:`_chain` shares them)."""
    rows = tuple(_dh_rows(qi + offset, d, a, alpha) for qi, (offset, d, a, alpha)
                 in zip(q, dh, strict=True))
    # every step's matrix in one array: one conversion of nested lists to an array costs
    # about what five do
    frames, pose = [], np.eye(4)
    for step in np.array(rows):
        pose = pose @ step
        pose.flags.writeable = False
        frames.append(pose)
    return rows, tuple(frames)


def _angles(q: Vector) -> tuple[float, ...]:
    """Joint angles as :data:`_chain` keys them: plain floats (an array's in one call, not
    element by element: half the cost, and the same numbers)."""
    return tuple(map(float, q.tolist() if isinstance(q, np.ndarray) else q))


# each pose's chain computed once: a tick asks for the same one several times (the camera's
# view, the detector's depth, /tf, /sim/truth)
_chain = lru_cache(maxsize=8)(_compose)


def link_frames(q: Vector, arm: ArmKinematics = PIONEER) -> list[np.ndarray]:
    """Poses (4×4, base frame) of the arm's frames 1..5 for joint angles ``q`` (rad)."""
    return arm.link_frames(q)


def end_effector(q: Vector, arm: ArmKinematics = PIONEER) -> np.ndarray:
    """Pose (4×4) of the gripper frame in the base frame."""
    return arm.link_frames(q)[-1]


def fingertip_heights(q: np.ndarray, arm: ArmKinematics, table_z: float) -> np.ndarray:
    """(T,) how high the fingertips (the gripper frame's origin) stand over a table at
    ``table_z`` (m, base frame), at each pose of ``q`` (T × the arm's joints, or more:
    a gripper's angle after them is left out)."""
    q = np.asarray(q, dtype=float)[:, : len(arm.dh)]
    return arm.link_frames_batch(q)[:, -1, 2, 3] - table_z


def fingertip_height(q: Vector, arm: ArmKinematics, table_z: float) -> float:
    """:func:`fingertip_heights` at one pose, to the bit (the same products, checked on
    200,000 poses), at a third of its cost: the floor gate bisects with it every step."""
    return float(_compose(arm.dh, _angles(q[: len(arm.dh)]))[1][-1][2, 3]) - table_z


@dataclass(frozen=True)
class PlanarChain:
    """The arm folded in its vertical plane with the camera looking straight down, in the
    plane's (reach, height) coordinates: the shoulder's pivot, the upper arm and forearm
    (length, direction at the zero pose), the wrist pivot → camera vector at the zero pose,
    the pitch that turns the camera from its zero-pose direction to straight down, and
    each pitch joint's sense (+1: a positive angle raises the arm)."""

    shoulder: tuple[float, float]
    upper: tuple[float, float]  # length, direction (rad)
    fore: tuple[float, float]
    camera: tuple[float, float]  # wrist pivot → camera at the zero pose
    down: float  # total pitch (rad) that points the camera straight down
    senses: tuple[float, float, float]

    @classmethod
    def of(cls, arm: ArmKinematics, in_gripper: np.ndarray) -> PlanarChain:
        """Read off the zero pose's forward kinematics (so any DH table of the shape works)."""
        frames = [np.eye(4), *arm.link_frames(np.zeros(len(arm.dh)))]
        pivots = [frames[j][[0, 2], 3] for j in arm.pitch_joints]  # joint j turns about z_{j-1}
        senses = []
        for j in arm.pitch_joints:
            along_y = float(frames[j][1, 2])
            if not math.isclose(abs(along_y), 1.0, abs_tol=1e-6):
                raise ValueError(f"joint {j + 1} is not a pitch joint: its axis is not horizontal "
                                 "across the arm at the zero pose")
            senses.append(-math.copysign(1.0, along_y))  # about +y, a positive angle lowers
        cam = frames[-1] @ in_gripper
        optical = cam[:3, 2]
        if abs(optical[1]) > 1e-6:
            raise ValueError("the camera does not look within the arm's plane at the zero pose")
        shoulder, elbow, wrist = pivots
        upper, fore = elbow - shoulder, wrist - elbow
        return cls(
            shoulder=(float(shoulder[0]), float(shoulder[1])),
            upper=(float(np.hypot(*upper)), math.atan2(upper[1], upper[0])),
            fore=(float(np.hypot(*fore)), math.atan2(fore[1], fore[0])),
            camera=(float(cam[0, 3] - wrist[0]), float(cam[2, 3] - wrist[1])),
            down=_wrap(-math.pi / 2 - math.atan2(optical[2], optical[0])),
            senses=(senses[0], senses[1], senses[2]),
        )


@dataclass(frozen=True)
class CameraMount:
    """The eye in hand: the arm it rides on and where it sits in the gripper frame (m)."""

    offset: tuple[float, float, float] = (-0.03, 0.035, 0.0)
    arm: ArmKinematics = field(default=PIONEER)

    def in_gripper(self) -> np.ndarray:
        """The camera's pose in the gripper frame (4×4; a copy)."""
        return self.pose_in_gripper.copy()

    @cached_property
    def pose_in_gripper(self) -> np.ndarray:
        """The camera's pose in the gripper frame (4×4), computed once: not to be changed."""
        pose = np.eye(4)
        pose[:3, :3] = self.arm.r_gripper_camera
        pose[:3, 3] = self.offset
        return pose

    @cached_property
    def rows_in_gripper(self) -> Rows:
        """:attr:`pose_in_gripper` as plain floats (what /tf takes)."""
        return tuple(map(tuple, self.pose_in_gripper.tolist()))

    @cached_property
    def planar(self) -> PlanarChain:
        return PlanarChain.of(self.arm, self.in_gripper())


def camera_pose(q: Vector, mount: CameraMount) -> np.ndarray:
    """Pose (4×4) of the camera frame (x right, y down in the image, z optical axis)."""
    return mount.arm.link_frames(q)[-1] @ mount.pose_in_gripper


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


def camera_poses(q: np.ndarray, mount: CameraMount) -> np.ndarray:
    """:func:`camera_pose` for many poses: ``q`` (T, n) → (T, 4, 4)."""
    return mount.arm.link_frames_batch(q)[:, -1] @ mount.pose_in_gripper


def planar_poses(q: np.ndarray, mount: CameraMount) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`planar_pose` for many poses: (yaw, reach, height), each (T,)."""
    p = camera_poses(q, mount)[:, :3, 3]
    yaw = np.asarray(q, dtype=float)[:, 0]
    return yaw, p[:, 0] * np.cos(yaw) + p[:, 1] * np.sin(yaw), p[:, 2]


def planar_ik_batch(yaw: np.ndarray, reach: np.ndarray, height: np.ndarray,
                    mount: CameraMount) -> np.ndarray:
    """:func:`planar_ik` for many poses at once: (T, n), a row of NaN where out of reach."""
    chain = mount.planar
    (sx, sz), (lu, u0), (lf, f0) = chain.shoulder, chain.upper, chain.fore
    cx, cz = chain.camera
    cd, sd = math.cos(chain.down), math.sin(chain.down)
    dx = np.asarray(reach, dtype=float) - (cd * cx - sd * cz) - sx
    dz = np.asarray(height, dtype=float) - (sd * cx + cd * cz) - sz
    c = (dx * dx + dz * dz - lu * lu - lf * lf) / (2 * lu * lf)
    ok = (c >= -1.0) & (c <= 1.0)
    bend = -np.arccos(np.where(ok, c, 0.0))
    psi_u = np.arctan2(dz, dx) - np.arctan2(lf * np.sin(bend), lu + lf * np.cos(bend))
    wrap = lambda a: (a + math.pi) % (2 * math.pi) - math.pi  # noqa: E731
    turn_u, turn_e = wrap(psi_u - u0), wrap(bend - (f0 - u0))
    k_s, k_e, k_w = chain.senses
    s, e, w = mount.arm.pitch_joints
    q = np.zeros((len(dx), len(mount.arm.dh)))
    q[:, 0] = yaw
    q[:, s], q[:, e], q[:, w] = turn_u / k_s, turn_e / k_e, wrap(chain.down - turn_u - turn_e) / k_w
    q[~ok] = np.nan
    return q


def planar_ik(pose: PlanarPose, mount: CameraMount) -> np.ndarray | None:
    """Joint angles (rad) that put the camera at ``pose`` looking straight down, elbow up,
    the roll joint at 0.

    Looking straight down fixes the last link's direction, so the wrist pivot lies a fixed
    vector from the camera: W = (reach, height) − R(δ)·c₀, δ the pitch that points the
    camera down and c₀ the wrist → camera vector at the zero pose. The shoulder → elbow →
    wrist triangle (upper arm l_u, forearm l_f) is then solved in the plane: the elbow's
    bend γ = −arccos((|D|² − l_u² − l_f²) / (2 l_u l_f)) with D = W − shoulder (elbow up),
    the upper arm's direction ψ_u = atan2(D) − atan2(l_f sin γ, l_u + l_f cos γ), and the
    wrist takes what is left of δ. ``None`` when the pose is out of reach.
    """
    chain = mount.planar
    (sx, sz), (lu, u0), (lf, f0) = chain.shoulder, chain.upper, chain.fore
    cx, cz = chain.camera
    cd, sd = math.cos(chain.down), math.sin(chain.down)
    dx = pose.reach - (cd * cx - sd * cz) - sx
    dz = pose.height - (sd * cx + cd * cz) - sz
    c = (dx * dx + dz * dz - lu * lu - lf * lf) / (2 * lu * lf)
    if not -1.0 <= c <= 1.0:
        return None
    bend = -math.acos(c)  # elbow up: the forearm bends down from the upper arm
    psi_u = math.atan2(dz, dx) - math.atan2(lf * math.sin(bend), lu + lf * math.cos(bend))
    turn_u, turn_e = _wrap(psi_u - u0), _wrap(bend - (f0 - u0))
    k_s, k_e, k_w = chain.senses
    q = np.zeros(len(mount.arm.dh))
    s, e, w = mount.arm.pitch_joints
    q[0] = pose.yaw
    q[s], q[e], q[w] = turn_u / k_s, turn_e / k_e, _wrap(chain.down - turn_u - turn_e) / k_w
    return q


@dataclass(frozen=True)
class JointLimits:
    """Per-joint angle limits (rad), lowest and highest."""

    low: np.ndarray
    high: np.ndarray

    def contains(self, q: Vector) -> bool:
        # in Python floats: numpy's reductions cost more than the comparisons of 5 angles
        low, high = self._bounds
        return all(lo <= x <= hi for lo, x, hi in zip(low, np.asarray(q, float).tolist(), high,
                                                       strict=True))

    @cached_property
    def _bounds(self) -> tuple[list[float], list[float]]:
        return (self.low - 1e-9).tolist(), (self.high + 1e-9).tolist()

    def clamp(self, q: Vector) -> np.ndarray:
        return np.clip(np.asarray(q, dtype=float), self.low, self.high)

