"""The commands around a rig and its data: ``hgtool calibrate-arm`` and ``hgtool export``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hgtool import ui
from hgtool.cli import app, err
from hgtool.cli_options import ConfigOpt, ForceOpt, JsonOpt
from hgtool.errors import BadInput
from hgtool.log import files


@app.command("calibrate-arm")
def calibrate_arm(
    out: Annotated[Path, typer.Option("--out", "-o", help="The calibrated rig file to write.",
                                      dir_okay=False, show_default=False)],
    arm_port: Annotated[str | None, typer.Option(
        "--arm-port", help="The servo bus (default: the rig file's \\[arm] port).")] = None,
    force: ForceOpt = False,
    config: ConfigOpt = None,
) -> None:
    """Measure a Feetech (SO-101) arm's joints by hand; write a rig file with their ranges.

    Torque goes off (the arm falls if nothing holds it: support it), you move each joint
    through its range, then put the arm at home; a copy of the rig file with each joint's
    range and zero is written."""
    from hgtool.calibrate_arm import calibrate
    from hgtool.drivers.feetech import FeetechArm
    from hgtool.presenter import enter_pressed
    from hgtool.rig import load_rig

    rig = load_rig(config)
    if rig.arm.protocol != "feetech":
        raise BadInput(f"{config or 'the rig'}: [arm] protocol is {rig.arm.protocol!r}; "
                       "calibrate-arm measures a Feetech arm")
    port = arm_port or rig.arm.port
    if not port:
        raise BadInput("calibrate-arm: no servo bus (--arm-port or [arm] port)")
    files.check_new(out, force)
    with FeetechArm(port, rig.arm) as arm:
        calibrated = calibrate(rig, arm, ui.say, enter_pressed)
    files.write_new(out, calibrated.to_toml(), force)
    err.print(f"{out}: the calibrated rig file (load it with --config {out})")


export = typer.Typer(help="Write recordings in other tools' formats.", no_args_is_help=True)
app.add_typer(export, name="export")


@export.command("lerobot")
def export_lerobot(
    recordings: Annotated[list[Path], typer.Argument(
        help="MCAP recordings, or folders of them.", show_default=False)],
    root: Annotated[Path, typer.Option("--root", help="The dataset folder to create (must not "
                                       "exist).", file_okay=False, show_default=False)],
    repo_id: Annotated[str, typer.Option("--repo-id", help="The dataset's name, as LeRobot "
                                         "and the Hugging Face Hub take it.")] = "hgtool/demonstrations",
    task: Annotated[str | None, typer.Option("--task", help="The task text of every episode "
                                             "(default: each trial's own, centring or picking)."
                                             )] = None,
    include_failed: Annotated[bool, typer.Option(
        "--include-failed", help="Also the trials that timed out or were aborted (by default "
        "only centred trials and lifted picks).")] = False,
    as_json: JsonOpt = False,
) -> None:
    """A LeRobotDataset v3.0 of the recordings' trials, one episode per trial.

    The wrist camera as AV1 video, the arm's state and commands, the guidance force and the
    target. Needs pip install 'hgtool\\[lerobot]'."""
    from hgtool.export.lerobot import export as to_lerobot

    with err.status("exporting") as status:
        result = to_lerobot(recordings, root, repo_id=repo_id, task=task or None,
                            include_failed=include_failed, progress=status.update)
    err.print(f"{result['root']}: {result['episodes']} episodes, {result['frames']} frames at "
              f"{result['fps']} fps ({result['filled_frames']} dropped frames filled)")
    if as_json:
        ui.print_json(result)
