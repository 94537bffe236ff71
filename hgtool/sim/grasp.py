"""Grasp physics of the simulation: two parallel jaws, one block on a table.

The rules, each with its numbers (the rig file's ``[grasp]``; docs/grasp.md says why):

- **Geometry.** The jaws hang from the gripper frame's origin (the tool point), one either
  side of it along the closing axis, each a finger ``finger_width_m`` across and
  ``finger_thickness_m`` thick, its tip at the tool point's height. The opening is the
  gap between the fingers, from 0 (closed) to ``open_width_m``.
- **Closing on the object** grips it only if, when the gap has shrunk to the object's
  width across the jaws: the object's centre lies between the fingers (within the gap's
  half, less half the object's width, along the closing axis, and within half a finger's
  width across it); the tips are at least ``min_depth_m`` below the object's top and above
  the table; and the jaws are square to the object's faces within ``max_yaw_error_deg``
  (a block turned further rolls out of the closing jaws: a miss).
- **Closing in the air** (nothing between the fingers when they meet) is a miss.
- **A finger that comes down on the object** (its footprint over the object's, its tip
  below the object's top) pushes it: the block slides away from the finger, along the
  closing axis, until it is clear, and turns a little; the person must find it again.
- **A gripped block moves with the jaws.** A weak grip (the jaws off square by more than
  ``weak_yaw_deg``, or gripping less than ``weak_depth_m`` deep) slips: each second the
  block is off the table it falls out with probability ``slip_per_s`` (seeded).
- **Opening the jaws** lets go: the block drops to the table where it is.
- **Lifted**: gripped, its bottom ``lift_m`` or more above the table, for ``lift_hold_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from hgtool.rig import GraspCfg
from hgtool.sim.camera import SceneObject


@dataclass(frozen=True)
class Tool:
    """Where the jaws are: the tool point (m, base frame), the closing axis in the table's
    plane (unit x, y) and the gap the gripper is commanded to (m; a gripped object stops
    the jaws at its width: :meth:`GraspWorld.gap`)."""

    point: tuple[float, float, float]
    axis: tuple[float, float]
    gap: float


def yaw_error(obj_yaw: float, axis: tuple[float, float]) -> float:
    """How far (rad, 0..π/4) the jaws are from square to the block's faces: the closing
    axis against the nearer of the block's two face normals (a block is the same every
    90°)."""
    axis_yaw = math.atan2(axis[1], axis[0])
    d = (obj_yaw - axis_yaw) % (math.pi / 2)
    return min(d, math.pi / 2 - d)


def _local(obj: SceneObject, tool: Tool) -> tuple[float, float]:
    """The block's centre relative to the tool point: (along the closing axis, across it)."""
    ax, ay = tool.axis
    dx, dy = obj.x - tool.point[0], obj.y - tool.point[1]
    return (dx * ax + dy * ay, -dx * ay + dy * ax)


def width_across(obj: SceneObject, axis: tuple[float, float]) -> float:
    """The block's extent along the closing axis (m), as it lies."""
    c = math.atan2(axis[1], axis[0]) - obj.yaw
    w, h = obj.size
    return abs(w * math.cos(c)) + abs(h * math.sin(c))


class GraspWorld:
    """The block and what the jaws do to it, stepped with the arm (``step``). ``events``
    collects what happened ("grasped", "missed", "dropped", "pushed", "lifted") with times."""

    def __init__(self, cfg: GraspCfg, table_z: float, height: float,
                 rng: np.random.Generator) -> None:
        self.cfg, self.table_z, self.height, self.rng = cfg, table_z, height, rng
        self.reset()

    def reset(self) -> None:
        """A new trial: nothing held, nothing happened yet."""
        self.held: tuple[float, float, float, float] | None = None  # offset in the tool frame
        self.closed_on: float | None = None  # the gap the jaws stopped at, gripping
        self.weak = False
        self.shut = False  # the jaws missed and are shut: nothing more until they open
        self.lift_since: float | None = None
        self.lifted = False
        self.events: list[tuple[str, float]] = []
        self._last_gap: float | None = None
        self._last_tip: float | None = None
        self._t: float | None = None

    def gap(self, commanded: float) -> float:
        """The jaws' real gap: a gripped block stops them at its width."""
        return max(commanded, self.closed_on) if self.closed_on is not None else commanded

    def step(self, t: float, obj: SceneObject, commanded: Tool, tool_yaw: float) -> SceneObject:
        """The block after the jaws moved to ``commanded`` at time ``t``."""
        cfg = self.cfg
        tool = replace(commanded, gap=self.gap(commanded.gap))
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        # which way the jaws are driven (what the gripper is commanded, not where a held
        # block stops them)
        closing = self._last_gap is not None and commanded.gap < self._last_gap - 1e-6
        opening = self._last_gap is not None and commanded.gap > self._last_gap + 1e-6
        lowered = self._last_tip is not None and tool.point[2] < self._last_tip - 1e-6
        self._last_gap, self._last_tip = commanded.gap, tool.point[2]
        if self.held is not None:
            if opening:
                return self._let_go(t, obj, "released")
            obj = self._carried(obj, tool, tool_yaw)
            bottom = obj.z - self.height - self.table_z
            if self.weak and bottom > 0.002 and self.rng.random() < cfg.slip_per_s * dt:
                return self._let_go(t, obj, "dropped")
            if bottom >= cfg.lift_m:
                self.lift_since = t if self.lift_since is None else self.lift_since
                if not self.lifted and t - self.lift_since >= cfg.lift_hold_s - 1e-9:
                    self.lifted = True
                    self.events.append(("lifted", t))
            else:
                self.lift_since = None
            return obj
        if lowered:
            obj = self._pushed(t, obj, tool)
        if opening:
            self.shut = False
        elif closing and not self.shut:
            obj = self._close(t, obj, tool, tool_yaw)
        return obj

    def _close(self, t: float, obj: SceneObject, tool: Tool, tool_yaw: float) -> SceneObject:
        """The jaws closing (once a tick while the gap shrinks): a grip, a miss, or not yet."""
        cfg = self.cfg
        along, across = _local(obj, tool)
        width = width_across(obj, tool.axis)
        tip = tool.point[2]
        deep = obj.z - tip
        between = (abs(across) <= cfg.finger_width_m / 2
                   and abs(along) + width / 2 <= cfg.open_width_m / 2
                   and deep >= cfg.min_depth_m and tip >= self.table_z - 1e-9)
        if not between:
            if tool.gap <= 1e-4:  # the fingers met on nothing
                self.events.append(("missed", t))
                self.shut = True
            return obj
        if tool.gap > width:
            return obj  # still closing toward it
        error = yaw_error(obj.yaw, tool.axis)
        if error > math.radians(cfg.max_yaw_error_deg):
            self.events.append(("missed", t))  # a block turned that far rolls out
            self.shut = True
            return obj
        self.weak = error > math.radians(cfg.weak_yaw_deg) or deep < cfg.weak_depth_m
        # the closing jaws square the block and centre it between them
        ax, ay = tool.axis
        face = round((obj.yaw - math.atan2(ay, ax)) / (math.pi / 2)) * (math.pi / 2)
        obj = replace(obj, x=obj.x - along * ax, y=obj.y - along * ay,
                      yaw=math.atan2(ay, ax) + face)
        self.closed_on = width_across(obj, tool.axis)
        c, s = math.cos(tool_yaw), math.sin(tool_yaw)
        dx, dy = obj.x - tool.point[0], obj.y - tool.point[1]
        self.held = (c * dx + s * dy, -s * dx + c * dy, obj.z - tip, obj.yaw - tool_yaw)
        self.events.append(("grasped", t))
        return obj

    def _carried(self, obj: SceneObject, tool: Tool, tool_yaw: float) -> SceneObject:
        assert self.held is not None
        hx, hy, hz, hyaw = self.held
        c, s = math.cos(tool_yaw), math.sin(tool_yaw)
        return replace(obj, x=tool.point[0] + c * hx - s * hy, y=tool.point[1] + s * hx + c * hy,
                       z=max(tool.point[2] + hz, self.table_z + self.height),
                       yaw=tool_yaw + hyaw)

    def _let_go(self, t: float, obj: SceneObject, why: str) -> SceneObject:
        self.held, self.closed_on, self.weak, self.lift_since = None, None, False, None
        if why == "dropped":
            self.events.append(("dropped", t))
        return replace(obj, z=self.table_z + self.height)

    def _pushed(self, t: float, obj: SceneObject, tool: Tool) -> SceneObject:
        """A finger coming down on the block slides it clear along the closing axis."""
        cfg = self.cfg
        tip = tool.point[2]
        if tip >= obj.z:
            return obj
        along, across = _local(obj, tool)
        width = width_across(obj, tool.axis)
        half_gap, t_f = tool.gap / 2, cfg.finger_thickness_m
        if abs(across) > cfg.finger_width_m / 2 + width / 2:
            return obj
        for side in (1.0, -1.0):
            finger = side * (half_gap + t_f / 2)  # the finger's centre along the axis
            overlap = t_f / 2 + width / 2 - abs(along - finger)
            if overlap > 0:
                # the block goes to the finger's far side from the block's centre
                away = 1.0 if along - finger >= 0 else -1.0
                shift = away * (overlap + 0.002)
                ax, ay = tool.axis
                turn = math.radians(cfg.push_turn_deg) * float(self.rng.uniform(-1, 1))
                self.events.append(("pushed", t))
                return replace(obj, x=obj.x + shift * ax, y=obj.y + shift * ay,
                               yaw=obj.yaw + turn)
        return obj
