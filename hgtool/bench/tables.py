"""The benchmarks' tables (``hgtool bench ...``), on stderr like every command's."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from rich import box
from rich.table import Table

from hgtool.ui import _f, err

if TYPE_CHECKING:  # only for the annotations
    from hgtool.bench.centering import StudyResult
    from hgtool.bench.learning import Comparison, EffectRow, Reference
    from hgtool.bench.replay import PipelineRun
    from hgtool.bench.variants import VariantRow


def _judged(mode: str) -> str:
    """How an end error was judged, as a table marks it: closed loop " c", open loop " o"."""
    return {"closed loop": " c", "open loop": " o"}.get(mode, "")


def _held(o: Any) -> tuple[str, str]:
    """An Outcomes as (held %, median time to centre ms), for a table."""
    if o is None:
        return ("", "")
    j = o.to_json()
    return (f"{100 * j['success_rate']:.0f}", _f(j["time_to_center_ms"]["median"], 0))


def print_learning_bench(comparison: Comparison, trials: int, folds: int,
                         refs: Sequence[Reference] = ()) -> None:
    from hgtool.bench.learning import ONE_SEQUENCE

    results = comparison.results
    paper_test = [r for r in results if r.name == ONE_SEQUENCE]
    captions = ["end error: closed loop (c: the model driving from each held-out trial's "
                "start) or open loop (o: its rollout fed the recorded object positions)"]
    if comparison.new_places:
        captions.append(f"held, ms: each variant's first model at {len(comparison.new_places)} "
                        "new places, 5 s each, judged by truth (held over the last 0.5 s; "
                        "median time to centre), beside the visual servo and the simulated "
                        "person at the same places")
    if paper_test:
        captions.append(f"{ONE_SEQUENCE}: the hierarchy, each of {len(paper_test[0].final_pct)} "
                        "trials learned alone from its commands and replayed on itself, as the "
                        "paper measured its 4.4 %")
    if refs:
        captions.append("below the paper: no model, the same figure over every trial for the "
                        "person's repeats from the same start, their mean end, and the person's "
                        "end rounded to the arm's servo step")
    table = Table(title=f"{folds}-fold comparison over {trials} trials: final end-effector "
                  "error (% of the path travelled; mm)", title_justify="left",
                  caption=". ".join(captions), caption_justify="left", box=box.SIMPLE_HEAD)
    table.add_column("variant", max_width=26)
    # short headers: the table fits 80 columns
    for col in ("median\n%", "p90\n%", "median\nmm", "held\n%", "ms", "train\ns"):
        table.add_column(col, justify="right")

    def errors(j: dict[str, Any]) -> list[str]:
        return [_f(j["final_error_pct"]["median"]), _f(j["final_error_pct"]["p90"]),
                _f(j["final_error_mm"]["median"])]

    for r in results:
        j = r.to_json()
        table.add_row(r.name + _judged(j["final_error_mode"]), *errors(j), *_held(r.places),
                      _f(j["train_seconds"], 1))
    if comparison.baseline is not None:
        table.add_row("the visual servo (no learning)", "", "", "", *_held(comparison.baseline), "",
                      style="bold")
        table.add_row("the simulated person", "", "", "", *_held(comparison.operator), "",
                      style="dim")
    table.add_row("the paper", "4.40", "", "", "", "", "", style="dim")
    for ref in refs:  # what the person and the arm allow, to read the rows above against
        table.add_row(ref.name, *errors(ref.to_json()), "", "", "", style="dim")
    err.print(table)


def print_guidance_effect(rows: Sequence[EffectRow], baseline: Any) -> None:
    table = Table(title="what guided and unguided demonstrations teach (the same people and "
                  "places, the idle start cut in both)", title_justify="left",
                  box=box.SIMPLE_HEAD, caption="held / reached: at new places, 5 s each, by "
                  "truth; ms: median time to centre; end error: median over the held-out "
                  "trials, closed loop (c) or open loop (o), as each model is judged",
                  caption_justify="left")
    # short headers: the table fits 80 columns
    for col in ("demos", "taught by", "held\n%", "reached\n%", "ms", "end error\n%", "train\ns"):
        table.add_column(col, justify="left" if col in ("demos", "taught by") else "right")
    for r in rows:
        j = r.to_json()
        table.add_row(r.guidance, r.teacher, f"{100 * j['success_rate']:.0f}",
                      f"{100 * j['reached_rate']:.0f}", _f(j["time_to_center_ms"]["median"], 0),
                      _f(r.final_pct) + _judged(r.final_mode), _f(r.train_seconds, 1))
    b = baseline.to_json()
    table.add_row("—", "the visual servo", f"{100 * b['success_rate']:.0f}",
                  f"{100 * b['reached_rate']:.0f}", _f(b["time_to_center_ms"]["median"], 0), "",
                  "", style="bold")
    err.print(table)


def print_replay_bench(runs: Sequence[PipelineRun], summary: dict[str, Any], new_places: int) -> None:
    pick = bool(runs) and runs[0].task == "grasp"
    caption = ("rec/rep seed: of the recording / of the new places; lifted: gripped, raised "
               "5 cm and held 1 s within 20 s (by the simulation's truth), for the model, the "
               "simulated person and the grasp servo (servo); model/human/servo s: median "
               "time to lift; train, reps: train's end error (% of path, open loop) and the "
               "person's own repeats") if pick else (
               "rec/rep seed: of the recording / of the new places; held: in the "
               "centre area over the last 0.5 s (by the simulation's truth), for the model, "
               "the simulated person and the visual servo (servo); model/human/servo ms: "
               "median time to centre; held out, train, reps: end error (% of path) of the "
               "held-out trials' dry runs, of train's open-loop figure, and of the person's "
               "own repeats")
    title = f"learned picks at {new_places} new places each (dry runs, 20 s each)" if pick \
        else f"learned models on {new_places} new places each (dry runs, 5 s each)"
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, caption=caption,
                  caption_justify="left", pad_edge=False, collapse_padding=True)
    # short headers: the table fits 80 columns; the caption says what they are. A pick's
    # times in s (they run to 20 s), and it has no held-out dry run
    unit, scale, digits = ("s", 1e-3, 1) if pick else ("ms", 1.0, 0)
    cols = ["rec\nseed", "rep\nseed", "lift\n%" if pick else "held\n%", "human\n%",
            "servo\n%", f"model\n{unit}", f"human\n{unit}", f"servo\n{unit}", "ratio",
            *([] if pick else ["held\nout %"]), "train\n%", "reps\n%", "train\ns"]
    for col in cols:
        table.add_column(col, justify="right")

    def t(ms: float | None) -> str:
        return _f(None if ms is None else ms * scale, digits)

    for r in runs:
        table.add_row(str(r.record_seed), str(r.replay_seed), f"{100 * r.success_rate:.0f}",
                      f"{100 * r.operator_success_rate:.0f}", f"{100 * r.baseline_success_rate:.0f}",
                      t(r.model_ms), t(r.operator_ms), t(r.baseline_ms), _f(r.time_ratio, 2),
                      *([] if pick else [_f(r.held_out_final_pct)]), _f(r.train_final_pct),
                      _f(r.repeat_final_pct), _f(r.train_seconds, 0))
    err.print(table)
    err.print(f"median {'lifted' if pick else 'held'} "
              f"{100 * (summary['success_rate_median'] or 0):.0f}% (worst "
              f"{100 * (summary['success_rate_min'] or 0):.0f}%; the "
              f"{'grasp' if pick else 'visual'} servo "
              f"{100 * (summary['baseline_success_rate_median'] or 0):.0f}%, the person "
              f"{100 * (summary['operator_success_rate_median'] or 0):.0f}%), median time ratio "
              f"{_f(summary['time_ratio_median'], 2)} of the simulated person's", markup=False)


def print_arm_bench(r: dict[str, Any]) -> None:
    t = Table(title=f"{r['protocol']} over a pty, {r['count']} samples (ms)", title_justify="left")
    for col in ("", "p50", "p99", "max"):
        t.add_column(col, justify="right")
    rt = r["round_trip_ms"]
    t.add_row("command round trip", _f(rt["p50"], 3), _f(rt["p99"], 3), _f(rt["max"], 3))
    for name, key in (("arm stage, real driver", "driver"), ("arm stage, in-process sim", "in_process")):
        v = r["arm_stage_ms"][key]
        t.add_row(name, _f(v["p50"], 3), _f(v["p99"], 3), _f(v["max"], 3))
    t.add_row("added per tick", _f(r["added_ms"]["p50"], 3), _f(r["added_ms"]["p99"], 3), "",
              style="bold")
    err.print(t)


def print_table_one(study: StudyResult) -> None:
    from hgtool.bench.centering import overshoot_line
    from hgtool.bench.stats import PAPER, PAPER_FASTER_PCT

    t = study.table
    table = Table(title="Average time to centre (Table I): this run vs the paper",
                  title_justify="left")
    table.add_column("trials", justify="right", no_wrap=True)  # the row's label on one line
    for col in ("guided", "unguided", "faster", "paper guided", "paper unguided", "paper faster"):
        table.add_column(col, justify="right")
    for label, k, f in (("first half", "first10_ms", "first10"), ("second half", "last10_ms", "last10"),
                        ("all", "mean_ms", "total")):
        table.add_row(label, _f(t["guided"][k], 0), _f(t["unguided"][k], 0),
                      f"{_f(t['faster_pct'][f], 0)}%", f"{PAPER['guided'][k]:.0f}",
                      f"{PAPER['unguided'][k]:.0f}", f"{PAPER_FASTER_PCT[f]:.0f}%")
    err.print(table)
    err.print(overshoot_line(study), highlight=False)
    test = study.test
    timeouts = ", ".join(f"{k} {v}" for k, v in study.timeouts.items()) or "none"
    err.print(f"{test.name}: t = {test.statistic:.2f}, p = {test.p_value:.3g}; timeouts: "
              f"{timeouts}; outputs in {study.out}/")


def print_variants(rows: Sequence[VariantRow], unguided: dict[str, float]) -> None:
    """The variants beside ``unguided`` (its table row and its ``overshoot_ms`` mean)."""
    table = Table(title="guidance designs, side by side (the same simulated people)",
                  title_justify="left", box=box.SIMPLE_HEAD, collapse_padding=True,
                  pad_edge=False,
                  caption="faster: of the whole mean, against the unguided people; overshoot: "
                  "of each time, the part after the object first reached '□' (mean, ms); below "
                  "the line, the simulated person with one of the force's ways in cut",
                  caption_justify="left")
    # room for a law's FILE:NAME beside six numbers at 80 columns (padding collapsed); a
    # longer one folds rather than end in "…"
    table.add_column("variant", overflow="fold", min_width=37)
    for col in ("first\nhalf", "last\nhalf", "all", "faster", "over-\nshoot", "time-\nouts"):
        table.add_column(col, justify="right")
    table.add_row("no force (unguided)", _f(unguided["first10_ms"], 0),
                  _f(unguided["last10_ms"], 0), _f(unguided["mean_ms"], 0), "",
                  _f(unguided["overshoot_ms"], 0), "")
    for r, after in zip(rows, [*rows[1:], None], strict=True):
        table.add_row(r.name, _f(r.first_ms, 0), _f(r.last_ms, 0), _f(r.mean_ms, 0),
                      f"{_f(r.faster_pct, 0)}%", _f(r.overshoot_ms, 0), str(r.timeouts),
                      end_section=after is not None and after.person and not r.person)
    err.print(table)


def print_loop_bench(r: dict[str, Any]) -> None:
    fast, paced = r["fast"], r["paced"]
    t = Table(title=f"record loop at {r['resolution']}, ms (frame budget {r['budget_ms']:.1f} ms)",
              title_justify="left")
    t.add_column("stage")
    for mode in ("fast", "paced"):
        for q in ("p50", "p99", "max"):
            t.add_column(f"{mode} {q}", justify="right")
    for stage in fast["stages_ms"]:
        row = [stage]
        for run in (fast, paced):
            v = run["stages_ms"][stage]
            row += [_f(v["p50"], 3), _f(v["p99"], 3), _f(v["max"], 3)]
        t.add_row(*row)
    row = ["tick work"]
    for run in (fast, paced):
        v = run["work_ms"]
        row += [_f(v["p50"], 3), _f(v["p99"], 3), _f(v["max"], 3)]
    t.add_row(*row, style="bold")
    err.print(t)
    for run in r.get("viewed", []):
        v, work = run["stages_ms"]["view (hand-over)"], run["work_ms"]
        err.print(f"{run['mode']}: tick work p50 {work['p50']:.3f} ms, p99 {work['p99']:.3f} ms "
                  f"(the view's hand-over: p50 {v['p50']:.4f}, p99 {v['p99']:.4f} ms)")
    for run in r.get("streamed", []):
        v, work = run["stages_ms"]["Foxglove stream (writer)"], run["work_ms"]
        err.print(f"{run['mode']}: tick work p50 {work['p50']:.3f} ms, p99 {work['p99']:.3f} ms "
                  f"(streaming a tick's messages, on the writer thread: p50 {v['p50']:.3f}, "
                  f"p99 {v['p99']:.3f} ms)")
    for run in (fast, paced, *r.get("viewed", []), *r.get("streamed", [])):
        err.print(f"{run['mode']}: {run['ticks']} ticks in {run['wall_s']:.1f} s "
                  f"({run['rate_hz']:.0f} per s), {run['ticks_over_budget']} over the budget, "
                  f"CPU {run['cpu_pct']:.0f}% of one core, dropped frames {run['dropped_frames']}")
    err.print(f"sustainable rate (loop and writer together): {r['sustainable_hz']:.0f} frames/s; "
              f"the simulation runs {r['fast']['sim_speed']:.1f}× real time")
