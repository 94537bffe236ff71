"""The rig's geometry as the rig file gives it: the camera's intrinsics and mount, the
joints' limits and the home pose. Real rigs and the simulation share it; nothing here
knows about simulated devices."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hgtool.arm_model import ArmKinematics, CameraMount, JointLimits
from hgtool.joints import limits_deg, servo_params, ticks_to_deg
from hgtool.pinhole import Intrinsics

if TYPE_CHECKING:
    from hgtool.rig import ArmCfg, KinematicsCfg, Rig


def rig_intrinsics(rig: Rig) -> Intrinsics:
    """The camera's pinhole model from its size and diagonal field of view."""
    return Intrinsics.from_fov(rig.camera.width, rig.camera.height, rig.camera.fov_diag_deg)


def arm_kinematics(arm: ArmCfg) -> ArmKinematics:
    """The arm's DH model from ``[arm.kinematics]``."""
    return kinematics(arm.kinematics)


def kinematics(k: KinematicsCfg) -> ArmKinematics:
    """A ``[arm.kinematics]`` table as the model (degrees → radians, joints 0-based)."""
    p1, p2, p3 = (j - 1 for j in k.pitch_joints)
    a1, a2, a3 = k.camera_axes
    return ArmKinematics(
        dh=tuple((math.radians(t), d, a, math.radians(al)) for t, d, a, al in k.dh),
        links=tuple(k.links), pitch_joints=(p1, p2, p3), roll_joint=k.roll_joint - 1,
        camera_axes=(a1, a2, a3))


def arm_mount(arm: ArmCfg) -> CameraMount:
    """The eye in hand: this arm, the camera where ``[arm] camera_offset_m`` puts it."""
    o = arm.camera_offset_m
    return CameraMount((o[0], o[1], o[2]), arm_kinematics(arm))


def rig_mount(rig: Rig) -> CameraMount:
    """The rig's camera on its arm's gripper."""
    return arm_mount(rig.arm)


def rig_limits(rig: Rig) -> JointLimits:
    """Limits (rad) of joints 1..5 from the rig's joint table (a real arm's own limits,
    where it tells them, take precedence: see the drivers' ``limits``)."""
    lows, highs = zip(*(limits_deg(j) for j in servo_params(rig.arm)[:5]), strict=True)
    return JointLimits(np.radians(lows), np.radians(highs))


def rig_geometry(rig: Rig) -> tuple[Intrinsics, CameraMount, JointLimits]:
    """The camera's intrinsics, its mount and the joints' limits, as the rig file gives
    them: what placing the object and judging a place take."""
    return rig_intrinsics(rig), rig_mount(rig), rig_limits(rig)


def gripper_stroke_rad(rig: Rig) -> tuple[float, float]:
    """The gripper joint's (closed, open) angles (rad), from its step range."""
    g = servo_params(rig.arm)[5]
    closed, opened = sorted(math.radians(ticks_to_deg(v, g)) for v in (g.min, g.max))
    return closed, opened


def home_rad(rig: Rig) -> np.ndarray:
    """The home pose θ_1..θ_5 (rad)."""
    return np.radians(rig.arm.home_deg)
