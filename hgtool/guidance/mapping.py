"""Teleoperation mapping: stick deflection → arm motion, joint limits always held.

- ``planar``: the paper's centring task with one plane constrained. Stick x turns the base
  (right: the camera moves right), stick y changes the camera's reach (forward: away from
  the base), at constant camera height with the camera kept looking straight down,
  through :func:`hgtool.arm_model.planar_ik`.
- ``joint``: each configured axis drives one joint's rate.

Deflections inside the deadzone are zero; beyond it they are rescaled to start from zero,
so that there is no jump at its edge.
"""

from __future__ import annotations

import math

import numpy as np

from hgtool.arm_model import (
    CameraMount,
    JointLimits,
    PlanarPose,
    planar_ik,
    planar_ik_batch,
    planar_pose,
    planar_poses,
)
from hgtool.drivers.base import JoystickState, deadzone
from hgtool.rig import MappingCfg


class PlanarMapping:
    def __init__(self, cfg: MappingCfg, mount: CameraMount, limits: JointLimits) -> None:
        self.cfg = cfg
        self.mount = mount
        self.limits = limits
        self.pose = PlanarPose(0.0, 0.0, 0.0)
        self.q = np.zeros(5)

    def reset(self, q: np.ndarray) -> None:
        """Start from pose ``q`` (rad): its camera height is kept from here on."""
        self.pose = planar_pose(q, self.mount)
        self.q = np.asarray(q, dtype=float).copy()

    def _solve(self, pose: PlanarPose) -> np.ndarray | None:
        q = planar_ik(pose, self.mount)
        return q if q is not None and self.limits.contains(q) else None

    def step(self, js: JoystickState, dt: float) -> np.ndarray:
        cfg = self.cfg
        dx, dy = deadzone(js.x, cfg.deadzone), deadzone(js.y, cfg.deadzone)
        if dx == 0.0 and dy == 0.0:
            return self.q
        yaw = self.pose.yaw - dx * math.radians(cfg.yaw_rate_deg_s) * dt
        yaw = min(max(yaw, self.limits.low[0]), self.limits.high[0])
        reach = self.in_range(self.pose.reach + dy * cfg.reach_rate_m_s * dt)
        # take the whole move if it is allowed, else whichever single axis is
        for pose in (PlanarPose(yaw, reach, self.pose.height),
                     PlanarPose(yaw, self.pose.reach, self.pose.height),
                     PlanarPose(self.pose.yaw, reach, self.pose.height)):
            q = self._solve(pose)
            if q is not None:
                self.pose, self.q = pose, q
                break
        return self.q

    def in_range(self, reach: float) -> float:
        """``reach`` (m) clipped to the mapping's ``reach_min_m..reach_max_m``."""
        return min(max(reach, self.cfg.reach_min_m), self.cfg.reach_max_m)

    def on_plane(self, q: np.ndarray) -> np.ndarray | None:
        """Pose ``q`` put on the mapping's plane: the camera where ``q`` puts it, looking
        straight down, its reach in range (None where no pose there reaches; joint limits
        are the caller's to hold)."""
        here = planar_pose(q, self.mount)
        return planar_ik(PlanarPose(here.yaw, self.in_range(here.reach), here.height), self.mount)

    def move(self, q: np.ndarray, js: JoystickState, dt: float,
             height: float | None = None) -> np.ndarray:
        """The change of the joint angles this stick asks for from pose ``q``, which may be
        a little off the mapping's plane (where a learned policy may stand): the camera's
        planar pose (base yaw, reach) moved by the stick, its height moved toward
        ``height`` (default: kept) no faster than the reach rate, solved back onto the plane
        (camera looking straight down). A push further beyond a reach limit moves nothing
        along the reach; where a joint's limit forbids the pose, the nearest reach toward
        the middle that the arm can take."""
        cfg = self.cfg
        here = planar_pose(q, self.mount)
        dx, dy = deadzone(js.x, cfg.deadzone), deadzone(js.y, cfg.deadzone)
        reach = here.reach + dy * cfg.reach_rate_m_s * dt
        if (dy > 0 and here.reach >= cfg.reach_max_m) or (dy < 0 and here.reach <= cfg.reach_min_m):
            reach = here.reach
        rate = cfg.reach_rate_m_s * dt
        z = here.height if height is None else here.height + min(max(height - here.height, -rate), rate)
        yaw = here.yaw - dx * math.radians(cfg.yaw_rate_deg_s) * dt
        there = self._solve(PlanarPose(yaw, reach, z))
        back = math.copysign(rate, (cfg.reach_min_m + cfg.reach_max_m) / 2 - reach)
        for k in range(1, 60):  # a frame's reach travel at a time, toward the middle
            if there is not None:
                break
            there = self._solve(PlanarPose(yaw, reach + k * back, z))
        q = np.asarray(q, dtype=float)
        return np.zeros(len(q)) if there is None else there - q


    def moves(self, q: np.ndarray, sticks: np.ndarray, dt: float,
              height: float | np.ndarray | None = None) -> np.ndarray:
        """:meth:`move` for many poses at once: ``q`` (T, 5), ``sticks`` (T, 2) of (x, y),
        ``height`` one for all or one per pose; (T, 5) changes. The same arithmetic, a row
        at a time only where a joint's limit or the reach turns the move away (the slow
        case)."""
        cfg = self.cfg
        q = np.asarray(q, dtype=float)
        yaw0, reach0, z0 = planar_poses(q, self.mount)
        dz = cfg.deadzone
        ax, ay = np.abs(sticks[:, 0]), np.abs(sticks[:, 1])
        dx = np.where(ax <= dz, 0.0, np.sign(sticks[:, 0]) * (ax - dz) / (1.0 - dz))
        dy = np.where(ay <= dz, 0.0, np.sign(sticks[:, 1]) * (ay - dz) / (1.0 - dz))
        reach = reach0 + dy * cfg.reach_rate_m_s * dt
        beyond = ((dy > 0) & (reach0 >= cfg.reach_max_m)) | ((dy < 0) & (reach0 <= cfg.reach_min_m))
        reach = np.where(beyond, reach0, reach)
        rate = cfg.reach_rate_m_s * dt
        z = z0 if height is None else z0 + np.clip(height - z0, -rate, rate)
        yaw = yaw0 - dx * math.radians(cfg.yaw_rate_deg_s) * dt
        there = planar_ik_batch(yaw, reach, z, self.mount)
        ok = ~np.isnan(there).any(axis=1)
        safe = np.where(ok[:, None], there, q)  # rows out of reach are not compared
        ok &= np.all(safe >= self.limits.low - 1e-9, axis=1) & \
            np.all(safe <= self.limits.high + 1e-9, axis=1)
        out = np.where(ok[:, None], there - q, 0.0)
        for i in np.flatnonzero(~ok):  # a limit in the way: the row's own search
            z_i = None if height is None else float(np.broadcast_to(height, len(q))[i])
            out[i] = self.move(q[i], JoystickState(x=float(sticks[i, 0]), y=float(sticks[i, 1])),
                               dt, z_i)
        return out


class JointMapping:
    def __init__(self, cfg: MappingCfg, limits: JointLimits) -> None:
        self.cfg = cfg
        self.limits = limits
        self.q = np.zeros(5)

    def reset(self, q: np.ndarray) -> None:
        self.q = np.asarray(q, dtype=float).copy()

    def step(self, js: JoystickState, dt: float) -> np.ndarray:
        rate = math.radians(self.cfg.joint_rate_deg_s) * dt
        q = self.q.copy()
        for axis, joint in self.cfg.joint_axes.items():
            q[joint - 1] += deadzone(getattr(js, axis), self.cfg.deadzone) * rate
        self.q = self.limits.clamp(q)
        return self.q

    def move(self, q: np.ndarray, js: JoystickState, dt: float,
             height: float | None = None) -> np.ndarray:
        """The change of the joint angles this stick asks for from pose ``q`` (each joint
        by its own axis: no camera height to keep)."""
        self.reset(q)
        return self.step(js, dt) - np.asarray(q, dtype=float)

    def moves(self, q: np.ndarray, sticks: np.ndarray, dt: float,
              height: float | None = None) -> np.ndarray:
        """:meth:`move` for many poses: ``q`` (T, 5), ``sticks`` (T, 2) of (x, y)."""
        return np.array([self.move(qi, JoystickState(x=float(s[0]), y=float(s[1])), dt, height)
                         for qi, s in zip(q, sticks, strict=True)]).reshape(np.shape(q))


def make_mapping(cfg: MappingCfg, mount: CameraMount,
                 limits: JointLimits) -> PlanarMapping | JointMapping:
    return PlanarMapping(cfg, mount, limits) if cfg.mode == "planar" else JointMapping(cfg, limits)
