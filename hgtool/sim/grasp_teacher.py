"""The simulated person as the teacher of a pick (``--task grasp``): at every state of a
grasp demonstration, the command their pick routine gives from there.

The routine (:mod:`hgtool.sim.grasp_hand`) keeps a phase: align, descend, close, lift. A
recording does not hold the phase, and a policy that learns from the recorded commands
copies the routine's timing (how long the person waited at the grasp point, when they
happened to press) instead of what the view says; replayed, it centres the object and
waits there for ever (measured: no lift at 10 new places). So the teacher reads the
phase off the state itself, as the routine's own rules put it:

- the jaws **not open**: while they close, keep still (or, begun above the table with the
  object within reach, go on down to it); closed, with the object between
  them, lift to ``LIFT_TO_M``; with nothing between them (a miss), open and rise, and
  while they open (their last move says so), go on;
- the jaws **open**: push the object toward the grasp point (the person's practised aim),
  square the jaws once it is within 2·``ALIGN_PX`` of it and in view (twist), go down
  while it is there and square within ``ALIGN_DEG`` (2·``ALIGN_DEG`` while it is in
  view, squaring it on the way), back up where it is out of view and off square; the
  fingertips at the table with it between them and square, close; far off it and low,
  rise.

What it sees is the truth (where the object is, how it lies: ``Trial.truth``), as the
person's eyes see it in the simulation; its answer goes through the grasp mapping from
the commanded pose (:class:`hgtool.guidance.grasp_mapping.GraspMapping`'s arithmetic, a
state at a time in batches). Only a simulated rig's demonstrations carry the truth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from hgtool.arm_model import camera_poses, planar_pose
from hgtool.drivers.base import deadzone
from hgtool.geometry import gripper_stroke_rad, home_rad, rig_geometry
from hgtool.guidance.grasp_mapping import GraspMapping, grasp_point_px, jaw_axis_yaws, twist_sign
from hgtool.learn.dataset import Trial
from hgtool.learn.evaluation import TrialError
from hgtool.learn.policy import Jaws, Policy
from hgtool.pinhole import view_offsets
from hgtool.rig import Rig
from hgtool.sim.grasp_hand import ALIGN_DEG, ALIGN_PX, LIFT_TO_M
from hgtool.sim.operator import SimOperator

OPEN, CLOSE = 0.0, 1.0
VISIT_PLACES = 20  # a round of DAgger picks at this many of the training places


class GraspTeacher:
    """Labels a rig's grasp demonstrations with the person's pick routine's answers."""

    def __init__(self, rig: Rig) -> None:
        self.rig, g = rig, rig.grasp
        self.intrinsics, self.mount, self.limits = rig_geometry(rig)
        self.table_z = rig.sim.table_z_m
        # the person's stick's arithmetic: its planar moves, its floor, the jaws' stroke
        self.mapping = GraspMapping(rig.mapping, g, self.mount, self.limits,
                                    gripper_stroke_rad(rig), self.table_z, g.grip_button)
        self.dt = 1.0 / rig.camera.fps
        self.closed, self.open = self.mapping.closed_rad, self.mapping.open_rad
        self.jaws = Jaws(self.closed, self.open, (self.open - self.closed) / g.grip_rate_s * self.dt)
        self.person = SimOperator(rig.operator, np.random.default_rng(0), rig.mapping.deadzone)
        home = home_rad(rig)
        self.twist_sign = twist_sign(self.mount, home)
        self.roll = self.mount.arm.roll_joint
        self.ceiling_m = planar_pose(home, self.mount).height

    def sticks(self, q: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """The routine's answer at each state of a path: poses ``q`` (T, 6, in order: the
        jaws' last move tells closing from opening), the object ``obj`` (T, 4: x, y, z of
        its top, yaw); (T, 5): stick x, y, twist, throttle, and the jaws' target (1
        closed, 0 open)."""
        g, arm = self.rig.grasp, self.mount.arm
        frames = arm.link_frames_batch(q[:, :5])[:, -1]  # the gripper frame, per state
        tip = frames[:, 2, 3] - self.table_z
        at_table = tip <= g.clearance_m + 0.0015  # the fingertips down where the arm stops
        jaw_yaw = jaw_axis_yaws(self.mount, frames)
        err = np.degrees(np.remainder(jaw_yaw - obj[:, 3] + math.pi / 4, math.pi / 2) - math.pi / 4)
        cams = camera_poses(q[:, :5], self.mount)
        rel = ((obj[:, :3] - cams[:, :3, 3])[:, None, :] @ cams[:, :3, :3])[:, 0]
        depth = np.maximum(rel[:, 2], 1e-3)
        # the block's centre in the image: enough of it to judge how it lies (the detector
        # reads a cut block's angle off an edge)
        judged = ~np.isnan(view_offsets(rel, self.intrinsics)[:, 0])
        opening = np.r_[False, np.diff(q[:, 5]) > 1e-6]
        out = np.zeros((len(q), 5))
        for i in range(len(q)):
            gu, gv = grasp_point_px(self.mount, self.intrinsics, float(depth[i]))
            du = self.intrinsics.f * rel[i, 0] / depth[i] - gu
            dv = self.intrinsics.f * rel[i, 1] / depth[i] - gv
            off = math.hypot(du, dv)
            along = obj[i, :2] - frames[i, :2, 3]  # the object from the tool point, on the table
            reach = float(np.hypot(*along)) <= g.finger_width_m / 2
            between = reach and tip[i] <= obj[i, 2] - self.table_z - g.min_depth_m
            if q[i, 5] < self.open - 1e-3:  # the jaws not open
                if opening[i]:  # opening after a miss: on, and up
                    out[i] = (0.0, 0.0, 0.0, 0.7, OPEN)
                elif q[i, 5] > self.closed + 1e-3:  # still closing: wait for them; jaws
                    # begun above the table (a policy's early call) are pressed on down
                    # to it as they close, as a hand squeezing does, so they grip deep
                    down = reach and not at_table[i]
                    out[i] = (0.0, 0.0, 0.0, -0.7 if down else 0.0, CLOSE)
                elif between:
                    out[i] = (0.0, 0.0, 0.0, 0.8 if tip[i] < LIFT_TO_M else 0.0, CLOSE)
                else:  # a miss: open and rise
                    out[i] = (0.0, 0.0, 0.0, 0.7, OPEN)
                continue
            x, y = self.person.practised_intent((du, dv))
            near = off <= 2 * ALIGN_PX
            # the jaws' squareness is judged where the block is in view
            twist = max(-0.8, min(0.8, -self.twist_sign * err[i] / 20.0)) \
                if near and judged[i] and abs(err[i]) >= 1.0 else 0.0
            square = abs(err[i]) <= ALIGN_DEG
            if near and between and at_table[i] and square:
                out[i] = (0.0, 0.0, 0.0, 0.0, CLOSE)  # down, around it, square: close
            elif near and (square or (judged[i] and abs(err[i]) <= 2 * ALIGN_DEG)):
                out[i] = (x, y, twist, -0.7, OPEN)  # down, squaring it on the way
            elif near and not judged[i]:  # too close to judge it, and off square: back up
                out[i] = (x, y, 0.0, 0.7, OPEN)
            elif near:
                out[i] = (x, y, twist, 0.0, OPEN)
            else:
                rise = 0.7 if off > 4 * ALIGN_PX and tip[i] < LIFT_TO_M else 0.0
                out[i] = (x, y, twist, rise, OPEN)
        return out

    def answers(self, q: np.ndarray, obj: np.ndarray) -> np.ndarray:
        """The next command (T, 6) from each pose of ``q`` (T, 6) seeing the object ``obj``:
        the routine's stick through the grasp mapping (the planar plane at the height the
        throttle moves to, the roll by the twist, the jaws toward their target)."""
        q = np.asarray(q, dtype=float)
        s = self.sticks(q, obj)
        g, cfg = self.rig.grasp, self.rig.mapping
        flat = q[:, :5].copy()
        flat[:, self.roll] = 0.0  # the mapping's plane is the camera's with the roll at 0
        z0 = camera_poses(flat, self.mount)[:, 2, 3]
        climb = np.array([deadzone(t, cfg.deadzone) for t in s[:, 3]]) * g.height_rate_m_s * self.dt
        floor = self.mapping.floor_m
        height = np.clip(z0 + climb, floor, max(self.ceiling_m, floor))
        nxt = q.copy()
        # from a pose off the mapping's plane (where a policy strays) the mapping's answer
        # jumps back onto it; a person's stick never moves a joint that fast in one step
        most = math.radians(self.rig.replay.max_joint_rate_deg_s / 2) * self.dt
        nxt[:, :5] = q[:, :5] + np.clip(flat + self.mapping.moves(flat, s[:, :2], self.dt, height)
                                        - q[:, :5], -most, most)
        turn = np.array([deadzone(t, cfg.deadzone) for t in s[:, 2]]) * \
            math.radians(g.roll_rate_deg_s) * self.dt
        nxt[:, self.roll] = np.clip(q[:, self.roll] + turn, self.limits.low[self.roll],
                                    self.limits.high[self.roll])
        nxt[:, 5] = self.jaws.move(q[:, 5], s[:, 4] - 0.5)  # toward the target, at its rate
        return nxt

    def label(self, trial: Trial) -> Trial:
        if trial.truth is None:
            raise ValueError("a grasp demonstration without the simulation's truth")
        steps = trial.steps
        return replace(trial, target=self.answers(trial.theta[:steps], trial.truth[:steps]))

    def label_all(self, trials: Sequence[Trial]) -> list[Trial]:
        return [self.label(t) for t in trials]

    def nearby(self, trials: Sequence[Trial], copies: int, sigma_rad: float,
               rng: np.random.Generator) -> list[Trial]:
        """No copies off the demonstrated paths: the object moves with the jaws, so the
        view from another pose is not the recording's geometry alone."""
        return []

    def views(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """None: a pick learns no hold net (the person never lets go midway)."""
        return np.zeros((0, 2)), np.zeros(0)

    def closed_loop_errors(self, policy: Policy, trials: Sequence[Trial],
                           seed: int) -> list[TrialError]:
        """None: a pick is judged by whether it lifts (``replay --task grasp``), and its
        end error is measured open loop (the paper's way)."""
        return []

    def visited(self, policy: Policy, trials: Sequence[Trial], seed: int,
                part: tuple[int, int] = (0, 1)) -> list[Trial]:
        """``policy`` picking at the places of ``trials`` (each once, the first
        ``VISIT_PLACES``; :data:`hgtool.replay_grasp.GRASP_SECONDS` each, or till lifted),
        every state it went to labelled with the routine's answer; ``part`` (k, n): only
        the k-th of n equal shares of those places, in a session of its own."""
        from pathlib import Path

        from hgtool.learn.dataset import TOPICS, trials_in
        from hgtool.log.memory import MemoryLog
        from hgtool.replay_grasp import GRASP_SECONDS, picking_model, picks
        from hgtool.rig import PlaceCfg

        spots = list(dict.fromkeys(t.object_place for t in trials if t.object_place))[:VISIT_PLACES]
        k, n = part
        places = [PlaceCfg(x_m=x, y_m=y, yaw_deg=yaw)
                  for x, y, yaw in spots[k * len(spots) // n:(k + 1) * len(spots) // n]]
        if not places:
            return []
        memory = MemoryLog(TOPICS)  # read back here only: kept in memory, not written
        picks(self.rig, places, GRASP_SECONDS, seed, picking_model(policy, self.rig),
              Path("visited.mcap"), "train: the model's own picks, for the teacher", memory)
        return self.label_all(trials_in(memory.recording(), include_failed=True)[0])
