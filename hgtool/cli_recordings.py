"""The commands on a recording: ``hgtool inspect``, ``hgtool recover`` and ``hgtool plot``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hgtool import ui
from hgtool.cli import app, err
from hgtool.cli_options import ForceOpt, JsonOpt
from hgtool.errors import BadInput
from hgtool.log import files


@app.command()
def inspect(
    recording: Annotated[Path, typer.Argument(help="An MCAP recording.", show_default=False)],
    as_json: JsonOpt = False,
) -> None:
    """Topics, rates, duration, version and seed, trials, dropped frames; complete or cut short."""
    from hgtool.log.inspection import inspect as look

    found = look(recording)
    ui.print_inspection(found)
    if as_json:
        ui.print_json(found.to_json())


@app.command()
def recover(
    recording: Annotated[Path, typer.Argument(help="A recording cut short by a crash.",
                                              show_default=False)],
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="The complete file to write. Default: NAME-recovered.mcap beside it.",
        dir_okay=False)] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace OUT if it exists.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Rewrite a recording cut short into a complete, indexed MCAP.

    Every message of its complete chunks is kept."""
    from hgtool.log.inspection import recover as rescue

    out = out or recording.with_name(f"{recording.stem}-recovered.mcap")
    result = rescue(recording, out, force)
    j = result.to_json()
    err.print(f"{out}: {j['messages']} messages recovered, {j['duration_s']:.1f} s of recording")
    if as_json:
        ui.print_json(j)


@app.command()
def plot(
    recording: Annotated[Path, typer.Argument(help="An MCAP recording.", show_default=False)],
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="PNG to write. Default: NAME.png (NAME-trialN.png) beside it.",
        dir_okay=False)] = None,
    trial: Annotated[int | None, typer.Option(
        "--trial", min=1, help="Only this trial (numbered from 1, as inspect lists them).")] = None,
    force: ForceOpt = False,
) -> None:
    """Distance from the centre against time and the end-effector path, per trial."""
    from hgtool.bench.figures import plot_recording
    from hgtool.log.inspection import no_messages
    from hgtool.log.reader import check_mcap, read_recording
    from hgtool.log.series import trial_series

    check_mcap(recording)
    out = out or recording.with_name(recording.stem + ("" if trial is None else f"-trial{trial}")
                                     + ".png")
    files.check_new(out, force)
    rec = read_recording(recording, topics=["/trial", "/vision/target", "/arm/state"])
    if not rec.messages and not rec.schemas:  # not a channel: as inspect says it
        raise no_messages(recording, rec.complete)
    series = trial_series(rec)
    if trial is not None:
        series = [s for s in series if s.trial + 1 == trial]  # the recording counts from 0
    if not series:
        raise BadInput(f"{recording}: no {'trial ' + str(trial) if trial is not None else 'trials'}"
                       " to plot")
    plot_recording(series, out, f"{recording.name}" + (f", trial {trial}" if trial is not None else ""),
                   force)
    err.print(f"{out}: {len(series)} trial(s)")
