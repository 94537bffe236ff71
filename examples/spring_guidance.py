"""A guidance law of your own, tried on the simulated people before anyone real: a spring
toward the object, beside the paper's divided force.

    hgtool bench centering --operator sim --out divided
    hgtool bench centering --operator sim --out spring \
        --guidance-law examples/spring_guidance.py:SpringGuidance

Each frame the spring pushes the stick the way it must go to bring the camera over the
object (the rig's T_Cam→Joy, as the divided force does), as hard as the object is far
from the image centre (``GAIN_PER_PX`` of the stick's force a pixel), capped at the rig's
``max_force``; nothing once the object is inside the centre area '□', or while it is not
seen. Unlike the divided force it has no waypoint: it does not ease off once the stick
has gone far enough, so it keeps pulling until the object is centred, and the person's
hand must hold the arm's approach back by itself. Its figures beside the divided force's:
docs/operator-model.md ("A law of your own").

The same file drives a recording (``hgtool record --sim --guidance-law ...``) or a person
at a real force-feedback stick; from a script, ``hgtool.record(rig, "s.mcap",
guidance_law=SpringGuidance)``. hgtool holds any law to the loop's rules: no force while
guidance is off, each axis within −1..1, or the session ends safely naming the law.
"""

from __future__ import annotations

import math

from hgtool import GuidanceForce, Rig, Target
from hgtool.guidance.divided_force import CamToJoy, category

GAIN_PER_PX = 0.005  # 100 px from the centre: half the stick's force


class SpringGuidance:
    """Force ∝ the object's offset from the image centre, toward where the stick must go."""

    def __init__(self, rig: Rig) -> None:
        g = rig.guidance
        self.cfg, self.center_area_px = g, rig.vision.center_area_px
        self.to_stick = CamToJoy(1.0, (g.axis_signs[0], g.axis_signs[1]),
                                 math.radians(g.rotation_deg))

    def reset(self, rest: tuple[float, float] = (0.0, 0.0)) -> None:
        pass  # nothing carries over from one trial to the next

    def step(self, target: Target, joy: tuple[float, float], dt: float,
             enabled: bool = True) -> GuidanceForce:
        cat = category(target, self.center_area_px, self.cfg.far_sizes, self.cfg.too_close_sizes)
        if not enabled or cat in ("none", "centered"):
            return GuidanceForce(enabled, 0.0, 0.0, cat)
        dx, dy = self.to_stick.direction(target.offset_u, target.offset_v)
        distance = math.hypot(dx, dy)
        strength = min(GAIN_PER_PX * distance, self.cfg.max_force)
        return GuidanceForce(enabled, strength * dx / distance, strength * dy / distance, cat)
