"""The learning commands: ``hgtool train`` and ``hgtool replay``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import typer

from hgtool import ui
from hgtool.cli import app, err, task_rig
from hgtool.cli_options import (
    MAX_PLACES,
    MAX_SEED,
    MAX_STEPS,
    ConfigOpt,
    EpochsOpt,
    FoxgloveHostOpt,
    FoxgloveOpt,
    FoxglovePortOpt,
    HiddenOpt,
    HistoryOpt,
    JsonOpt,
    RolloutEpochsOpt,
    ViewHostOpt,
    ViewOpt,
    ViewPortOpt,
)
from hgtool.errors import BadInput, RunFault
from hgtool.log import files


@app.command()
def train(
    recordings: Annotated[list[Path], typer.Argument(
        help="MCAP recordings, or folders of them.", show_default=False)],
    out: Annotated[Path, typer.Option("--out", "-o", help="Model file to write (safetensors).",
                                      dir_okay=False)],
    arch: Annotated[str, typer.Option(help="hierarchical (the paper's) or flat.")] = "hierarchical",
    history: HistoryOpt = 3,
    hidden: HiddenOpt = 32,
    epochs: EpochsOpt = 300,
    rollout_epochs: RolloutEpochsOpt = 150,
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
    dagger_rounds: Annotated[int | None, typer.Option(
        "--dagger-rounds", min=0, max=20, help="With the simulated person as teacher: rounds "
        "of the model driving the simulated rig at the training places and the person "
        "labelling where it went (default: 3 for grasp recordings, none for centring).")
    ] = None,
    max_samples: Annotated[str, typer.Option(
        "--max-samples", help="The most steps each net is fitted on, a seeded random choice "
        "of them beyond that: a number (0: all), or auto (16384 for centring, all for a "
        "pick). Keeps training time flat as trials grow; a net of a few hundred weights "
        "learns no more from more.")] = "auto",
    workers: Annotated[str, typer.Option(
        "--workers", help="Processes beside this one for the fits that do not wait for one "
        "another and the held-out trials' dry runs: a number (0: none), or auto (one per "
        "core, at most 2, for recordings of 16 MB or more). The model is the same either "
        "way.")] = "auto",
    as_json: JsonOpt = False,
) -> None:
    """Learn the commanded joint-angle sequence with the paper's hierarchical network.

    From grasp recordings (record --task grasp) the model drives the gripper too: the
    hierarchy's sixth level decides whether the jaws close, and every level also sees the
    object's size and angle and the arm's pose (replay it with --task grasp).
    """
    from hgtool.learn.config import TrainConfig
    from hgtool.learn.workers import Workers, worker_count

    if arch not in ("hierarchical", "flat"):
        raise BadInput(f"--arch: expected hierarchical or flat, got {arch!r}")
    if teacher not in ("auto", "person", "commands"):
        raise BadInput(f"--teacher: expected auto, person or commands, got {teacher!r}")
    cfg = TrainConfig(arch=arch, history=history, hidden=hidden, epochs=epochs,  # type: ignore[arg-type]
                      rollout_epochs=rollout_epochs, val_fraction=val_fraction, seed=seed,
                      teacher_forcing=teacher_forcing, include_failed=include_failed,
                      settle_steps=settle_steps, teacher=teacher, cut_idle=cut_idle,  # type: ignore[arg-type]
                      hold=hold, dagger_rounds=dagger_rounds, max_samples=samples_count(max_samples),
                      workers=count_or_auto(workers, "--workers", 8))
    # the workers first, before this process's own imports: theirs (torch) take longest
    with Workers(worker_count(cfg.workers, recordings)) as pool:
        from hgtool.learn.train import train_model
        from hgtool.sim.teacher import simulated_person

        with ui.level_progress() as progress:
            report = train_model(recordings, cfg, out, progress, ask=simulated_person,
                                 workers=pool)
    ui.print_train_report(report)
    if as_json:
        ui.print_json(report.to_json())


def count_or_auto(value: str, option: str, most: int | None = None) -> int | Literal["auto"]:
    """An option that takes auto or a count (0 to ``most``)."""
    if value == "auto":
        return "auto"
    if not value.isdigit() or (most is not None and int(value) > most):
        upto = f"from 0 to {most}" if most is not None else "of 0 or more"
        raise BadInput(f"{option}: expected auto or a count {upto}, got {value!r}")
    return int(value)


def samples_count(value: str) -> int | Literal["auto"] | None:
    """``--max-samples``: auto, a count, or 0 for all of them."""
    got = count_or_auto(value, "--max-samples")
    return None if got == 0 else got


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


def _grasp_replay(policy, rig, out: Path, other_mode: bool, places: int | None,
                  steps: int | None, seed: int, controller: str, as_json: bool) -> None:
    """replay --dry-run --task grasp: picks at new places."""
    from hgtool.replay import CONTROLLERS
    from hgtool.replay_grasp import grasp_dry_run

    if other_mode:
        raise BadInput("--task grasp: replays at new places (--places K); --recording, --place "
                       "and --open-loop are for the centring task")
    if controller not in CONTROLLERS:
        raise BadInput(f"--controller: expected one of {', '.join(CONTROLLERS)}, got {controller!r}")
    result = grasp_dry_run(policy, rig, out, places=places or 20, steps=steps, seed=seed,
                           controller=controller)
    ui.print_grasp_replay(result)
    if as_json:
        ui.print_json(result.to_json())


@app.command()
def replay(
    model: Annotated[Path | None, typer.Argument(
        help="A model file from hgtool train (not needed with --controller visual-servo).",
        show_default=False)] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="On the simulated rig: no device is touched.")
                       ] = False,
    recording: Annotated[Path | None, typer.Option(
        "--recording", help="Replay this recording's trial(s) from their start state and "
        "compare (with --trial N or --held-out).")] = None,
    trial: Annotated[int | None, typer.Option(
        "--trial", min=1, help="The trial's number, from 1, as inspect lists them.")] = None,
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
        "--out", "-o",
        help="MCAP file of the replay. Default: replay-<date>-<time>.mcap (-2, -3 ... if taken)",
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
        "--arm-protocol", help="Live: p2os, ssc32 or feetech (default: the rig file's).")] = None,
    view: ViewOpt = None,
    view_port: ViewPortOpt = 8090,
    view_host: ViewHostOpt = "127.0.0.1",
    foxglove: FoxgloveOpt = False,
    foxglove_port: FoxglovePortOpt = 8765,
    foxglove_host: FoxgloveHostOpt = "127.0.0.1",
    task: Annotated[str, typer.Option(
        "--task", help="center (the paper's), or grasp: a model that picks (trained on grasp "
        "recordings) does the whole task at --places K new places, 20 s each, beside the "
        "simulated person and the hand-written grasp servo (dry run; without --config, on the "
        "simulated SO-101).")
    ] = "center",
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
    from hgtool.replay import check_trained_rig
    from hgtool.replay import dry_run as run_dry
    from hgtool.replay_live import live

    if task not in ("center", "grasp"):
        raise BadInput(f"--task: expected center or grasp, got {task!r}")
    rig = task_rig(config, task)
    if model is None and controller != "visual-servo":
        raise BadInput("replay: give a model file (hgtool train makes one), or --controller "
                       "visual-servo --dry-run to run the hand-written baseline alone")
    policy = load_policy(model) if model is not None else None
    if policy is not None and model is not None:
        check_trained_rig(policy, rig, model)
    if out is None:
        out = files.timestamped("replay")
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
    if task == "grasp" and dry_run:
        _grasp_replay(policy, rig, out, recording is not None or place is not None
                      or open_loop, places, steps, seed, controller, as_json)
        return
    if task == "grasp" and (policy is None or policy.task != "grasp"):
        raise BadInput(f"--task grasp: {model} does not pick (it was not trained on grasp "
                       "recordings)")
    if task == "grasp" and steps is None:  # live: the same time as a dry run's, or till lifted
        from hgtool.replay_grasp import GRASP_SECONDS

        steps = round(GRASP_SECONDS * rig.camera.fps)
    if dry_run:
        if foxglove or view:
            raise BadInput(f"{'--foxglove' if foxglove else '--view'} watches a live replay; a "
                           "dry run is recorded to --out: open that in Foxglove")
        result = run_dry(policy, rig, out, recording=recording,
                         trial=None if trial is None else trial - 1, held_out=held_out,
                         place=_xy(place, "--place"), places=places, steps=steps, seed=seed,
                         open_loop=open_loop, controller=controller)
    else:
        def confirm(plan: str) -> bool:
            err.print(plan, markup=False, highlight=False)
            return yes or typer.confirm("Move the arm?", default=False)

        assert policy is not None  # a live replay runs the model (checked above)
        result = live(policy, rig, out, model=str(model), speed=speed, confirm=confirm,
                      say=ui.say,
                      steps=steps, sim=sim, camera=camera, joystick=joystick, arm_port=arm_port,
                      arm_protocol=arm_protocol, place=_xy(place, "--place"), seed=seed,
                      view=view, view_port=view_port, view_host=view_host,
                      foxglove=(foxglove_host, foxglove_port) if foxglove else None, task=task)
        if result.out is None:
            err.print("declined: nothing moved")
    if plot is not None and result.trials:
        figure_replay(result.trials, plot, force)
    ui.print_replay(result)
    if as_json:
        ui.print_json(result.to_json())
    if result.fault:
        raise RunFault(f"{result.fault}; the replay {result.out} was closed and is readable")
