"""The simulated person as a teacher: at every state of a demonstration, the command a
person would give next from there.

A demonstration's commands are what a person did about what they saw a moment before
(their reaction time, their hand's lag), and much of each step is the step before it
continued. A net fed the object's position and the arm's recent angles learns to copy
that momentum rather than to answer the view (de Haan et al., 2019, call it causal
confusion): from rest it hardly starts, once moving it does not stop. In DAgger's manner
(Ross, Gordon and Bagnell, 2011), the expert is asked instead: at each state the
simulated person says what they would command there, and the nets learn those answers.

The answer is the practised person's decision (:meth:`SimOperator.practised_intent`: push
toward where the object is, in proportion, at least a nudge; let go within ``settle_px``),
plus, in a guided trial, the push of the force the person felt there on a hand at rest
with it (``force_gain / hand_stiffness`` × the force), as a stick deflection taken through
the rig's teleoperation mapping from the commanded pose. The states, and what the force
did, are the demonstration's; the answer at each is the person's. Only a simulated rig's
person can be asked: a real rig's recordings are learnt as recorded (``teacher =
"commands"``, the paper's way).

A net that has seen only the demonstrations' paths does not know what to do a little off
them, where its own small errors take it. DAgger would let the policy drive and have the
person label where it went; here the recording's own geometry does it without driving:
where the object lay and where the camera sits on the arm tell what the view would be
from any pose, so each demonstration is also shown moved a little within the mapping's
plane (:meth:`PersonTeacher.nearby`), seen from there and labelled by the person. (Rounds
of DAgger proper were tried as well, and made the policy worse: states it visits off the
mapping's plane, where the camera's height or tilt has drifted, cannot be told apart by
the lower levels of the hierarchy, whose inputs hold no other joint's angle.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from hgtool.arm_model import (
    camera_poses,
    planar_ik_batch,
    planar_pose,
    planar_poses,
)
from hgtool.drivers.base import JoystickState
from hgtool.geometry import home_rad, rig_intrinsics, rig_limits, rig_mount
from hgtool.guidance.divided_force import DividedForceGuidance
from hgtool.guidance.mapping import make_mapping
from hgtool.guidance.vision import Target
from hgtool.learn.dataset import Trial
from hgtool.learn.evaluation import TrialError
from hgtool.learn.policy import Policy
from hgtool.pinhole import offsets_in_view
from hgtool.rig import Rig
from hgtool.sim.camera import OBJECT_THICKNESS_M
from hgtool.sim.grasp_teacher import GraspTeacher
from hgtool.sim.operator import SimOperator, practised_intents


class PersonTeacher:
    """Labels a rig's demonstrations with its simulated person's answers."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.mount, self.intrinsics = rig_mount(rig), rig_intrinsics(rig)
        self.mapping = make_mapping(rig.mapping, self.mount, rig_limits(rig))
        self.person = SimOperator(rig.operator, np.random.default_rng(0), rig.mapping.deadzone)
        self.dt = 1.0 / rig.camera.fps
        op = rig.operator
        self.push = op.force_gain / op.hand_stiffness  # stick per unit of force, hand at rest
        # the camera's height the mapping keeps (every trial starts at home)
        home = planar_pose(home_rad(rig), self.mount)
        self.height = home.height
        self.height_scale = home.reach  # a yaw of one radian moves the camera this far
        self.object_z = rig.sim.table_z_m + OBJECT_THICKNESS_M  # the object's top (base frame)
        self.law = DividedForceGuidance.for_rig(rig)  # what the person feels off the paths
        size = rig.vision.object_size_mm
        self.side_m = math.sqrt(size[0] * size[1]) / 1000  # as the detector's √area sees it

    def stick(self, offset_px: np.ndarray, force: np.ndarray | None) -> JoystickState:
        """What the person would hold: their decision, plus the push of the force felt."""
        ix, iy = self.person.practised_intent((float(offset_px[0]), float(offset_px[1])))
        if force is not None and (ix or iy):
            ix, iy = ix + self.push * float(force[0]), iy + self.push * float(force[1])
        return JoystickState(x=max(-1.0, min(1.0, ix)), y=max(-1.0, min(1.0, iy)))

    def _moved(self, theta: np.ndarray, sticks: np.ndarray) -> np.ndarray:
        """The person's next command at every state: poses ``theta`` (T, 5) moved as the
        mapping moves them by ``sticks`` (T, 2, as :meth:`sticks` holds them), or kept
        where the stick is let go; (T, 5)."""
        if not len(theta):
            return theta.copy()
        held = (sticks[:, 0] == 0.0) & (sticks[:, 1] == 0.0)  # let go: the arm stays
        out = theta.copy()
        moving = np.flatnonzero(~held)
        if len(moving):
            out[moving] = theta[moving] + self.mapping.moves(theta[moving], sticks[moving],
                                                             self.dt, self.height)
        return out

    def sticks(self, obj: np.ndarray, forces: np.ndarray | None = None) -> np.ndarray:
        """:meth:`stick` for many states at once, the same numbers: the object seen at
        ``obj`` (T, 2, px), the forces felt (T, 2, or None); (T, 2) stick x, y."""
        return self._pushed(self._intents(obj), forces)

    def _pushed(self, intents: np.ndarray, forces: np.ndarray | None,
                felt: np.ndarray | None = None) -> np.ndarray:
        """The sticks held for ``intents`` (T, 2), pushed by ``forces`` (T, 2) where the
        hand pushes at all (and, given ``felt`` (T,), where it is True)."""
        out = intents.copy()
        if forces is not None:
            pushing = _pushes(out) if felt is None else _pushes(out) & felt
            out[pushing] = out[pushing] + self.push * np.asarray(forces, dtype=float)[:len(out)][pushing]
        return np.clip(out, -1.0, 1.0)

    def pushing(self, obj: np.ndarray) -> np.ndarray:
        """(T,) whether the person's hand pushes at all, seeing the object at each of
        ``obj`` (T, 2, px), or has let go there."""
        return _pushes(self._intents(obj))

    def _intents(self, obj: np.ndarray) -> np.ndarray:
        return practised_intents(self.rig.operator, np.asarray(obj, dtype=float).reshape(-1, 2))

    def views(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``count`` offsets drawn all over the image (px from its centre) and whether the
        person would push, seeing the object there."""
        w, h = self.intrinsics.width, self.intrinsics.height
        offsets = rng.uniform([-w / 2, -h / 2], [w / 2, h / 2], size=(count, 2))
        return offsets, self.pushing(offsets).astype(float)

    def label(self, trial: Trial) -> Trial:
        """The trial with ``target`` and ``pushing``: the person's next command at each of
        its states, and whether their hand pushes there."""
        (out,) = self.label_all([trial])
        return out

    def label_all(self, trials: Sequence[Trial]) -> list[Trial]:
        """:meth:`label` for every trial, their states in one batch (the arithmetic is row
        by row: the same numbers as one trial at a time, in a fraction of the time)."""
        if not trials:
            return []
        steps = [t.steps for t in trials]
        theta = np.vstack([t.theta[:n] for t, n in zip(trials, steps, strict=True)])
        intents = self._intents(np.vstack([t.obj[:n] for t, n in zip(trials, steps, strict=True)]))
        target = self._moved(theta, self._pushed(intents, *_felt(trials, steps)))
        cuts = np.cumsum(steps)[:-1]
        return [replace(t, target=out, pushing=push) for t, out, push in
                zip(trials, np.split(target, cuts), np.split(_pushes(intents), cuts), strict=True)]

    def seen_from(self, q: np.ndarray, place: tuple[float, float, float]) -> np.ndarray | None:
        """Where the object at ``place`` (x, y m, yaw deg) appears from pose ``q``: offset
        from the image centre (px), None if out of view."""
        seen = self.seen_along(np.asarray(q, dtype=float)[None], place)
        return None if seen is None else seen[0]

    def seen_along(self, theta: np.ndarray,
                   place: tuple[float, float, float]) -> np.ndarray | None:
        """Where the object at ``place`` appears from each pose of ``theta``: offsets from
        the image centre (T, 2, px), or None if it is out of view from any of them."""
        obj = np.array([[place[0], place[1], self.object_z]])
        seen = offsets_in_view(obj, self.intrinsics, camera_poses(theta, self.mount))
        return None if np.isnan(seen).any() else seen

    def closed_loop_errors(self, policy: Policy, trials: Sequence[Trial],
                           seed: int) -> list[TrialError]:
        """The paper's end error of ``trials`` with ``policy`` driving the simulated rig from
        each one's start, closed loop through the camera."""
        from hgtool.replay import closed_loop_errors  # the replay builds on the simulation

        return closed_loop_errors(policy, self.rig, trials, seed)

    def visited(self, policy: Policy, trials: Sequence[Trial], seed: int,
                part: tuple[int, int] = (0, 1)) -> list[Trial]:
        """None: rounds of DAgger made the centring policy worse (see the module's docs)."""
        return []

    def _felt_along(self, copies: Sequence[tuple[Trial, np.ndarray, np.ndarray, np.ndarray]],
                    intents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The force the person would feel at each state of ``copies`` ((trial, poses,
        views, the camera's heights) each; stacked, T × 2) and where one is felt at all
        (T,), ``intents`` (T, 2) their decisions there: in a guided trial's copy, the rig's
        divided force run along it (:func:`law_along`); in the copy of a trial another law
        guided, the force that trial felt at the same step (that law is not the rig's to
        run)."""
        steps = [len(q) - 1 for _, q, _, _ in copies]
        forces, felt = _felt([t for t, _, _, _ in copies], steps)
        at = 0
        for (trial, _, seen, height), n in zip(copies, steps, strict=True):
            if trial.guided and trial.guidance_law is None:  # its size from the camera's height
                sides = self.side_m * self.intrinsics.f / np.maximum(height[:n] - self.object_z, 1e-3)
                forces[at:at + n] = law_along(self.law, self.intrinsics.center, seen[:n], sides,
                                              intents[at:at + n], self.dt)
                felt[at:at + n] = True
            at += n
        return forces, felt

    def nearby(self, trials: Sequence[Trial], copies: int, sigma_rad: float,
               rng: np.random.Generator) -> list[Trial]:
        """``copies`` of each trial with its path moved a little within the mapping's plane
        (the base yaw by one random offset of ``sigma_rad`` per copy, the reach by as
        much at the camera's height, the camera still looking down), where the object is
        seen from there (the geometry the recording holds: where the object lay, the
        camera on the arm), labelled by the person: states a little off every path shown,
        and what a person does there. A guided demonstration's copies are pushed by the
        force the person would feel along them (:meth:`_felt_along`): labelled with the
        decision alone, the copies (most of a net's samples) taught a pace a quarter
        slower than the person's far from the centre; with the force the demonstration
        felt at the same step, a copy past the object was pushed back the way the
        demonstration came (docs/learning.md). A copy from which the object leaves the
        view is left out.
        All copies are computed in one batch, row by row (the same numbers as one copy at
        a time)."""
        placed = [t for t in trials if t.object_place is not None]
        if not placed or copies < 1:
            return []
        paths = np.vstack([t.theta for t in placed])
        yaw, reach, height = planar_poses(paths, self.mount)
        starts = np.cumsum([0] + [len(t.theta) for t in placed])
        # the draws in the order of one copy at a time: (trial, copy) → rows and offsets
        copy_of = [(i, rng.normal(0.0, sigma_rad), rng.normal(0.0, sigma_rad) * self.height_scale)
                   for i in range(len(placed)) for _ in range(copies)]
        rows = np.concatenate([np.arange(starts[i], starts[i + 1]) for i, _, _ in copy_of])
        sizes = [len(placed[i].theta) for i, _, _ in copy_of]
        dyaw = np.repeat([d for _, d, _ in copy_of], sizes)
        dreach = np.repeat([d for _, _, d in copy_of], sizes)
        theta = paths[rows]
        moved = planar_ik_batch(yaw[rows] + dyaw, reach[rows] + dreach, height[rows], self.mount)
        theta_a = np.where(np.isnan(moved).any(axis=1)[:, None], theta, moved)
        points = np.repeat([[*placed[i].object_place[:2], self.object_z]  # type: ignore[index]
                            for i, _, _ in copy_of],
                           sizes, axis=0)
        poses = camera_poses(theta_a, self.mount)
        obj = offsets_in_view(points, self.intrinsics, poses)
        cuts = np.cumsum(sizes)[:-1]
        kept = [(placed[i], q, seen, z) for (i, _, _), q, seen, z in
                zip(copy_of, np.split(theta_a, cuts), np.split(obj, cuts),
                    np.split(poses[:, 2, 3], cuts), strict=True)
                if not np.isnan(seen).any()]
        if not kept:
            return []
        intents = self._intents(np.vstack([seen[:-1] for _, _, seen, _ in kept]))
        felt = self._felt_along(kept, intents)
        labels = self._moved(np.vstack([q[:-1] for _, q, _, _ in kept]), self._pushed(intents, *felt))
        at = np.cumsum([len(q) - 1 for _, q, _, _ in kept])[:-1]
        return [replace(t, obj=seen, theta=q, force=None, target=label, pushing=push)
                for (t, q, seen, _), label, push in
                zip(kept, np.split(labels, at), np.split(_pushes(intents), at), strict=True)]


def law_along(law: DividedForceGuidance, center: tuple[float, float], seen: np.ndarray,
              sides: np.ndarray, sticks: np.ndarray, dt: float) -> np.ndarray:
    """``law`` run along one path from the stick at rest (T, 2 forces): the object seen at
    ``seen`` (T, 2, px from the image's ``center``), ``sides`` (T,) px across, the stick at
    ``sticks`` (T, 2), a frame every ``dt`` s."""
    cx, cy = center
    out = np.zeros((len(seen), 2))
    law.reset((0.0, 0.0))
    for k, ((u, v), side, (jx, jy)) in enumerate(
            zip(seen.tolist(), sides.tolist(), sticks.tolist(), strict=True)):
        force = law.step(Target(True, cx + u, cy + v, u, v, side, side, side * side),
                         (jx, jy), dt)
        out[k] = force.fx, force.fy
    return out


def _felt(trials: Sequence[Trial], steps: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The force felt at each of the first ``steps`` states of every trial, stacked (T, 2;
    zero in an unguided trial), and where one was felt at all (T,)."""
    felt = [t.force[:n] if t.guided and t.force is not None else None
            for t, n in zip(trials, steps, strict=True)]
    forces = np.vstack([np.zeros((n, 2)) if f is None else f
                        for f, n in zip(felt, steps, strict=True)])
    return forces, np.concatenate([np.full(n, f is not None)
                                   for f, n in zip(felt, steps, strict=True)])


def _pushes(intents: np.ndarray) -> np.ndarray:
    """(T,) whether each of the person's intents (T, 2) pushes the stick at all."""
    return (intents[:, 0] != 0.0) | (intents[:, 1] != 0.0)


def simulated_person(rig: Rig, task: str = "center") -> PersonTeacher | GraspTeacher:
    """The simulated person as the teacher of a rig's demonstrations of ``task``."""
    return GraspTeacher(rig) if task == "grasp" else PersonTeacher(rig)
