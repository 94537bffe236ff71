"""The stick for ``--task grasp``: the centring plane, and the three axes a pick needs.

- x, y: the planar mapping (base yaw, the camera's reach), camera looking straight down.
- throttle: the camera's height (up positive), at ``[grasp] height_rate_m_s``; the
  fingertips never go below ``clearance_m`` over the table (the person feels the arm stop).
- twist: the jaws turn about their approach axis (the arm's roll joint), ``roll_rate_deg_s``.
- the grip button (``[grasp] grip_button``): each press closes the jaws, or opens them; they
  move at ``grip_rate_s`` for a full stroke.

A SideWinder FF2 has all four axes; a gamepad's second stick gives twist and throttle.

The grasp point: the jaws' centre line runs along the camera's optical axis, offset by the
camera's place on the gripper, so at the depth ``d`` the object lies at it is seen at
``(c_x + f·x_t/d, c_y + f·y_t/d)``, (x_t, y_t) the tool point in the camera's frame. That is
where the object must be in the image for the jaws to come down around it; the depth comes
from the object's apparent size (the detector's ``depth_m``), so a real rig has it too.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from hgtool.arm_model import CameraMount, JointLimits, PlanarPose
from hgtool.drivers.base import JoystickState, deadzone
from hgtool.errors import BadInput
from hgtool.guidance.mapping import PlanarMapping
from hgtool.guidance.vision import Target
from hgtool.pinhole import Intrinsics
from hgtool.rig import GraspCfg, MappingCfg


def tool_in_camera(mount: CameraMount) -> np.ndarray:
    """The tool point (the jaws' centre at their tips) in the camera's frame (m)."""
    inv = np.linalg.inv(mount.in_gripper())
    return inv[:3, 3]


def grasp_point_px(mount: CameraMount, intrinsics: Intrinsics, depth_m: float) -> tuple[float, float]:
    """Where (px from the image centre) an object at ``depth_m`` must be seen for the jaws
    to come down around it."""
    x, y, _ = tool_in_camera(mount)
    d = max(depth_m, 1e-3)
    return (intrinsics.f * x / d, intrinsics.f * y / d)


def jaw_axis_yaws(mount: CameraMount, grips: np.ndarray) -> np.ndarray:
    """The jaws' closing axis (the image's right) as a yaw in the table's plane (rad), for
    each gripper frame of ``grips`` (T×4×4, base frame)."""
    right = grips[:, :3, :3] @ mount.arm.r_gripper_camera[:, 0]
    return np.arctan2(right[:, 1], right[:, 0])


def jaw_axis_yaw(mount: CameraMount, grip: np.ndarray) -> float:
    """:func:`jaw_axis_yaws` for one gripper frame (4×4)."""
    right = grip[:3, :3] @ mount.arm.r_gripper_camera[:, 0]
    return math.atan2(right[1], right[0])


def twist_sign(mount: CameraMount, q: np.ndarray) -> float:
    """Which way (±1) turning the roll joint up turns the jaws' closing axis, from pose
    ``q`` (j1..j5, rad): what a person learns from the view turning as they twist."""
    turned = np.array(q[:5], dtype=float)
    turned[mount.arm.roll_joint] += 0.01
    a, b = (jaw_axis_yaw(mount, mount.arm.link_frames(p)[-1]) for p in (np.asarray(q[:5]), turned))
    return 1.0 if math.remainder(b - a, 2 * math.pi) > 0 else -1.0


def jaws_gap(grasp: GraspCfg, gripper_rad: tuple[float, float], angle: float) -> float:
    """The gap between the fingers (m) at gripper angle ``angle`` (rad), ``gripper_rad`` its
    (closed, open) ends: from 0 closed to ``open_width_m`` open."""
    closed, opened = gripper_rad
    share = (angle - closed) / (opened - closed)
    return grasp.open_width_m * min(max(float(share), 0.0), 1.0)


class GraspAim:
    """The target re-expressed from the grasp point instead of the image centre, for the
    guidance once a grasp trial is centred; the depth from the object's apparent size (the
    last one measured, while the object is cut by the image's border)."""

    def __init__(self, mount: CameraMount, intrinsics: Intrinsics) -> None:
        self.mount, self.intrinsics = mount, intrinsics
        self.depth: float | None = None

    def __call__(self, target: Target) -> Target:
        if not target.detected:
            return target
        if math.isfinite(target.depth_m) and target.depth_m > 0:
            self.depth = target.depth_m
        if self.depth is None:
            return target
        gu, gv = grasp_point_px(self.mount, self.intrinsics, self.depth)
        return replace(target, u=target.u - gu, v=target.v - gv,
                       offset_u=target.offset_u - gu, offset_v=target.offset_v - gv)


def check_grasp_arm(mount: CameraMount) -> None:
    """The jaws must turn about their approach axis while the camera looks down: the roll
    joint has to be the chain's last. A roll about the forearm (the Pioneer Arm's, before
    its wrist pitch) cannot turn the jaws about the vertical without tilting them."""
    arm = mount.arm
    if arm.roll_joint != len(arm.dh) - 1:
        raise BadInput(f"--task grasp: this arm's roll joint ({arm.roll_joint + 1}) turns the "
                       "forearm, not the jaws about their approach, so they cannot be squared "
                       "to the object while looking down; use an arm whose last joint rolls "
                       "the jaws (e.g. --config so101)")


class GraspMapping(PlanarMapping):
    """The planar mapping plus height, roll and the jaws; ``step`` gives six angles (rad):
    joints 1-5 and the gripper."""

    def __init__(self, cfg: MappingCfg, grasp: GraspCfg, mount: CameraMount, limits: JointLimits,
                 gripper_rad: tuple[float, float], floor_m: float, grip_button: str) -> None:
        """``gripper_rad``: the gripper joint's (closed, open) angles; ``floor_m``: the table's
        height (base frame)."""
        check_grasp_arm(mount)
        super().__init__(cfg, mount, limits)
        self.grasp, self.grip_button = grasp, grip_button
        self.closed_rad, self.open_rad = gripper_rad
        # the camera stands this far above the fingertips when it looks straight down
        self.tip_below_camera = float(tool_in_camera(mount)[2])
        self.floor_m = floor_m + grasp.clearance_m + self.tip_below_camera
        self.roll_low = float(limits.low[mount.arm.roll_joint])
        self.roll_high = float(limits.high[mount.arm.roll_joint])
        self.ceiling_m = 0.0
        self.roll = 0.0
        self.grip = self.grip_target = self.open_rad
        self._pressed = False

    def reset(self, q: np.ndarray) -> None:
        super().reset(np.asarray(q[:5], dtype=float))
        self.ceiling_m = self.pose.height
        self.roll = float(q[self.mount.arm.roll_joint])
        self.grip = self.grip_target = float(q[5]) if len(q) > 5 else self.open_rad
        self._pressed = False

    def step(self, js: JoystickState, dt: float) -> np.ndarray:
        g = self.grasp
        climb = deadzone(js.throttle, self.cfg.deadzone) * g.height_rate_m_s * dt
        if climb:
            height = min(max(self.pose.height + climb, self.floor_m), self.ceiling_m)
            q = self._solve(PlanarPose(self.pose.yaw, self.pose.reach, height))
            if q is not None:
                self.pose, self.q = PlanarPose(self.pose.yaw, self.pose.reach, height), q
        q5 = super().step(js, dt).copy()
        turn = deadzone(js.twist, self.cfg.deadzone) * math.radians(g.roll_rate_deg_s) * dt
        self.roll = min(max(self.roll + turn, self.roll_low), self.roll_high)
        q5[self.mount.arm.roll_joint] = self.roll
        pressed = self.grip_button in js.buttons
        if pressed and not self._pressed:  # each press: close, or open
            closing = self.grip_target != self.closed_rad
            self.grip_target = self.closed_rad if closing else self.open_rad
        self._pressed = pressed
        rate = abs(self.open_rad - self.closed_rad) / g.grip_rate_s * dt
        self.grip += min(max(self.grip_target - self.grip, -rate), rate)
        return np.append(q5, self.grip)
