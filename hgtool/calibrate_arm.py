"""``hgtool calibrate-arm``: a Feetech arm's joints, measured by hand.

With torque off, the person moves each joint through its whole range (the extremes seen
become the joint's ``steps_min``/``steps_max``), then puts the arm at the rig's home pose
(each joint's ``steps_center`` is then the step at which it reads 0°). The rig file is
written anew with those values; nothing is written to the servos.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from hgtool.drivers.feetech import STEP_RAD, FeetechArm
from hgtool.errors import BadInput
from hgtool.rig import Rig

MIN_RANGE_STEPS = 20  # a joint that moved less was not moved


def calibrate(rig: Rig, arm: FeetechArm, say: Callable[[str], None],
              done: Callable[[], bool], poll_s: float = 0.02) -> Rig:
    """The rig with its joints calibrated on ``arm`` (connected); ``done()`` is polled
    (Enter on the terminal) to end each step.

    Raises:
        BadInput: a joint that did not move through a range."""
    arm.release()
    joints = list(rig.arm.joints)
    ranges = []
    for i, joint in enumerate(joints):
        say(f"move {joint.name} (servo {arm.ids[i]}) through its whole range by hand, then "
            "press Enter")
        lo = hi = arm.raw_positions()[i]
        while True:  # sample, then ask: the last position before Enter counts too
            p = arm.raw_positions()[i]
            lo, hi = min(lo, p), max(hi, p)
            if done():
                break
            time.sleep(poll_s)
        if hi - lo < MIN_RANGE_STEPS:
            raise BadInput(f"calibrate-arm: {joint.name} moved {hi - lo} steps; move it through "
                           "its whole range (nothing was written)")
        ranges.append((lo, hi))
    say(f"put the arm at home ({', '.join(f'{d:.0f}°' for d in rig.arm.home_deg)}, gripper "
        "open), then press Enter")
    while not done():
        time.sleep(poll_s)
    home = arm.raw_positions()
    homes = [*rig.arm.home_deg, None]
    out = []
    for joint, (lo, hi), at, deg in zip(joints, ranges, home, homes, strict=False):
        center = at if deg is None else round(at - joint.sign * math.radians(deg) / STEP_RAD)
        out.append(joint.model_copy(update={"steps_center": min(max(center, 0), 4095),
                                            "steps_min": lo, "steps_max": hi}))
    return rig.model_copy(update={"arm": rig.arm.model_copy(update={"joints": out})})
