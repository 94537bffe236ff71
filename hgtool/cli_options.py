"""The options more than one command takes (typer ``Annotated`` aliases), with the bounds
of the counts they accept."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

# Bounds of counts a person might mistype: a run of more would take days, not finish
MAX_TRIALS, MAX_PLACES, MAX_STEPS, MAX_SEED = 10_000, 1_000, 1_000_000, 2**32 - 1
BAUDS = (9600, 19200, 38400, 57600, 115200, 1000000)  # the rig file's [arm] baud choices

ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="Rig file (TOML), or a shipped rig's name (so101, "
                 "so101-hard, hard-scene, pioneer-sidewinder, ssc32, sim); without it, the "
                 "simulated rig (for --task grasp, the simulated SO-101).", dir_okay=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
ForceOpt = Annotated[bool, typer.Option(
    "--force", help="Replace the output file if it exists (never a recording).")]
ViewOpt = Annotated[bool | None, typer.Option(
    "--view/--no-view", help="Serve the live view in the browser (default: on with any real "
    "device).")]
# the port and host options of the live view and the Foxglove stream share their help
_PORT_HELP, _HOST_HELP = "Its port (0: any free one).", "Its address: loopback unless you say otherwise."
ViewPortOpt = Annotated[int, typer.Option("--view-port", min=0, max=65535, help=_PORT_HELP)]
ViewHostOpt = Annotated[str, typer.Option("--view-host", help=_HOST_HELP)]
FoxgloveOpt = Annotated[bool, typer.Option(
    "--foxglove", help="Also stream every topic live to the Foxglove app (WebSocket, "
    "through foxglove-sdk's server).")]
TaskOpt = Annotated[str, typer.Option(
    "--task", help="center: the paper's task, the object centred in the view; grasp: then "
    "descend (throttle), square the jaws to it (twist), close them (the grip button) and "
    "lift it 5 cm for 1 s (an arm whose last joint rolls the jaws: without --config, the "
    "simulated SO-101).")]
FoxglovePortOpt = Annotated[int, typer.Option("--foxglove-port", min=0, max=65535, help=_PORT_HELP)]
_LAW_HELP = ("Guide with a law of your own instead of the rig's divided force: NAME in that "
             "file, called with the rig, gives it (reset(rest), step(target, joy, dt, enabled); "
             "see hgtool.guidance.law and examples/spring_guidance.py).")
GuidanceLawOpt = Annotated[str | None, typer.Option(
    "--guidance-law", metavar="FILE.py:NAME", help=_LAW_HELP)]
GuidanceLawsOpt = Annotated[list[str] | None, typer.Option(
    "--guidance-law", metavar="FILE.py:NAME", help=f"{_LAW_HELP} With --variants, repeatable: "
    "each law is a row beside the divided force's variants.")]
FoxgloveHostOpt = Annotated[str, typer.Option("--foxglove-host", help=_HOST_HELP)]

# the nets' options: train's and bench learning's
HistoryOpt = Annotated[int, typer.Option(min=0, max=100, help="Past angles H per joint in the input.")]
HiddenOpt = Annotated[int, typer.Option(min=1, max=1024, help="Hidden units of each net.")]
EpochsOpt = Annotated[int, typer.Option(
    min=1, max=100_000, help="Most one-step iterations per net (full-batch L-BFGS).")]
RolloutEpochsOpt = Annotated[int, typer.Option(
    min=0, max=100_000, help="Most epochs fine-tuning each net on its own rollouts (0: none).")]
