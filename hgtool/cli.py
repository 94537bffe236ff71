"""The ``hgtool`` command line: one thin function per command."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from hgtool import __version__, ui
from hgtool.errors import BadInput, HgtoolError, RunFault
from hgtool.log import files

app = typer.Typer(
    name="hgtool",
    help="Haptically guided teleoperation, and learning manipulation tasks from it.",
    add_completion=False,
    pretty_exceptions_enable=False,
    no_args_is_help=True,
)
err = ui.err
# Bounds of counts a person might mistype: a run of more would take days, not finish
MAX_TRIALS, MAX_PLACES, MAX_STEPS, MAX_SEED = 10_000, 1_000, 1_000_000, 2**32 - 1
BAUDS = (9600, 19200, 38400, 57600, 115200)  # the rig file's [arm] baud choices

ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="Rig file (TOML); without it, the simulated rig.",
                 dir_okay=False),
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
    "--foxglove", help="Also stream every topic live to the Foxglove app (WebSocket; needs "
    "pip install 'hgtool\\[foxglove]').")]  # \\[: rich markup eats a plain [
FoxglovePortOpt = Annotated[int, typer.Option("--foxglove-port", min=0, max=65535, help=_PORT_HELP)]
FoxgloveHostOpt = Annotated[str, typer.Option("--foxglove-host", help=_HOST_HELP)]


def _timestamped(prefix: str) -> Path:
    """A default recording name: PREFIX-<date>-<time>.mcap in the current folder."""
    import datetime

    return Path(datetime.datetime.now().strftime(f"{prefix}-%Y%m%d-%H%M%S.mcap"))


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
        "Default: hgtool-<date>-<time>.mcap", dir_okay=False)] = None,
    realtime: Annotated[bool, typer.Option(
        "--realtime", help="Pace the simulation like hardware (default: as fast as possible).")
    ] = False,
    camera: Annotated[str | None, typer.Option(
        "--camera", help="Camera: a device index, /dev/videoN or a video file (overrides the "
        "rig file).")] = None,
    joystick: Annotated[str | None, typer.Option(
        "--joystick", help="Force-feedback stick: auto or /dev/input/eventN (overrides the "
        "rig file).")] = None,
    arm_port: Annotated[str | None, typer.Option(
        "--arm-port", help="Drive the arm through its real driver on this serial port "
        "(with --sim: a simulated controller from `hgtool sim-arm`).")] = None,
    arm_protocol: Annotated[str | None, typer.Option(
        "--arm-protocol", help="p2os (Pioneer Arm) or ssc32; default: the rig file's.")] = None,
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
    from hgtool.rig import load_rig
    from hgtool.session import RecordOptions, Session

    if guidance not in ("on", "off", "alternate"):
        raise BadInput(f"--guidance: expected on, off or alternate, got {guidance!r}")
    if baud is not None and baud not in BAUDS:
        raise BadInput(f"--baud: expected one of {', '.join(map(str, BAUDS))}, got {baud}")
    rig = load_rig(config)
    if out is None:
        out = _timestamped("hgtool")
    opts = RecordOptions(out=out, trials=trials, places=places, guidance=guidance,  # type: ignore[arg-type]
                         seed=seed, realtime=realtime, sim=sim, camera=camera,
                         joystick=joystick, arm_port=arm_port, arm_protocol=arm_protocol,
                         baud=baud, faults=tuple(fault or ()), view=view, view_port=view_port,
                         command_noise_deg=command_noise,
                         view_host=view_host, foxglove_host=foxglove_host,
                         foxglove_port=foxglove_port if foxglove else None,
                         say=ui.say)
    with ui.status_line() as status:
        result = Session(rig, opts, status=status).run()
    ui.print_record_summary(result)
    if as_json:
        ui.print_json(result.to_json())
    if result.fault:
        raise RunFault(f"{result.fault}; the recording {result.out} was closed and is readable")


@app.command("sim-arm")
def sim_arm(
    protocol: Annotated[str, typer.Option(help="p2os (Pioneer Arm controller) or ssc32.")] = "p2os",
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
    from hgtool.sim.pty_arm import Controller, P2OSController, SSC32Controller

    rig = load_rig(config)
    sim: Controller
    if protocol == "p2os":
        sim = P2OSController(rig, init_s=init_s)
    elif protocol == "ssc32":
        sim = SSC32Controller(rig)
    else:
        raise BadInput(f"--protocol: expected p2os or ssc32, got {protocol!r}")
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


@app.command()
def inspect(
    recording: Annotated[Path, typer.Argument(help="An MCAP recording.", show_default=False)],
    as_json: JsonOpt = False,
) -> None:
    """Topics, rates, duration, version and seed, trials, dropped frames; complete or cut short."""
    from hgtool.log.inspect import inspect as look

    found = look(recording)
    ui.print_inspection(found)
    if as_json:
        ui.print_json(found.to_json())


@app.command()
def recover(
    recording: Annotated[Path, typer.Argument(help="A recording cut short by a crash.",
                                              show_default=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="The complete file to write.",
                                      dir_okay=False)],
    force: Annotated[bool, typer.Option("--force", help="Replace OUT if it exists.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Rewrite a recording cut short into a complete, indexed MCAP with every message of its
    complete chunks."""
    from hgtool.log.inspect import recover as rescue

    result = rescue(recording, out, force)
    j = result.to_json()
    err.print(f"{out}: {j['messages']} messages recovered, {j['duration_s']:.1f} s of recording")
    if as_json:
        ui.print_json(j)


@app.command()
def plot(
    recording: Annotated[Path, typer.Argument(help="An MCAP recording.", show_default=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="PNG to write.", dir_okay=False)],
    trial: Annotated[int | None, typer.Option("--trial", min=0, help="Only this trial.")] = None,
    force: ForceOpt = False,
) -> None:
    """Distance from the centre against time and the end-effector path, per trial."""
    from hgtool.bench.figures import plot_recording
    from hgtool.log.inspect import check_mcap
    from hgtool.log.reader import read_recording
    from hgtool.log.series import trial_series

    check_mcap(recording)
    files.check_new(out, force)
    series = trial_series(read_recording(recording, topics=["/trial", "/vision/target",
                                                            "/arm/state"]))
    if trial is not None:
        series = [s for s in series if s.trial == trial]
    if not series:
        raise BadInput(f"{recording}: no {'trial ' + str(trial) if trial is not None else 'trials'}"
                       " to plot")
    plot_recording(series, out, f"{recording.name}" + (f", trial {trial}" if trial is not None else ""),
                   force)
    err.print(f"{out}: {len(series)} trial(s)")


@app.command()
def train(
    recordings: Annotated[list[Path], typer.Argument(
        help="MCAP recordings, or folders of them.", show_default=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="Model file to write (safetensors).",
                                      dir_okay=False)],
    arch: Annotated[str, typer.Option(help="hierarchical (the paper's) or flat.")] = "hierarchical",
    history: Annotated[int, typer.Option(min=0, max=100, help="Past angles H per joint in the input.")] = 3,
    hidden: Annotated[int, typer.Option(min=1, max=1024, help="Hidden units of each net.")] = 32,
    epochs: Annotated[int, typer.Option(
        min=1, max=100_000, help="Most one-step iterations per net (full-batch L-BFGS).")] = 300,
    rollout_epochs: Annotated[int, typer.Option(
        min=0, max=100_000, help="Most epochs fine-tuning each net on its own rollouts (0: none).")] = 150,
    val_fraction: Annotated[float, typer.Option(
        min=0.0, max=0.9, help="Share of trials held out (early stopping, figures).")] = 0.2,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="Seed of the split and the weights.")] = 0,
    teacher_forcing: Annotated[bool, typer.Option(
        "--teacher-forcing/--no-teacher-forcing",
        help="Train level n on the recorded lower-joint angles, or on the lower levels' outputs.")
    ] = True,
    include_failed: Annotated[bool, typer.Option(
        "--include-failed", help="Also learn from trials that timed out or were aborted.")] = False,
    settle_steps: Annotated[int, typer.Option(
        min=0, max=10_000, help="Steps of holding still appended to each centred trial (learning only): "
        "for recordings whose trials end as soon as the object is centred (trials.settle_s = 0, "
        "or made before hgtool recorded the settling).")] = 0,
    teacher: Annotated[str, typer.Option(
        "--teacher", help="What the nets learn at each state: person (the simulated person's "
        "answer there; simulated recordings only), commands (the recorded command, the "
        "paper's way), or auto (person where the person was simulated).")] = "auto",
    cut_idle: Annotated[bool, typer.Option(
        "--cut-idle/--keep-idle", help="Learn each trial from its first movement on (the "
        "person deciding which way to push is not a thing a model can see).")] = True,
    hold: Annotated[bool, typer.Option(
        "--hold/--no-hold", help="Also learn when the person lets go of the stick (every "
        "joint then keeps its angle).")] = True,
    as_json: JsonOpt = False,
) -> None:
    """Learn the commanded joint-angle sequence with the paper's hierarchical network."""
    from hgtool.learn.train import TrainConfig, train_model
    from hgtool.sim.teacher import PersonTeacher

    if arch not in ("hierarchical", "flat"):
        raise BadInput(f"--arch: expected hierarchical or flat, got {arch!r}")
    if teacher not in ("auto", "person", "commands"):
        raise BadInput(f"--teacher: expected auto, person or commands, got {teacher!r}")
    cfg = TrainConfig(arch=arch, history=history, hidden=hidden, epochs=epochs,  # type: ignore[arg-type]
                      rollout_epochs=rollout_epochs, val_fraction=val_fraction, seed=seed,
                      teacher_forcing=teacher_forcing, include_failed=include_failed,
                      settle_steps=settle_steps, teacher=teacher, cut_idle=cut_idle,  # type: ignore[arg-type]
                      hold=hold)
    with ui.level_progress() as progress:
        report = train_model(recordings, cfg, out, progress, ask=PersonTeacher)
    ui.print_train_report(report)
    if as_json:
        ui.print_json(report.to_json())


def _xy(value: str | None, option: str) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        x, y = (float(v) for v in value.split(","))
    except ValueError:
        raise BadInput(f"{option}: expected X,Y in metres (e.g. 0.35,0.02), got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= 10 and abs(y) <= 10):
        raise BadInput(f"{option}: expected finite X,Y within 10 m, got {value!r}")
    return (x, y)


def _exclusive(*options: tuple[str, bool]) -> None:
    """At most one of these options (name, given) may be given."""
    given = [name for name, on in options if on]
    if len(given) > 1:
        raise BadInput(f"{' and '.join(given)} cannot be used together")


@app.command()
def replay(
    model: Annotated[Path, typer.Argument(help="A model file from hgtool train.", show_default=False)],
    dry_run: Annotated[bool, typer.Option("--dry-run", help="On the simulated rig: no device is touched.")
                       ] = False,
    recording: Annotated[Path | None, typer.Option(
        "--recording", help="Replay this recording's trial(s) from their start state and "
        "compare (with --trial N or --held-out).")] = None,
    trial: Annotated[int | None, typer.Option("--trial", min=0, help="The trial's number in the recording.")
                     ] = None,
    held_out: Annotated[bool, typer.Option(
        "--held-out", help="Every trial of --recording that the model held out in training.")] = False,
    place: Annotated[str | None, typer.Option("--place", help="The object at X,Y (m, base frame).")
                     ] = None,
    places: Annotated[int | None, typer.Option(
        "--places", min=1, max=MAX_PLACES, help="K new places (none near the training ones), 5 s each: how "
        "many end held in the centre area (by the simulation's truth), reached it, and how "
        "soon, beside the simulated person and the hand-written visual servo at the same "
        "places (a dry run with no other mode: 20).")] = None,
    steps: Annotated[int | None, typer.Option("--steps", min=1, max=MAX_STEPS,
                                              help="Frames per replay.")] = None,
    controller: Annotated[str, typer.Option(
        "--controller", help="Dry run: what drives the arm: the model, or visual-servo (the "
        "hand-written baseline, alone).")] = "model",
    open_loop: Annotated[bool, typer.Option(
        "--open-loop", help="Feed the trial's recorded object positions instead of the camera.")
    ] = False,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED,
                                      help="Seed of the simulation and of drawn places.")] = 0,
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="MCAP file of the replay. Default: replay-<date>-<time>.mcap",
        dir_okay=False)] = None,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="PNG: teleoperated and learned end-effector paths side by side.",
        dir_okay=False)] = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace the --plot file if it exists (the recording never is).")] = False,
    speed: Annotated[float, typer.Option(min=0.05, max=1.0, help="Live: joint speed scale.")] = 0.5,
    yes: Annotated[bool, typer.Option("--yes", help="Live: skip the confirmation.")] = False,
    sim: Annotated[bool, typer.Option(
        "--sim", help="Live, but simulate every device the command line does not name.")] = False,
    camera: Annotated[str | None, typer.Option(
        "--camera", help="Live: camera index, /dev/videoN or video file (overrides the rig file).")
    ] = None,
    joystick: Annotated[str | None, typer.Option(
        "--joystick", help="Live: the stick with the deadman button, auto or /dev/input/eventN.")
    ] = None,
    arm_port: Annotated[str | None, typer.Option(
        "--arm-port", help="Live: the arm's serial port (with --sim: a `hgtool sim-arm` pty).")
    ] = None,
    arm_protocol: Annotated[str | None, typer.Option(
        "--arm-protocol", help="Live: p2os or ssc32 (default: the rig file's).")] = None,
    view: ViewOpt = None,
    view_port: ViewPortOpt = 8090,
    view_host: ViewHostOpt = "127.0.0.1",
    foxglove: FoxgloveOpt = False,
    foxglove_port: FoxglovePortOpt = 8765,
    foxglove_host: FoxgloveHostOpt = "127.0.0.1",
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Run a learned model: --dry-run on the simulated rig, or live on the arm, safely.

    Live: the plan (model, rig, speed, the arm's own limits) is shown and must be confirmed
    before the arm is powered; the arm moves to the start slowly; the model runs only while
    the deadman button is held (release: the arm holds); a NaN or out-of-range output, a
    lost object or a device fault holds the arm, then stops or parks it (exit 1).
    """
    from hgtool.bench.figures import figure_replay
    from hgtool.learn.policy import load_policy
    from hgtool.replay import dry_run as run_dry
    from hgtool.replay import live
    from hgtool.rig import load_rig

    policy = load_policy(model)
    rig = load_rig(config)
    if out is None:
        out = _timestamped("replay")
    from hgtool.session import check_out

    check_out(out)  # before anything moves, not after
    if plot is not None:
        files.check_new(plot, force, what="--plot")
    if recording is not None and trial is None and not held_out:
        raise BadInput("--recording: say which trial (--trial N) or --held-out")
    _exclusive(("--trial", trial is not None), ("--held-out", held_out))
    _exclusive(("--recording", recording is not None), ("--place", place is not None),
               ("--places", places is not None))
    if recording is None and (trial is not None or held_out):
        raise BadInput(f"{'--trial' if trial is not None else '--held-out'} picks trials of "
                       "--recording: give one")
    if dry_run:
        _exclusive(("--dry-run", True), ("--sim", sim))  # a dry run is always simulated
    elif places is not None or open_loop or controller != "model" or recording is not None:
        raise BadInput("--places, --recording, --open-loop and --controller are for dry runs "
                       "(--dry-run)")
    if dry_run:
        if foxglove or view:
            raise BadInput(f"{'--foxglove' if foxglove else '--view'} watches a live replay; a "
                           "dry run is recorded to --out: open that in Foxglove")
        result = run_dry(policy, rig, out, recording=recording, trial=trial, held_out=held_out,
                         place=_xy(place, "--place"), places=places, steps=steps, seed=seed,
                         open_loop=open_loop, controller=controller)
    else:
        def confirm(plan: str) -> bool:
            err.print(plan, markup=False, highlight=False)
            return yes or typer.confirm("Move the arm?", default=False)

        result = live(policy, rig, out, model=str(model), speed=speed, confirm=confirm,
                      say=ui.say,
                      steps=steps, sim=sim, camera=camera, joystick=joystick, arm_port=arm_port,
                      arm_protocol=arm_protocol, place=_xy(place, "--place"), seed=seed,
                      view=view, view_port=view_port, view_host=view_host,
                      foxglove=(foxglove_host, foxglove_port) if foxglove else None)
        if result.out is None:
            err.print("declined: nothing moved")
    if plot is not None and result.trials:
        figure_replay(result.trials, plot, force)
    ui.print_replay(result)
    if as_json:
        ui.print_json(result.to_json())
    if result.fault:
        raise RunFault(f"{result.fault}; the replay {result.out} was closed and is readable")


bench = typer.Typer(help="Measure: the centring study, the loop, arm drivers, learning.",
                    no_args_is_help=True)
app.add_typer(bench, name="bench")


@bench.command("centering")
def bench_centering(
    operator: Annotated[str, typer.Option(
        help="sim (the simulated person) or human (a person on the rig file's devices).")] = "sim",
    trials: Annotated[int, typer.Option(min=2, max=MAX_TRIALS, help="Trials per condition.")] = 20,
    places: Annotated[int, typer.Option(min=1, max=MAX_PLACES, help="Places the trials rotate over.")] = 5,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="Seed of the first simulated person.")] = 0,
    people: Annotated[int, typer.Option(
        min=1, max=100, help="Simulated people per condition, pooled (a real study has one).")] = 10,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the outputs.",
                                      file_okay=False)] = Path("centering"),
    variants: Annotated[bool, typer.Option(
        "--variants", help="Simulated people only: also run the guided condition with the "
        "guidance changed one way at a time (zero gains, reversed, 90° off, no minimum force, "
        "one gain pair, the literal coefficient rule) and with the person's channels cut, side "
        "by side (variants.md).")] = False,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The paper's centring-time study (Table I, Figures 7 and 8): with and without guidance.

    Writes to the folder: table1.md, trials.csv, summary.json, figure7.png, figure8.png, and
    every trial's recording (guided-N.mcap, unguided-N.mcap for simulated person N).
    """
    import shlex

    from hgtool.bench.centering import run_study
    from hgtool.bench.stats import PAPER
    from hgtool.bench.variants import run_variants, variants_markdown
    from hgtool.rig import load_rig

    if variants and operator != "sim":
        raise BadInput("--variants: the variants are run with simulated people (--operator sim)")
    rig = load_rig(config)
    rows = []
    with ui.status_line() as status:
        study = run_study(rig, out, operator=operator, trials=trials, places=places,
                          seed=seed, people=people, status=status, say=ui.say)
        if variants:
            rows = run_variants(rig, study.table["unguided"]["mean_ms"], people=study.people,
                                seed=seed, trials=trials, places=places,
                                command=shlex.join(["hgtool", *sys.argv[1:]]), status=status)
            files.write_new(out / "variants.md",
                            variants_markdown(rows, study.table["unguided"], PAPER))
    ui.print_table_one(study)
    if rows:
        ui.print_variants(rows, study.table["unguided"])
    if as_json:
        result = study.to_json()
        if rows:
            result["variants"] = [r.to_json() for r in rows]
        ui.print_json(result)


@bench.command("loop")
def bench_loop_cmd(
    resolution: Annotated[str, typer.Option(help="Camera size, WxH (320x240, 640x480, ...).")
                          ] = "320x240",
    seconds: Annotated[float, typer.Option(min=1.0, max=3600.0, help="How long each run lasts.")] = 10.0,
    viewers: Annotated[list[int] | None, typer.Option(
        "--viewers", help="Also run paced with the live view and this many clients watching "
        "(repeatable: --viewers 0 --viewers 1 --viewers 3).")] = None,
    foxglove_clients: Annotated[list[int] | None, typer.Option(
        "--foxglove-clients", help="Also run paced, streaming to Foxglove with this many "
        "clients subscribed to every topic (repeatable; needs hgtool\\[foxglove]).")] = None,
    attack: Annotated[bool, typer.Option(
        "--attack", help="Also run paced with one viewer, with and without hostile clients of "
        "the live view (300 slow connections, 50 flooders, 50 slow stream readers), "
        "alternated twice.")] = False,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The record loop's cost per stage (p50, p99, max), as fast as it runs and paced at the
    camera's rate; ticks over the frame budget; the sustainable rate; CPU use."""
    from hgtool.bench.loop import bench_loop
    from hgtool.rig import load_rig

    try:
        w, h = (int(v) for v in resolution.lower().split("x"))
    except ValueError:
        raise BadInput(f"--resolution: expected WxH such as 320x240, got {resolution!r}") from None
    with err.status(f"running the loop twice for {seconds:.0f} s"):
        result = bench_loop(load_rig(config), (w, h), seconds, tuple(viewers or ()),
                            tuple(foxglove_clients or ()), attack)
    ui.print_loop_bench(result)
    if as_json:
        ui.print_json(result)


@bench.command("calibrate")
def bench_calibrate(
    seeds: Annotated[int, typer.Option(min=1, max=256, help="Simulated people to average over.")] = 16,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Fit the simulated person to the paper's unguided row (how long they wait with no
    idea which way to push, how much a trial teaches the next), then predict the guided
    row with the fitted person: the force reaches them only through what it tells."""
    from hgtool.bench.calibrate import TARGET, calibrate, measure
    from hgtool.bench.stats import PAPER
    from hgtool.rig import load_rig

    rig = load_rig(config)
    with err.status("fitting") as status:
        fit = calibrate(rig, range(seeds), progress=status.update)
        status.update("predicting the guided row")
        guided = measure(rig.model_copy(update={"operator": fit.operator}), "on", range(seeds))
    for decision, rate, rows in fit.steps:
        err.print(f"decision {decision:.3f} s, practice rate {rate:.4f}: unguided "
                  f"{rows.first:.0f} / {rows.last:.0f} ms")
    err.print(f"fitted: decision_s = {fit.operator.decision_s}, practice_rate = "
              f"{fit.operator.practice_rate} (over {seeds} simulated people)")
    err.print(f"unguided {fit.unguided.first:.0f} / {fit.unguided.last:.0f} ms "
              f"(paper {TARGET[0]:.0f} / {TARGET[1]:.0f}); guided, predicted: "
              f"{guided.first:.0f} / {guided.last:.0f} ms (paper "
              f"{PAPER['guided']['first10_ms']:.0f} / {PAPER['guided']['last10_ms']:.0f})")
    if as_json:
        ui.print_json({"decision_s": fit.operator.decision_s,
                       "practice_rate": fit.operator.practice_rate, "seeds": seeds,
                       "unguided_ms": [fit.unguided.first, fit.unguided.last],
                       "guided_predicted_ms": [guided.first, guided.last],
                       "steps": [{"decision_s": d, "practice_rate": r,
                                  "unguided_ms": [rows.first, rows.last]}
                                 for d, r, rows in fit.steps],
                       "paper": PAPER})


@bench.command("arm")
def bench_arm_cmd(
    protocol: Annotated[str, typer.Option(help="p2os or ssc32.")] = "p2os",
    count: Annotated[int, typer.Option(min=10, help="Round trips and ticks to time.")] = 500,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Command round trip of an arm driver over a simulated controller's pty, and the per-tick
    cost of the driver against the in-process simulated arm."""
    from hgtool.bench.arm import bench_arm
    from hgtool.rig import load_rig

    if protocol not in ("p2os", "ssc32"):
        raise BadInput(f"--protocol: expected p2os or ssc32, got {protocol!r}")
    with err.status("measuring") as status:
        result = bench_arm(protocol, count, load_rig(config), progress=status.update)
    ui.print_arm_bench(result)
    if as_json:
        ui.print_json(result)


@bench.command("learning")
def bench_learning(
    recordings: Annotated[list[Path] | None, typer.Argument(
        help="MCAP recordings or folders (or use --sim).", show_default=False)] = None,
    sim: Annotated[int | None, typer.Option(
        "--sim", min=2, max=MAX_TRIALS,
        help="Record this many fresh simulated trials and use those.")] = None,
    sim_places: Annotated[int, typer.Option(
        "--sim-places", min=1, max=MAX_PLACES, help="With --sim: the places those trials rotate over.")] = 20,
    folds: Annotated[int, typer.Option(min=2, max=100, help="k of the k-fold comparison.")] = 5,
    sequences: Annotated[int, typer.Option(
        min=0, help="Also run the paper's test on this many trials: each learned alone, "
        "then replayed on itself (0: skip it).")] = 5,
    places: Annotated[int, typer.Option(
        "--places", min=0, max=MAX_PLACES, help="On a simulated rig: new places, 5 s each, where each "
        "variant's first model, the visual servo and the simulated person drive (0: none).")] = 20,
    guidance_effect: Annotated[bool, typer.Option(
        "--guidance-effect", help="Instead: record --sim N trials over --sim-places places with "
        "guidance and again without (the same people, the same places), learn each (taught by "
        "the person, and the recorded commands), and compare the models at new places.")] = False,
    history: Annotated[int, typer.Option(min=0, max=100)] = 3,
    hidden: Annotated[int, typer.Option(min=1, max=1024)] = 32,
    epochs: Annotated[int, typer.Option(min=1, max=100_000)] = 300,
    rollout_epochs: Annotated[int, typer.Option(min=0, max=100_000)] = 150,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED)] = 0,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Compare the learning variants by k-fold cross-validation, beside the hand-written
    visual servo; or (--guidance-effect) what guided demonstrations teach against unguided."""
    import tempfile

    from hgtool.bench.learning import (
        PAPER_FINAL_ERROR_PCT,
        compare,
        references,
    )
    from hgtool.bench.learning import guidance_effect as effect
    from hgtool.learn.dataset import load_trials
    from hgtool.learn.train import TrainConfig
    from hgtool.rig import load_rig

    base = TrainConfig(history=history, hidden=hidden, epochs=epochs,
                       rollout_epochs=rollout_epochs, seed=seed)
    rig = load_rig(config)
    if guidance_effect:
        if sim is None or recordings:
            raise BadInput("--guidance-effect records its own demonstrations: give --sim N "
                           "(and no recordings)")
        with ui.err.status("guidance effect") as status:
            rows, baseline = effect(rig, base, trials=sim, places=sim_places, seed=seed,
                                    new_places=places or 20, on_step=status.update)
        ui.print_guidance_effect(rows, baseline)
        if as_json:
            ui.print_json({"trials": sim, "places": sim_places, "new_places": places or 20,
                           "rows": [r.to_json() for r in rows],
                           "baseline": baseline.to_json()})
        return
    if (sim is None) == (not recordings):
        raise BadInput("give recordings or --sim N (one of the two)")
    with tempfile.TemporaryDirectory() as tmp:
        if sim is not None:
            from hgtool.session import RecordOptions, Session

            path = Path(tmp) / "sim.mcap"
            result = Session(rig, RecordOptions(out=path, trials=sim, places=sim_places,
                                                seed=seed)).run()
            if result.fault:
                raise RunFault(result.fault)
            recordings = [path]
        trials, sources = load_trials(recordings or [])
        if len(trials) < folds:
            raise BadInput(f"--folds {folds}: only {len(trials)} trials to split")
        with ui.err.status("training") as status:
            comparison = compare(trials, sources, base, folds, sequences, places,
                                 on_fold=lambda name, f: status.update(f"{name}: run {f + 1}"))
    refs = references(trials)
    ui.print_learning_bench(comparison, len(trials), folds, refs)
    if as_json:
        out = {"trials": len(trials), "folds": folds, "paper_final_error_pct": PAPER_FINAL_ERROR_PCT,
               "variants": [r.to_json() for r in comparison.results],
               "references": [r.to_json() for r in refs], "new_places": len(comparison.new_places)}
        if comparison.baseline is not None:
            out["baseline"] = comparison.baseline.to_json()
            out["operator"] = comparison.operator.to_json()
        ui.print_json(out)


@bench.command("replay")
def bench_replay(
    seeds: Annotated[int, typer.Option(min=1, help="Recordings: seeds 1..N, one model each.")] = 3,
    replay_seeds: Annotated[int, typer.Option(
        min=1, help="Sets of new places per model: seeds 1..M.")] = 2,
    trials: Annotated[int, typer.Option(min=2, max=MAX_TRIALS, help="Trials per recording.")] = 100,
    places: Annotated[int, typer.Option(min=1, max=MAX_PLACES, help="Places per recording.")] = 20,
    new_places: Annotated[int, typer.Option(min=1, max=MAX_PLACES, help="New places per replay.")
                          ] = 20,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Record, train and replay on new places, N × M times: success rate and time to centre
    against the simulated operator's, and the held-out end error (about 50 s per seed)."""
    from hgtool.bench.replay import run_pipeline, summary
    from hgtool.rig import load_rig

    rig = load_rig(config)
    with ui.err.status("bench replay") as status:
        runs = run_pipeline(rig, range(1, seeds + 1), range(1, replay_seeds + 1), trials=trials,
                            places=places, new_places=new_places, on_step=status.update)
    summ = summary(runs)
    ui.print_replay_bench(runs, summ, new_places)
    if as_json:
        ui.print_json({"runs": [r.to_json() for r in runs], "summary": summ})


@bench.command("inference")
def bench_inference(
    model: Annotated[Path, typer.Argument(help="A model file from hgtool train.", show_default=False)],
    steps: Annotated[int, typer.Option(min=10, max=10_000_000, help="Steps to time.")] = 5000,
    as_json: JsonOpt = False,
) -> None:
    """Time one inference step of a trained model (all levels)."""
    from hgtool.bench.learning import step_time_ms
    from hgtool.learn.policy import load_policy

    policy = load_policy(model)
    times = step_time_ms(policy, steps)
    ui.err.print(f"{model}: {policy.arch}, H={policy.history}: one step p50 {times['p50']:.4f} ms, "
                 f"p99 {times['p99']:.4f} ms over {steps} steps")
    if as_json:
        ui.print_json({"model": str(model), "steps": steps, "step_ms": times})


def _click_error(name: str) -> type[Exception]:
    """click's exception class ``name`` (typer vendors click in newer releases)."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == name)


def main() -> None:
    """Entry point. Every error is one line on stderr with its exit code: 2 for bad usage
    or input (typer's usage errors too), 1 for a run-time failure, 130 for an interrupt
    that came before there was anything to end safely."""
    from hgtool import signals

    usage_error, click_exception = _click_error("UsageError"), _click_error("ClickException")
    try:
        with signals.installed():
            code = app(standalone_mode=False)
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
