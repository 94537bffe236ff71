"""The ``hgtool`` command line: one thin function per command."""

from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.live import Live
from rich.table import Table
from rich.text import Text

from hgtool import __version__
from hgtool.errors import BadInput, HgtoolError, RunFault

app = typer.Typer(
    name="hgtool",
    help="Haptically guided teleoperation, and learning manipulation tasks from it.",
    add_completion=False,
    pretty_exceptions_enable=False,
    no_args_is_help=True,
)
err = Console(stderr=True)

ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="Rig file (TOML); without it, the simulated rig.",
                 dir_okay=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]


def _version(value: bool) -> None:
    if value:
        print(f"hgtool {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    verbose: Annotated[int, typer.Option("--verbose", "-v", count=True,
                                         help="More diagnostics on stderr (-vv: debug).")] = 0,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)


@app.command()
def record(
    sim: Annotated[bool, typer.Option("--sim", help="Use the simulated rig (no hardware).")] = False,
    trials: Annotated[int, typer.Option("--trials", "-n", min=1, help="How many trials.")] = 20,
    places: Annotated[int | None, typer.Option(
        "--places", min=1, help="Use the rig's first K places; beyond those, draw more "
        "(seeded) from where the object starts in view. Default: all the rig's places.")] = None,
    guidance: Annotated[str, typer.Option(
        "--guidance", help="Guidance force: on, off, or alternate (on for even trials).")] = "on",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulation.")] = 0,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="MCAP file to write (never overwritten). "
        "Default: hgtool-<date>-<time>.mcap", dir_okay=False)] = None,
    realtime: Annotated[bool, typer.Option(
        "--realtime", help="Pace the simulation like hardware (default: as fast as possible).")
    ] = False,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Record guided teleoperation trials to an MCAP file."""
    from hgtool.record import RecordOptions, Session
    from hgtool.rig import load_rig

    if guidance not in ("on", "off", "alternate"):
        raise BadInput(f"--guidance: expected on, off or alternate, got {guidance!r}")
    rig = load_rig(config)
    if not sim and not _all_simulated(rig):
        raise BadInput(
            "this version drives the simulated rig only: use --sim "
            "(the real drivers for camera, joystick and arm are not part of it yet)")
    if out is None:
        import datetime

        out = Path(datetime.datetime.now().strftime("hgtool-%Y%m%d-%H%M%S.mcap"))
    opts = RecordOptions(out=out, trials=trials, places=places, guidance=guidance,  # type: ignore[arg-type]
                         seed=seed, realtime=realtime)
    with _status_line() as status:
        result = Session(rig, opts, status=status).run()
    _print_summary(result)
    if as_json:
        print(json.dumps(result.to_json()))
    if result.fault:
        raise RunFault(f"{result.fault}; the recording {result.out} was closed and is readable")


def _all_simulated(rig) -> bool:
    return (rig.camera.source, rig.joystick.device, rig.arm.protocol) == ("sim", "sim", "sim")


class _status_line:
    """The rich live status line on stderr (only on a terminal)."""

    def __enter__(self):
        self.live = Live(Text(""), console=err, auto_refresh=False, transient=True) \
            if err.is_terminal else None
        if self.live is not None:
            self.live.__enter__()
        return self.update if self.live is not None else None

    def update(self, s) -> None:
        text = Text.assemble(
            (f"trial {s.trial}/{s.trials}", "bold"), f"  place {s.place}  ",
            ("guided" if s.guided else "unguided", "green" if s.guided else "yellow"),
            f"  {s.phase}  {s.elapsed_s:7.1f} s  {s.fps:5.0f} fps  dropped {s.dropped_frames}")
        assert self.live is not None
        self.live.update(text, refresh=True)

    def __exit__(self, *exc) -> None:
        if self.live is not None:
            self.live.__exit__(*exc)


def _print_summary(result) -> None:
    table = Table(title=f"{result.out}", title_justify="left")
    for col in ("trial", "place", "guidance", "centred", "time to centre (ms)"):
        table.add_column(col, justify="right")
    for t in result.trials:
        table.add_row(str(t.index + 1), str(t.place + 1), "on" if t.guidance else "off",
                      "yes" if t.centered else t.outcome,
                      "—" if math.isnan(t.time_ms) else f"{t.time_ms:.0f}")
    for guided in (True, False):
        times = [t.time_ms for t in result.trials if t.guidance == guided and t.centered]
        runs = [t for t in result.trials if t.guidance == guided]
        if runs:
            mean = f"{sum(times) / len(times):.0f}" if times else "—"
            table.add_row("mean", "", "on" if guided else "off",
                          f"{len(times)}/{len(runs)}", mean, style="bold")
    err.print(table)
    err.print(
        f"{result.frames} frames, {result.duration_s:.1f} s of rig time in {result.wall_s:.1f} s; "
        f"dropped frames {result.dropped_frames}, dropped log messages "
        f"{result.dropped_messages}; per-tick work p50 {result.work_ms_p50:.3f} ms, "
        f"p99 {result.work_ms_p99:.3f} ms")


def main() -> None:
    """Entry point: errors become one line on stderr and an exit code (2: bad input, 1: run-time)."""
    try:
        app(standalone_mode=False)
    except HgtoolError as exc:
        err.print(f"hgtool: error: {exc}", markup=False, highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        err.print("hgtool: aborted", markup=False)
        sys.exit(1)
    except KeyboardInterrupt:
        err.print("hgtool: interrupted", markup=False)
        sys.exit(1)
    except Exception as exc:  # click's usage errors
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(exc.exit_code)
        raise
