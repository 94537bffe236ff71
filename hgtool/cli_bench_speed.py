"""``hgtool bench``'s measurements of speed: the record loop, the arm drivers, a model's
inference step, reading and recovering, and the recording writer."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hgtool import ui
from hgtool.bench import tables
from hgtool.cli import bench, err
from hgtool.cli_options import ConfigOpt, JsonOpt
from hgtool.errors import BadInput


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
    """The record loop's cost per stage (p50, p99, max), as fast as it runs and paced.

    Also ticks over the frame budget, the sustainable rate, CPU use, rig time / wall time."""
    from hgtool.bench.loop import bench_loop
    from hgtool.rig import load_rig

    try:
        w, h = (int(v) for v in resolution.lower().split("x"))
    except ValueError:
        raise BadInput(f"--resolution: expected WxH such as 320x240, got {resolution!r}") from None
    with err.status(f"running the loop twice for {seconds:.0f} s"):
        result = bench_loop(load_rig(config), (w, h), seconds, tuple(viewers or ()),
                            tuple(foxglove_clients or ()), attack)
    tables.print_loop_bench(result)
    if as_json:
        ui.print_json(result)


@bench.command("arm")
def bench_arm_cmd(
    protocol: Annotated[str, typer.Option(
        help="p2os, ssc32 or feetech (without --config, feetech runs on the shipped so101 "
             "rig).")] = "p2os",
    count: Annotated[int, typer.Option(min=10, help="Round trips and ticks to time.")] = 500,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """An arm driver's round trip over a simulated controller's pty, and its cost a tick."""
    from hgtool.bench.arm import bench_arm
    from hgtool.rig import load_rig

    if protocol not in ("p2os", "ssc32", "feetech"):
        raise BadInput(f"--protocol: expected p2os, ssc32 or feetech, got {protocol!r}")
    # a Feetech chain's joints are steps about a centre: the SO-101's rig file says which
    rig = load_rig(config if config is not None or protocol != "feetech" else "so101")
    with err.status("measuring") as status:
        result = bench_arm(protocol, count, rig, progress=status.update)
    tables.print_arm_bench(result)
    if as_json:
        ui.print_json(result)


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


@bench.command("read")
def bench_read_cmd(
    recording: Annotated[Path, typer.Argument(help="An MCAP recording.", show_default=False)],
    repeats: Annotated[int, typer.Option(min=1, max=100, help="Alternated rounds.")] = 5,
    as_json: JsonOpt = False,
) -> None:
    """inspect and recover (the file cut at 60 %) against mcap's NonSeekingReader, alternated."""
    from hgtool.bench.read import bench_read
    from hgtool.log.reader import check_mcap

    check_mcap(recording)
    with err.status(f"reading {recording} {repeats} times each way"):
        result = bench_read(recording, repeats)
    for name, s in result["median_s"].items():
        err.print(f"{name:22} {s:8.3f} s")
    err.print(f"inspect / plain read {result['inspect_over_read']:.2f}×; recover / plain read of "
              f"the cut file {result['recover_over_read']:.2f}×")
    if as_json:
        ui.print_json(result)


@bench.command("writer")
def bench_writer_cmd(
    recording: Annotated[Path | None, typer.Argument(
        help="An MCAP recording whose first ticks are written again (default: one made now "
             "on the simulated rig).", show_default=False)] = None,
    ticks: Annotated[int, typer.Option(min=1, max=1_000_000, help="Frames' worth of messages.")] = 3000,
    repeats: Annotated[int, typer.Option(
        min=1, max=100, help="Alternated rounds (each round is 0.1-0.2 CPU-s a writer; the "
                             "median of 11 moves about 5 % from run to run).")] = 11,
    as_json: JsonOpt = False,
) -> None:
    """The recording writer's CPU against foxglove-sdk's MCAP writer's, for the same ticks."""
    import tempfile

    from hgtool.bench.writer import bench_writer
    from hgtool.log.reader import check_mcap

    with tempfile.TemporaryDirectory() as tmp:
        if recording is None:
            from hgtool.rig import Rig
            from hgtool.session import RecordOptions, Session

            recording = Path(tmp) / "sim.mcap"
            with err.status(f"recording {ticks} ticks on the simulated rig"):
                Session(Rig(), RecordOptions(out=recording, trials=max(2, ticks // 60), seed=0,
                                             command="bench writer", view=False,
                                             say=lambda s: None)).run()
        check_mcap(recording)
        with err.status(f"writing {ticks} ticks {repeats} times each way"):
            result = bench_writer(recording, ticks, repeats)
    for name, s in result["cpu_s"].items():
        err.print(f"{name:14} {s:7.3f} CPU-s  ({result['file_bytes'][name] / 1e6:.1f} MB)")
    err.print(f"{result['ticks']} ticks, {result['messages']} messages: McapLog / foxglove-sdk "
              f"{result['mcaplog_over_foxglove']:.2f}× the CPU")
    if as_json:
        ui.print_json(result)
