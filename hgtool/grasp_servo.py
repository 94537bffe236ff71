"""The hand-written baseline of ``--task grasp``: a state machine on the detector's output.

It runs the pick routine the simulated person runs (:class:`hgtool.sim.grasp_hand.GraspHand`:
align the object to the grasp point and square the jaws, descend, close, lift, start again
after a miss or a slip), with nothing of a person's: no reaction time, no noise, and fed
only what a rig measures:

- **seen**: the detector's target, re-expressed from the grasp point (its depth from the
  object's apparent size, :class:`hgtool.guidance.grasp_mapping.GraspAim`), and the
  object's edge angle in the image (``Target.angle_deg``) as the jaws' error from square;
- **felt**: the fingertips' height over the table from the arm's reported joints (forward
  kinematics, the rig's table height), and the jaws' gap from the gripper servo's
  reported position (a gripped block stalls it).

Its stick goes through the same grasp mapping as a person's: x and y by the proportional
law of :mod:`hgtool.visual_servo` (the rig file's ``[baseline]`` gain), twist, throttle and
the grip button as the routine says.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from hgtool.arm_model import CameraMount, fingertip_height
from hgtool.drivers.base import JoystickState
from hgtool.guidance.grasp_mapping import GraspAim, GraspMapping, jaws_gap, twist_sign
from hgtool.guidance.vision import Target
from hgtool.log.writer import Item
from hgtool.pinhole import Intrinsics
from hgtool.rig import BaselineCfg, GraspCfg, OperatorCfg
from hgtool.sim.grasp_hand import Feel, GraspHand, View
from hgtool.visual_servo import servo_xy

EXACT = OperatorCfg(reaction_s=0.0, haptic_reaction_s=0.0, perception_noise_px=0.0)


class GraspServo:
    """A controller of the loop (see :class:`hgtool.loop.Controller`) that picks."""

    name = "grasp servo"

    def __init__(self, mapping: GraspMapping, cfg: BaselineCfg, grasp: GraspCfg,
                 mount: CameraMount, intrinsics: Intrinsics, table_z_m: float,
                 measured: Callable[[], Sequence[float]]) -> None:
        """``measured``: the arm's reported joints (j1..j5 and the gripper, rad)."""
        self.mapping, self.mount, self.table_z, self.measured = mapping, mount, table_z_m, measured
        self.grasp = grasp
        self.aim = GraspAim(mount, intrinsics)
        self.hand = GraspHand(EXACT, grasp, np.random.default_rng(0), grasp.grip_button, 1.0,
                              lambda off: servo_xy(off, cfg.gain, cfg.max_deflection),
                              angle_noise_deg=0.0)
        self.outbox: list[Item] = []
        self.steps = 0

    def reset(self, q: np.ndarray) -> None:
        self.mapping.reset(q)
        self.hand.twist_sign = twist_sign(self.mount, np.asarray(q, dtype=float))
        self.aim.depth = None
        self.hand.stop()
        self.steps = 0

    def feel(self) -> Feel:
        q = np.asarray(self.measured(), dtype=float)
        tip = fingertip_height(q, self.mount.arm, self.table_z)
        gripper = (self.mapping.closed_rad, self.mapping.open_rad)
        return Feel(tip, jaws_gap(self.grasp, gripper, float(q[5])))

    def step(self, target: Target, stick: JoystickState, dt: float, t_ns: int) -> np.ndarray:
        t, hand = t_ns / 1e9, self.hand
        if not hand.active:  # the trial's first step
            hand.start(t)
        if target.detected:
            aimed = self.aim(target)
            angle = target.angle_deg if math.isfinite(target.angle_deg) else None
            # from the grasp point once the object's size gives its depth (whole in view);
            # till then from the image's centre, which brings it whole into view
            hand.see(t, View((aimed.offset_u, aimed.offset_v), angle))
        else:
            hand.see(t, View(None, None))
        hand.feel(t, self.feel())
        hand.update(t)
        self.steps += 1
        return self.mapping.step(JoystickState(x=hand.xy[0], y=hand.xy[1], twist=hand.twist,
                                               throttle=hand.throttle, buttons=hand.buttons), dt)
