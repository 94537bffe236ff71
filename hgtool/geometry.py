"""The rig's geometry as the rig file gives it: the camera's intrinsics and mount, the
joints' limits and the home pose. Real rigs and the simulation share it; nothing here
knows about simulated devices."""

from __future__ import annotations

import numpy as np

from hgtool.arm_model import CameraMount, JointLimits
from hgtool.joints import limits_deg
from hgtool.pinhole import Intrinsics
from hgtool.rig import Rig


def rig_intrinsics(rig: Rig) -> Intrinsics:
    """The camera's pinhole model from its size and diagonal field of view."""
    return Intrinsics.from_fov(rig.camera.width, rig.camera.height, rig.camera.fov_diag_deg)


def rig_mount(rig: Rig) -> CameraMount:
    """Where the camera sits on the gripper (``[arm] camera_offset_m``)."""
    o = rig.arm.camera_offset_m
    return CameraMount((o[0], o[1], o[2]))


def rig_limits(rig: Rig) -> JointLimits:
    """Limits (rad) of joints 1..5 from the rig's joint table (a real arm's own limits,
    where it tells them, take precedence: see the drivers' ``limits``)."""
    lows, highs = zip(*(limits_deg(j) for j in rig.arm.joints[:5]), strict=True)
    return JointLimits(np.radians(lows), np.radians(highs))


def home_rad(rig: Rig) -> np.ndarray:
    """The home pose θ_1..θ_5 (rad)."""
    return np.radians(rig.arm.home_deg)
