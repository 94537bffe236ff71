"""The ``hgtool`` command line: one thin function per command."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hgtool import __version__, ui
from hgtool.cli_help import reflow_help, untyped_flags
from hgtool.cli_options import (
    BAUDS,
    MAX_PLACES,
    MAX_SEED,
    MAX_TRIALS,
    ConfigOpt,
    FoxgloveHostOpt,
    FoxgloveOpt,
    FoxglovePortOpt,
    GuidanceLawOpt,
    JsonOpt,
    TaskOpt,
    ViewHostOpt,
    ViewOpt,
    ViewPortOpt,
)
from hgtool.errors import BadInput, HgtoolError, RunFault
from hgtool.log import files
from hgtool.log.writer_start import started_ahead

if TYPE_CHECKING:
    from hgtool.rig import Rig

app = typer.Typer(
    name="hgtool",
    help="Haptically guided teleoperation, and learning manipulation tasks from it.",
    add_completion=False,
    pretty_exceptions_enable=False,
    no_args_is_help=True,
)
err = ui.err


def task_rig(config: Path | None, task: str) -> Rig:
    """The rig a command runs ``task`` on: the one ``--config`` names, else the task's
    default, said on stderr when it is not the built-in rig."""
    from hgtool.rig import load_rig
    from hgtool.rig_file import default_rig_name

    name = default_rig_name(task) if config is None else None
    if name is not None:
        err.print(f"--task {task} without --config: on the simulated {name} (--config {name}); "
                  "the Pioneer Arm cannot square its jaws (docs/grasp.md)", highlight=False,
                  markup=False, soft_wrap=True)
    return load_rig(config, task)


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
    trials: Annotated[int, typer.Option("--trials", "-n", min=1, max=MAX_TRIALS,
                                        help="How many trials.")] = 20,
    places: Annotated[int | None, typer.Option(
        "--places", min=1, max=MAX_PLACES, help="Use the rig's first K places; beyond those, draw more "
        "(seeded) from where the object starts in view. Default: all the rig's places.")] = None,
    guidance: Annotated[str, typer.Option(
        "--guidance", help="Guidance force: on, off, or alternate (on for even trials).")] = "on",
    seed: Annotated[int, typer.Option("--seed", min=0, max=MAX_SEED, help="Seed of the simulation.")] = 0,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="MCAP file to write (never overwritten). "
        "Default: hgtool-<date>-<time>.mcap (-2, -3 ... if taken)", dir_okay=False)] = None,
    realtime: Annotated[bool, typer.Option(
        "--realtime", help="Pace the simulation like hardware (default: as fast as possible).")
    ] = False,
    camera: Annotated[str | None, typer.Option(
        "--camera", help="Camera: a device index, /dev/videoN or a video file (overrides the "
        "rig file).")] = None,
    joystick: Annotated[str | None, typer.Option(
        "--joystick", help="Force-feedback stick: auto or /dev/input/eventN (overrides the "
        "rig file).")] = None,
    operator: Annotated[str, typer.Option(
        "--operator", help="Who drives: sim (the simulated person, with --sim), the rig "
        "file's stick, or browser: you, at the live view's page (keyboard or gamepad; the "
        "guidance is its arrow). browser runs in real time.")] = "sim",
    arm_port: Annotated[str | None, typer.Option(
        "--arm-port", help="Drive the arm through its real driver on this serial port "
        "(with --sim: a simulated controller from `hgtool sim-arm`).")] = None,
    arm_protocol: Annotated[str | None, typer.Option(
        "--arm-protocol", help="p2os (Pioneer Arm), ssc32 or feetech (STS3215 servos: an "
        "SO-101; without torque it falls under gravity, see \\[arm] torque_at_exit); default: "
        "the rig file's.")] = None,
    baud: Annotated[int | None, typer.Option(
        "--baud", help=f"Serial rate ({', '.join(map(str, BAUDS))}); default: the rig file's.")
                    ] = None,
    fault: Annotated[list[str] | None, typer.Option(
        "--fault", help="Inject a fault into a simulated device: camera@5s, arm@3s, "
        "joystick@2s, disk@4s (repeatable).")] = None,
    command_noise: Annotated[float, typer.Option(
        "--command-noise", min=0.0, max=10.0, help="Disturb the arm's commands by this many "
        "degrees (slow noise) while the person drives, so that the recording teaches a "
        "learned policy how to correct (default 0: none).")] = 0.0,
    task: TaskOpt = "center",
    guidance_law: GuidanceLawOpt = None,
    view: ViewOpt = None,
    view_port: ViewPortOpt = 8090,
    view_host: ViewHostOpt = "127.0.0.1",
    foxglove: FoxgloveOpt = False,
    foxglove_port: FoxglovePortOpt = 8765,
    foxglove_host: FoxgloveHostOpt = "127.0.0.1",
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Record guided teleoperation trials to an MCAP file.

    With --sim, every device the command line does not name is simulated (the arm, the
    eye-in-hand camera, the stick and a model of the person). Without it, the rig file's
    devices: before each trial you are told where to put the object; the start button (or
    Enter) begins the trial, the abort button ends it, the end button ends the session.
    """
    if guidance not in ("on", "off", "alternate"):
        raise BadInput(f"--guidance: expected on, off or alternate, got {guidance!r}")
    if baud is not None and baud not in BAUDS:
        raise BadInput(f"--baud: expected one of {', '.join(map(str, BAUDS))}, got {baud}")
    if task not in ("center", "grasp"):
        raise BadInput(f"--task: expected center or grasp, got {task!r}")
    if operator not in ("sim", "browser"):
        raise BadInput(f"--operator: expected sim or browser, got {operator!r}")
    if operator == "browser":
        if joystick is not None:
            raise BadInput("--operator browser and --joystick cannot be used together")
        joystick = "browser"
    # a simulated run's writer process imports (0.2–0.3 s) while this one does
    with started_ahead(sim and not realtime and not foxglove) as writer:
        from hgtool.guidance.law import LawFile
        from hgtool.session import RecordOptions, Session

        rig = task_rig(config, task)
        if out is None:
            out = files.timestamped("hgtool")
        opts = RecordOptions(out=out, trials=trials, places=places, guidance=guidance,  # type: ignore[arg-type]
                             seed=seed, realtime=realtime, sim=sim, camera=camera,
                             joystick=joystick, arm_port=arm_port, arm_protocol=arm_protocol,
                             baud=baud, faults=tuple(fault or ()), view=view,
                             view_port=view_port, command_noise_deg=command_noise, task=task,
                             view_host=view_host, foxglove_host=foxglove_host,
                             foxglove_port=foxglove_port if foxglove else None, say=ui.say,
                             guidance_law=LawFile.parse(guidance_law) if guidance_law else None)
        with ui.status_line() as status:
            result = Session(rig, opts, status=status, writer=writer).run()
    ui.print_record_summary(result)
    if as_json:
        ui.print_json(result.to_json())
    if result.fault:
        raise RunFault(f"{result.fault}; the recording {result.out} was closed and is readable")


@app.command("sim-arm")
def sim_arm(
    protocol: Annotated[str, typer.Option(
        help="p2os (Pioneer Arm controller), ssc32, or feetech (a chain of STS3215 servos, "
        "as in an SO-101).")] = "p2os",
    config: ConfigOpt = None,
    init_s: Annotated[float, typer.Option(
        min=0.0, max=10.0, help="How long ARM_INIT keeps the controller busy (s).")] = 0.7,
) -> None:
    """Run a simulated arm controller behind a pseudo-terminal and print its path.

    It answers the real protocol byte for byte; point `hgtool record --sim --arm-port PATH
    --arm-protocol PROTOCOL` at it. Ctrl-C ends it.
    """
    import time

    from hgtool.rig import load_rig
    from hgtool.sim.pty_arm import P2OSController, PtyController, SSC32Controller
    from hgtool.sim.pty_feetech import FeetechController

    rig = load_rig(config)
    sim: PtyController
    if protocol == "p2os":
        sim = P2OSController(rig, init_s=init_s)
    elif protocol == "ssc32":
        sim = SSC32Controller(rig)
    elif protocol == "feetech":
        sim = FeetechController(rig)
    else:
        raise BadInput(f"--protocol: expected p2os, ssc32 or feetech, got {protocol!r}")
    import signal

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)  # a service manager, or kill, ends it cleanly too
    print(sim.path, flush=True)
    err.print(f"simulated {protocol} controller on {sim.path} (Ctrl-C to stop)")
    sim.start()
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()


@app.command()
def fftest(
    joystick: Annotated[str, typer.Option("--joystick", help="auto or /dev/input/eventN.")] = "auto",
    level: Annotated[float, typer.Option(min=0.05, max=1.0, help="Force, of the maximum.")] = 0.5,
    seconds: Annotated[float, typer.Option(min=0.2, max=5.0, help="How long each force plays.")
                       ] = 1.0,
    config: ConfigOpt = None,
) -> None:
    """Play a force each way on the stick, ask which way it moved, print the force signs."""
    import time

    from hgtool.drivers.evdev_haptics import EvdevHaptics, find_device
    from hgtool.drivers.fftest import MOVES, run_fftest
    from hgtool.rig import load_rig

    cfg = load_rig(config).joystick.model_copy(update={"force_signs": [1.0, 1.0]})
    haptics = EvdevHaptics(find_device(joystick), cfg)
    if haptics.rendering != "constant":
        haptics.close()
        raise BadInput(f"{joystick}: this device has no directed force (it renders "
                       f"{haptics.rendering}); fftest finds the signs of an FF_CONSTANT stick")

    def play(fx: float, fy: float, duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:  # keep the watchdog fed while it plays
            haptics.set_force(fx, fy)
            time.sleep(0.02)
        haptics.set_force(0.0, 0.0)

    def ask(prompt: str) -> str:
        while (answer := typer.prompt(prompt).strip().lower()[:1]) not in MOVES:
            err.print("answer r, l, f, b or n")
        return answer

    err.print("Hold the stick lightly, hand on the grip.")
    try:
        sx, sy = run_fftest(play, ask, level, seconds)
    except ValueError as exc:
        raise RunFault(f"fftest: {exc}") from None
    finally:
        haptics.close()
    print(f"force_signs = [{sx:.1f}, {sy:.1f}]   # put this in the [joystick] table of your rig file")


@app.command()
def devices(as_json: JsonOpt = False) -> None:
    """List cameras, input devices (axes, force feedback) and serial ports for a rig file."""
    from hgtool.drivers.discover import discover

    found = discover()
    ui.print_devices(found)
    if as_json:
        ui.print_json(found)


# the other commands register themselves on ``app`` (or ``bench``) when imported
bench = typer.Typer(help="Measure: the centring study, the loop, arm drivers, learning.",
                    no_args_is_help=True)
app.add_typer(bench, name="bench")
# first: the help lists commands as they register, a recording's tools before train's
import hgtool.cli_recordings  # noqa: E402, F401
from hgtool import cli_bench, cli_bench_speed, cli_learn, cli_tools  # noqa: E402, F401

reflow_help(app)  # the commands' paragraphs wrap to the terminal
untyped_flags()  # --json, not --json <bool>


def _click_error(name: str) -> type[Exception]:
    """click's exception class ``name`` (typer vendors click in newer releases)."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == name)


def main() -> None:
    """Entry point. Every error is one line on stderr with its exit code: 2 for bad usage
    or input (typer's usage errors too), 1 for a run-time failure, 130 for an interrupt
    that came before there was anything to end safely."""
    from hgtool import signals

    # OpenCV's worker pool, unless the user sets it: a frame's operations are too small to
    # share out, and the cores are the loop's and the writer's (docs/loop.md)
    os.environ.setdefault("OPENCV_FOR_THREADS_NUM", "1")
    usage_error, click_exception = _click_error("UsageError"), _click_error("ClickException")
    try:
        with signals.installed():
            # named hgtool however started (click would say "python -m pytest" in tests)
            code = app(standalone_mode=False, prog_name="hgtool")
    except HgtoolError as exc:
        err.print(f"hgtool: error: {exc}", markup=False, highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    except usage_error as exc:
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError":  # typer has printed the help
            sys.exit(2)
        where = ctx.command_path if ctx is not None else "hgtool"
        hint = f" (see {where} --help)" if ctx is not None else ""
        message = " ".join(exc.format_message().split())  # type: ignore[attr-defined]
        err.print(f"{where}: error: {message}{hint}", markup=False, highlight=False,
                  soft_wrap=True)
        sys.exit(2)
    except click_exception as exc:
        message = " ".join(exc.format_message().split())  # type: ignore[attr-defined]
        err.print(f"hgtool: error: {message}", markup=False, highlight=False, soft_wrap=True)
        sys.exit(getattr(exc, "exit_code", 1))
    except (KeyboardInterrupt, typer.Abort):
        code = 130
    if code == 130:  # typer turns an interrupt into exit 130
        err.print(f"hgtool: {signals.reason()}", markup=False, highlight=False)
    sys.exit(code if isinstance(code, int) else 0)
