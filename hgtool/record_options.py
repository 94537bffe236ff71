"""What a recording session is asked to do: every option of ``hgtool record`` and of the
sessions the benchmarks and replays run (:class:`hgtool.session.Session`)."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from hgtool.trials import GuidanceMode

if TYPE_CHECKING:
    from hgtool.guidance.law import LawMaker


@dataclass(frozen=True)
class RecordOptions:
    out: Path
    trials: int = 20
    places: int | None = None
    guidance: GuidanceMode = "on"
    seed: int = 0
    realtime: bool = False
    command: str = field(default_factory=lambda: shlex.join(["hgtool", *sys.argv[1:]]))
    sim: bool = True  # simulate every device not named below (False: the rig file's devices)
    camera: str | None = None  # overrides the rig file: device index, /dev/videoN or a file
    joystick: str | None = None  # overrides the rig file: auto, /dev/input/eventN or browser
    arm_port: str | None = None  # a real arm driver on this port (with sim: a pty simulator)
    arm_protocol: str | None = None  # p2os, ssc32 or feetech (default: the rig file's)
    baud: int | None = None
    faults: tuple[str, ...] = ()
    say: Callable[[str], None] | None = None  # how the session talks to a person
    stop_after_s: float | None = None  # end the session after this much wall time (benchmarks)
    speed: float = 1.0  # scales the real arm's joint speeds (replay runs slower)
    ramp_deg_s: float | None = None  # move to the start pose no faster than this
    view: bool | None = None  # the live view in the browser (None: on with any real device)
    command_noise_deg: float = 0.0  # disturb the arm's commands during trials (see Disturbance)
    view_host: str = "127.0.0.1"
    view_port: int = 8090  # 0: any free port
    foxglove_port: int | None = None  # stream the topics live to the Foxglove app (0: any port)
    foxglove_host: str = "127.0.0.1"
    task: str = "center"  # or "grasp": centre, then descend, align, close and lift
    # in virtual time, write the recording from a process of its own (off where sessions
    # already run side by side on every core: hgtool.bench.people)
    writer_process: bool = True
    # another guidance law than the rig's divided force: made with the rig (hgtool.guidance.law)
    guidance_law: LawMaker | None = None
