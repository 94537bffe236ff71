"""The grasp task in the simulated world (``--task grasp``): the jaws where the arm puts
them, what they do to the object, and the simulated person's routine after centring."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hgtool.geometry import gripper_stroke_rad
from hgtool.guidance.grasp_mapping import (
    GraspAim,
    check_grasp_arm,
    grasp_point_px,
    jaw_axis_yaw,
    jaws_gap,
    twist_sign,
)
from hgtool.joints import deg_to_ticks
from hgtool.pinhole import to_camera
from hgtool.sim.camera import OBJECT_THICKNESS_M, SceneObject
from hgtool.sim.grasp import GraspWorld, Tool
from hgtool.sim.grasp_hand import Feel, GraspHand, View

FINGER_M = 0.04  # how far the fingers reach up from their tips
if TYPE_CHECKING:
    from hgtool.sim.world import SimWorld


class Grasping:
    """The grasp task in the simulated world: the jaws where the arm has them (the tool
    point and closing axis from the forward kinematics, the gap from the gripper joint),
    their effect on the object (:class:`hgtool.sim.grasp.GraspWorld`), and the person's
    routine once the object is centred (:class:`hgtool.sim.grasp_hand.GraspHand`)."""

    def __init__(self, world: SimWorld) -> None:
        rig = self.rig = world.rig
        check_grasp_arm(world.mount)
        self.world = world
        self.closed_rad, self.open_rad = gripper_stroke_rad(rig)
        self.jaws = GraspWorld(rig.grasp, rig.sim.table_z_m, OBJECT_THICKNESS_M,
                               np.random.default_rng([world.seed, 0x6A5]))
        self.hand = GraspHand(rig.operator, rig.grasp, np.random.default_rng([world.seed, 0x4A4D]),
                              rig.grasp.grip_button, twist_sign(world.mount, np.radians(rig.arm.home_deg)),
                              world.operator.practised_intent)
        self.timeout_s = rig.grasp.timeout_s
        # the jaws' approach in the gripper frame: the camera's optical axis (it looks along it)
        self._approach = world.mount.arm.r_gripper_camera[:, 2]
        self.aim = GraspAim(world.mount, world.intrinsics)
        self._tool: tuple[bytes, tuple[Tool, float, np.ndarray]] | None = None  # the last pose's

    def reset(self) -> None:
        """A new trial: the object placed anew, nothing in the jaws."""
        self.jaws.reset()
        self.end()

    def end(self) -> None:
        self.hand.stop()
        self.world.operator.override = None

    def begin(self, t: float) -> None:
        """The object is centred: the person's routine takes the stick."""
        self.hand.start(t)
        self.world.operator.override = lambda: self.hand.xy
        self.aim.depth = None

    def events(self) -> list[tuple[str, float]]:
        """What the jaws did since last asked (the simulation's truth), oldest first."""
        out, self.jaws.events[:] = list(self.jaws.events), []
        return out

    def tool(self, q: np.ndarray) -> tuple[Tool, float, np.ndarray]:
        """The jaws at joint angles ``q`` (j1..j5 and the gripper), the closing axis' yaw and
        the gripper's pose; worked out once for a pose (the step, the view and the fingers
        drawn all ask for the same one in a tick)."""
        key = np.asarray(q, dtype=float).tobytes()
        if self._tool is not None and self._tool[0] == key:
            return self._tool[1]
        grip = self.world.mount.arm.link_frames(q[:5])[-1]
        yaw = jaw_axis_yaw(self.world.mount, grip)
        gap = jaws_gap(self.rig.grasp, (self.closed_rad, self.open_rad), float(q[5]))
        p = grip[:3, 3]
        out = (Tool((float(p[0]), float(p[1]), float(p[2])), (math.cos(yaw), math.sin(yaw)),
                    gap), yaw, grip)
        self._tool = (key, out)
        return out

    def fingers(self, q: np.ndarray) -> list[np.ndarray]:
        """The two fingers as boxes (8 corners, base frame), for the camera to see: each
        ``finger_thickness_m`` × ``finger_width_m``, reaching FINGER_M up from the tips."""
        g = self.rig.grasp
        tool, _, grip = self.tool(q)
        up = -grip[:3, :3] @ self._approach  # from the tips toward the gripper
        axis = np.array([*tool.axis, 0.0])
        across = np.cross(up, axis)
        p = np.array(tool.point)
        half_gap = self.jaws.gap(tool.gap) / 2
        boxes = []
        for side in (1.0, -1.0):
            inner, outer = side * half_gap, side * (half_gap + g.finger_thickness_m)
            corners = [p + a * axis + w * across + h * up
                       for a in (inner, outer) for w in (-g.finger_width_m / 2, g.finger_width_m / 2)
                       for h in (0.0, FINGER_M)]
            boxes.append(np.array(corners))
        return boxes

    def _stall(self) -> None:
        """A gripped block stops the gripper's servo where the jaws met it, and the servo
        reports that position (as a real one does: what a controller feels the grip by)."""
        if self.world.arm_source is not None:
            return
        servo = self.world.servos.servos[5]
        if self.jaws.closed_on is None:
            servo.blocked = None
        elif servo.blocked is None:
            closed = deg_to_ticks(math.degrees(self.closed_rad), servo.joint)
            here = servo.position
            servo.blocked = (here, 1 << 30) if closed < here else (-(1 << 30), here)

    def step(self, t: float, obj: SceneObject) -> SceneObject:
        tool, yaw, _ = self.tool(self.world.joints_rad())
        obj = self.jaws.step(t, obj, tool, yaw)
        self._stall()
        self.hand.feel(t, Feel(tool.point[2] - self.rig.sim.table_z_m, self.jaws.gap(tool.gap)))
        return obj

    def look(self, t: float, pose: np.ndarray, seen: tuple[float, float] | None) -> None:
        """What the person sees of the grasp: the object against the grasp point."""
        if seen is None:
            self.hand.see(t, View(None, None))
            return
        obj = self.world.object
        depth = float(to_camera(obj.center(), pose)[0, 2])
        gu, gv = grasp_point_px(self.world.mount, self.world.intrinsics, depth)
        _, yaw, _ = self.tool(self.world.joints_rad())
        off = math.remainder(yaw - obj.yaw, math.pi / 2)  # the jaws off square, signed
        self.hand.see(t, View((seen[0] - gu, seen[1] - gv), math.degrees(off)))
