"""What the arm drivers cost: command round trips over a pty, and the loop's arm stage
(command + state, once a tick) through a real driver against the in-process simulation.

Over a pseudo-terminal there is no baud rate: these are the software's costs. On a real
9600-baud line, each P2OS command (9 bytes) takes ~9 ms to send and an ARMpac (14 bytes)
~15 ms to arrive, on top; on a Feetech bus at 1,000,000 baud a tick's sync read (14 bytes
out, six 8-byte replies) takes 0.62 ms of line time and a sync write of new goals (26
bytes) 0.26 ms, plus each servo's return delay.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from hgtool.bench.stats import summary_ms
from hgtool.clock import WallClock
from hgtool.rig import Rig
from hgtool.sim.devices import SimArm
from hgtool.sim.pty_arm import P2OSController, SSC32Controller
from hgtool.sim.world import SimWorld


def arm_stage(arm: Any, count: int, pause_s: float, home_deg: Sequence[float]) -> list[float]:
    """Time ``command`` + ``state`` as the loop calls them, along a slow sweep of joint 1
    about the rig's home."""
    home = [math.radians(d) for d in home_deg] + [0.5]
    times = []
    for k in range(count):
        q = list(home)
        q[0] = math.radians(10 * math.sin(k / 20))
        t0 = time.perf_counter()
        arm.command(q)
        arm.state()
        times.append(time.perf_counter() - t0)
        if pause_s:
            time.sleep(pause_s)
    return times


def bench_arm(protocol: str, count: int, rig: Rig,
              progress: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    fast = rig.model_copy(update={"arm": rig.arm.model_copy(
        update={"init_wait_s": 0.06, "power_wait_s": 0.05})})
    if protocol == "p2os":
        from hgtool.drivers.p2os import P2OSArm

        sim: Any = P2OSController(fast, init_s=0.05).start()
        arm: Any = P2OSArm(sim.path, fast.arm, power=True).connect()
    elif protocol == "feetech":
        from hgtool.drivers.feetech import FeetechArm
        from hgtool.sim.pty_feetech import FeetechController

        sim = FeetechController(fast).start()
        arm = FeetechArm(sim.path, fast.arm, power=True).connect()
    else:
        from hgtool.drivers.ssc32 import SSC32Arm

        sim = SSC32Controller(fast).start()
        arm = SSC32Arm(sim.path, fast.arm).connect()
    try:
        progress("round trips")
        pings = [arm.ping() for _ in range(count)]
        progress("arm stage through the driver")
        driver = arm_stage(arm, count, 0.002, rig.arm.home_deg)
    finally:
        arm.close()
        sim.stop()
    clock = WallClock()
    world = SimWorld(rig, 0, clock.now())
    progress("arm stage in-process")
    inproc = arm_stage(SimArm(world, clock), count, 0.002, rig.arm.home_deg)
    d, i = summary_ms(driver, 1000.0), summary_ms(inproc, 1000.0)
    return {"protocol": protocol, "count": count, "round_trip_ms": summary_ms(pings, 1000.0),
            "arm_stage_ms": {"driver": d, "in_process": i},
            "added_ms": {k: d[k] - i[k] for k in ("p50", "p99")}}
