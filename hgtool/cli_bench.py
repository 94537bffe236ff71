"""``hgtool bench``: the centring study, the loop, the arm drivers, learning, replay."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from hgtool import ui
from hgtool.bench import tables
from hgtool.cli import bench, err, task_rig
from hgtool.cli_options import (
    MAX_PLACES,
    MAX_SEED,
    MAX_TRIALS,
    ConfigOpt,
    EpochsOpt,
    GuidanceLawsOpt,
    HiddenOpt,
    HistoryOpt,
    JsonOpt,
    RolloutEpochsOpt,
)
from hgtool.errors import BadInput, RunFault
from hgtool.log import files

HardSceneOpt = Annotated[Path | None, typer.Option(
    "--hard-scene", help="A second rig file, the same rig in a scene that is not easy "
    "(e.g. hgtool/rigs/hard-scene.toml): run the same again there and report both.",
    dir_okay=False)]


@bench.command("centering")
def bench_centering(
    operator: Annotated[str, typer.Option(
        help="sim (the simulated person), human (a person on the rig file's devices) or browser "
        "(a person at the live view's page, on the simulated rig).")] = "sim",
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
        "one gain pair, the literal coefficient rule), with each --guidance-law, and with the "
        "person's channels cut, side by side (variants.md).")] = False,
    guidance_law: GuidanceLawsOpt = None,
    config: ConfigOpt = None,
    hard_scene: HardSceneOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The paper's centring-time study (Table I, Figures 7 and 8): with and without guidance.

    Writes to the folder: table1.md, trials.csv, summary.json, figure7.png, figure8.png, and
    every trial's recording (guided-N.mcap, unguided-N.mcap for simulated person N); with
    --hard-scene, the same again in its hard-scene/ subfolder.
    """

    from hgtool.bench.centering import run_study
    from hgtool.bench.stats import PAPER
    from hgtool.bench.variants import run_variants, variants_markdown
    from hgtool.guidance.law import LawFile
    from hgtool.rig import load_rig

    if variants and operator != "sim":
        raise BadInput("--variants: the variants are run with simulated people (--operator sim)")
    laws = [LawFile.parse(spec) for spec in guidance_law or ()]
    if len(laws) > 1 and not variants:
        raise BadInput("--guidance-law: the study's guided condition takes one law; with "
                       "--variants, each is a row beside the divided force's variants")
    law = laws[0] if laws and not variants else None  # with --variants: rows, not the study
    rig = load_rig(config)
    hard_rig = load_rig(hard_scene) if hard_scene is not None else None  # before the work
    rows = []
    with ui.status_line() as status:
        study = run_study(rig, out, operator=operator, trials=trials, places=places,
                          seed=seed, people=people, status=status, say=ui.say,
                          guidance_law=law)
        unguided = {**study.table["unguided"], "overshoot_ms": study.overshoot["unguided"]["mean_ms"]}
        if variants:
            rows = run_variants(rig, unguided["mean_ms"], people=study.people,
                                seed=seed, trials=trials, places=places,
                                command=shlex.join(["hgtool", *sys.argv[1:]]), status=status,
                                laws=laws)
            files.write_new(out / "variants.md",
                            variants_markdown(rows, unguided, PAPER))
        hard = None
        if hard_rig is not None:  # the same people, seeds and places in the hard scene
            hard = run_study(hard_rig, out / "hard-scene", operator=operator,
                             trials=trials, places=places, seed=seed, people=people,
                             status=status, say=ui.say, guidance_law=law)
    tables.print_table_one(study)
    if rows:
        tables.print_variants(rows, unguided)
    if hard is not None:
        ui.err.print(f"the same study in the hard scene ({hard_scene}):")
        tables.print_table_one(hard)
    if as_json:
        result = study.to_json()
        if rows:
            result["variants"] = [r.to_json() for r in rows]
        if hard is not None:
            result["hard_scene"] = {"config": str(hard_scene), **hard.to_json()}
        ui.print_json(result)


@bench.command("calibrate")
def bench_calibrate(
    seeds: Annotated[int, typer.Option(min=1, max=256, help="Simulated people to average over.")] = 16,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Fit the simulated person to the paper's unguided row, then predict the guided row.

    Fitted: the wait with no idea which way to push, and what a trial teaches the next."""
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
    found = (f"decision_s = {fit.operator.decision_s}, practice_rate = "
             f"{fit.operator.practice_rate} (over {seeds} simulated people)")
    if fit.fitted:
        err.print(f"fitted: {found}")
    else:
        err.print(f"[bold]no fit:[/] no decision time and practice rate on this rig bring the "
                  f"unguided row within 5 % of the paper's; the nearest, {fit.off_pct:.0f} % "
                  f"off, is {found}. This rig's arm, or the person on it, is too slow or too "
                  "quick for the paper's times: see docs/operator-model.md")
    err.print(f"unguided {fit.unguided.first:.0f} / {fit.unguided.last:.0f} ms "
              f"(paper {TARGET[0]:.0f} / {TARGET[1]:.0f}); guided, predicted: "
              f"{guided.first:.0f} / {guided.last:.0f} ms (paper "
              f"{PAPER['guided']['first10_ms']:.0f} / {PAPER['guided']['last10_ms']:.0f})")
    if as_json:
        ui.print_json({"fitted": fit.fitted, "decision_s": fit.operator.decision_s,
                       "practice_rate": fit.operator.practice_rate, "seeds": seeds,
                       "unguided_ms": [fit.unguided.first, fit.unguided.last],
                       "guided_predicted_ms": [guided.first, guided.last],
                       "steps": [{"decision_s": d, "practice_rate": r,
                                  "unguided_ms": [rows.first, rows.last]}
                                 for d, r, rows in fit.steps],
                       "paper": PAPER})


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
    history: HistoryOpt = 3,
    hidden: HiddenOpt = 32,
    epochs: EpochsOpt = 300,
    rollout_epochs: RolloutEpochsOpt = 150,
    seed: Annotated[int, typer.Option(
        min=0, max=MAX_SEED, help="Seed of --sim, the folds, the weights and new places.")] = 0,
    config: ConfigOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Compare the learning variants by k-fold cross-validation, beside a visual servo.

    Or (--guidance-effect) what guided demonstrations teach against unguided ones."""
    import tempfile

    from hgtool.bench.learning import PAPER_FINAL_ERROR_PCT, compare, references
    from hgtool.bench.learning import guidance_effect as effect
    from hgtool.learn.config import TrainConfig
    from hgtool.learn.dataset import load_trials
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
        tables.print_guidance_effect(rows, baseline)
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
    tables.print_learning_bench(comparison, len(trials), folds, refs)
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
    hard_scene: HardSceneOpt = None,
    task: Annotated[str, typer.Option(
        "--task", help="center (the paper's), or grasp: grasp recordings, and picks at the new "
        "places (20 s each; an arm that can pick: without --config, the simulated SO-101; "
        "2–3 min per seed).")] = "center",
    as_json: JsonOpt = False,
) -> None:
    """Record, train and replay on new places, N × M times (about 30 s per seed).

    Success and time to centre against the simulated person's; the held-out end error."""
    if task not in ("center", "grasp"):
        raise BadInput(f"--task: expected center or grasp, got {task!r}")
    from hgtool.bench.replay import run_pipeline, summary
    from hgtool.rig import load_rig

    scenes = {"plain": task_rig(config, task)}
    if hard_scene is not None:
        scenes["hard"] = load_rig(hard_scene, task)
    result: dict[str, Any] = {}
    for name, rig in scenes.items():
        with ui.err.status(f"bench replay ({name} scene)") as status:
            runs = run_pipeline(rig, range(1, seeds + 1), range(1, replay_seeds + 1),
                                trials=trials, places=places, new_places=new_places,
                                task=task, on_step=status.update)
        summ = summary(runs)
        if hard_scene is not None:
            ui.err.print(f"{name} scene ({config if name == 'plain' else hard_scene}):")
        tables.print_replay_bench(runs, summ, new_places)
        out = {"runs": [r.to_json() for r in runs], "summary": summ}
        if name == "plain":
            result.update(out)
        else:
            result["hard_scene"] = {"config": str(hard_scene), **out}
    if as_json:
        ui.print_json(result)
