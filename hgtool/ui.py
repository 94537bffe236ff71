"""What the commands show a person: rich tables, progress and live status on stderr."""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.live import Live
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:  # only for the annotations: the commands import what they run
    from hgtool.learn.report import Report
    from hgtool.log.inspection import Inspection
    from hgtool.replay import ReplayResult
    from hgtool.replay_grasp import GraspReplay
    from hgtool.session import RecordResult
    from hgtool.trial_runner import Status

err = Console(stderr=True)


def finite(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None, so that it is valid JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def print_json(value: Any) -> None:
    """One JSON object on stdout (``--json``): null where a figure is not a number."""
    print(json.dumps(finite(value), allow_nan=False), flush=True)


def say(text: str) -> None:
    """A line for the person at the rig (prompts, where the live view is)."""
    err.print(f"[bold]{text}[/bold]", highlight=False)


class status_line:
    """The rich live status line on stderr (only on a terminal)."""

    def __enter__(self) -> Any:
        self.live = Live(Text(""), console=err, auto_refresh=False, transient=True) \
            if err.is_terminal else None
        if self.live is not None:
            self.live.__enter__()
        return self.update if self.live is not None else None

    def update(self, s: Status | str) -> None:
        if isinstance(s, str):  # a line of progress
            assert self.live is not None
            self.live.update(Text(s), refresh=True)
            return
        text = Text.assemble(
            (f"trial {s.trial}/{s.trials}", "bold"), f"  place {s.place}  ",
            ("guided" if s.guided else "unguided", "green" if s.guided else "yellow"),
            f"  {s.phase}  {s.elapsed_s:7.1f} s  {s.fps:5.0f} fps  dropped {s.dropped_frames}")
        assert self.live is not None
        self.live.update(text, refresh=True)

    def __exit__(self, *exc: Any) -> None:
        if self.live is not None:
            self.live.__exit__(*exc)


def print_record_summary(result: RecordResult) -> None:
    table = Table(title=f"{result.out}", title_justify="left")
    grasp = any(t.lifted is not None for t in result.trials)
    for col in ("trial", "place", "guidance", "centred", "time to centre (ms)",
                *(("lifted", "time to lift (ms)") if grasp else ())):
        table.add_column(col, justify="right")
    ms = lambda v: "—" if math.isnan(v) else f"{v:.0f}"  # noqa: E731
    for t in result.trials:
        lift = (("yes" if t.lifted else t.outcome), ms(t.time_to_lift_ms)) if grasp else ()
        table.add_row(str(t.index + 1), str(t.place + 1), "on" if t.guidance else "off",
                      "yes" if t.centered else t.outcome, ms(t.time_ms), *lift)
    for guided in (True, False):
        times = [t.time_ms for t in result.trials if t.guidance == guided and t.centered]
        runs = [t for t in result.trials if t.guidance == guided]
        lifts = [t.time_to_lift_ms for t in runs if t.lifted]
        if runs:
            mean = f"{sum(times) / len(times):.0f}" if times else "—"
            extra = (f"{len(lifts)}/{len(runs)}", f"{sum(lifts) / len(lifts):.0f}" if lifts
                     else "—") if grasp else ()
            table.add_row("mean", "", "on" if guided else "off",
                          f"{len(times)}/{len(runs)}", mean, *extra, style="bold")
    err.print(table)
    # a session that ended before its first tick has no work to take a median of
    work = "" if math.isnan(result.work_ms_p50) else \
        f"; per-tick work p50 {result.work_ms_p50:.3f} ms, p99 {result.work_ms_p99:.3f} ms"
    err.print(
        f"{result.frames} frames, {result.duration_s:.1f} s of rig time in {result.wall_s:.1f} s; "
        f"dropped frames {result.dropped_frames}, dropped log messages "
        f"{result.dropped_messages}{work}")


class level_progress:
    """A rich progress bar per level of the network while it trains."""

    def __enter__(self) -> Any:
        from hgtool.learn.config import Progress as Callbacks

        self.bars = Progress(TextColumn("{task.description:<22}"), BarColumn(),
                             MofNCompleteColumn(), TextColumn("{task.fields[note]}"),
                             TimeElapsedColumn(), console=err, transient=False)
        self.task: Any = None

        def start(name: str, epochs: int) -> None:
            if self.task is None:  # shown from the first level: an error before is one line
                self.bars.start()
            self.task = self.bars.add_task(name, total=epochs, note="")

        def epoch(e: int) -> None:
            self.bars.update(self.task, completed=e)

        def end(run: int, best: int) -> None:
            self.bars.update(self.task, total=run, completed=run, note=f"best at {best}")

        return Callbacks(level_start=start, epoch=epoch, level_end=end)

    def __exit__(self, *exc: object) -> None:
        if self.task is not None:
            self.bars.stop()


def _f(x: float | None, digits: int = 2) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def print_train_report(report: Report) -> None:
    j = report.to_json()
    taught = "the simulated person's answers" if j["teacher"] == "person" else "the recorded commands"
    table = Table(title=f"{report.arch}, H={report.history}: {j['trials']['train']} training, "
                  f"{j['trials']['val']} held-out trials; learnt from {taught}",
                  title_justify="left")
    table.add_column("joint")
    table.add_column("train error (deg)", justify="right")
    table.add_column("held-out error (deg)", justify="right")
    for name, e in j["joint_error_deg"].items():
        table.add_row(name, _f(e["train"], 3), _f(e["val"], 3))
    err.print(table)
    mm, pct = j["final_error_mm"], j["final_error_pct"]
    how = ("the model driving the simulated rig from each trial's start, closed loop"
           if j["final_error_mode"] == "closed loop" else
           "the model's own rollout fed the recorded object positions, open loop")
    final = Table(title="final end-effector error on the held-out trials (learned vs "
                  f"teleoperated sequence, last step; {how})", title_justify="left")
    for col in ("", "median", "max"):
        final.add_column(col, justify="right")
    final.add_row("mm", _f(mm["median"]), _f(mm["max"]))
    final.add_row("% of the path travelled", _f(pct["median"]), _f(pct["max"]))
    final.add_row("the paper (one sequence)", "4.40 %", "")
    repeat, mean = j["repeat_error_pct"]["median"], j["repeat_mean_error_pct"]["median"]
    if repeat is not None:
        final.add_row("another demonstration from the same start", f"{repeat:.2f} %", "")
    if mean is not None:
        final.add_row("the mean end of those demonstrations", f"{mean:.2f} %", "")
    step = j["servo_step_pct"]["median"]
    if step is not None:
        final.add_row("one servo step at the end (the arm's resolution)", f"{step:.2f} %", "")
        final.add_row("the person's end, rounded to the servo step",
                      f"{j['servo_rounding_pct']['median']:.2f} %", "")
    err.print(final)
    rates, kept = j["dagger"]["success_at_training_places"], j["dagger"]["chosen"]
    if rates:
        shown = ", ".join(f"{r:.2f}" for r in rates)
        err.print(f"DAgger's iterates at the training places (0: before any round): {shown} "
                  f"succeeded; kept iterate {kept}")
    where = f"; model written to {report.model}" if report.model else ""
    err.print(f"trained in {report.train_seconds:.1f} s{where}")


def print_devices(found: dict[str, list[dict[str, Any]]]) -> None:
    cams = found["cameras"]
    if cams:
        t = Table(title="cameras", title_justify="left")
        t.add_column("path")
        t.add_column("name")
        for c in cams:
            t.add_row(c["path"], c["name"])
        err.print(t)
    else:
        err.print("cameras: none found (a video file can stand in: [camera] source = \"FILE\")",
                  markup=False)
    inputs = found["input_devices"]
    if inputs:
        t = Table(title="input devices", title_justify="left")
        for col in ("path", "name", "id", "axes", "force feedback"):
            t.add_column(col)
        for d in inputs:
            if "error" in d:
                t.add_row(d["path"], f"cannot open: {d['error']}", "", "", "")
                continue
            axes = ", ".join(f"{a['code']} {a['min']}..{a['max']}" for a in d["axes"])
            ff = ", ".join(d["force_feedback"]) or "none"
            # what the guidance would be on it: a directed force, a rumble, or the view only
            ff += " → guidance: " + ("force" if d["constant_force"] else
                                      "rumble" if d.get("rumble") else "view only")
            mark = " (SideWinder FF2)" if d["sidewinder_ff2"] else ""
            t.add_row(d["path"], d["name"] + mark, f"{d['vendor']}:{d['product']}", axes, ff)
        err.print(t)
    else:
        err.print("input devices: none found")
    ports = found["serial_ports"]
    if ports:
        t = Table(title="serial ports", title_justify="left")
        for col in ("path", "description", "hwid"):
            t.add_column(col)
        for p in ports:
            t.add_row(p["path"], p["description"], p["hwid"])
        err.print(t)
    else:
        err.print("serial ports: none found (`hgtool sim-arm` makes a simulated one)")


def _outcome(j: dict[str, Any], prefix: str = "") -> str:
    """'held 95%, reached 100%, in 1033 ms (p90 1400)' from replay's JSON figures."""
    tc = j[f"{prefix}time_to_center_ms"]
    return (f"held {100 * j[f'{prefix}success_rate']:.0f}%, reached "
            f"{100 * j[f'{prefix}reached_rate']:.0f}%, in {_f(tc['median'], 0)} ms "
            f"(p90 {_f(tc['p90'], 0)})")


def _side_by_side(j: dict[str, Any], servo: str,
                  figures: Callable[[dict[str, Any], str], str]) -> list[str]:
    """A replay's figures, one line each: the driver's, the simulated person's at the same
    places, the hand-written ``servo``'s (the baseline)."""
    who = "the model" if j["controller"] == "model" else f"the {servo}"
    lines = [f"{who}: {figures(j, '')}"]
    if "operator_success_rate" in j:
        lines.append(f"the simulated person: {figures(j, 'operator_')}")
    if "baseline" in j:
        lines.append(f"the {servo} (baseline): {figures(j['baseline'], '')}")
    return lines


def print_replay(result: ReplayResult) -> None:
    j = result.to_json()
    if not result.trials:
        return
    if j.get("task") == "grasp":  # a live pick
        from hgtool.replay_grasp import lift_line

        err.print(f"replay (live, grasp): {result.out}: the model {lift_line(j)}",
                  markup=False, highlight=False)
        return
    t = Table(title=f"replay ({j['mode']}, {j['controller']})"
              + (f": {result.out}" if result.out else ""), title_justify="left")
    # a demonstration's start has an end to compare with; a new place has none
    ends = any(not math.isnan(r.final_mm) for r in result.trials)
    for col in ("", "held", "time to centre (ms)", "steps",
                *(("final error (mm)", "final error (% of path)") if ends else ())):
        t.add_column(col, justify="right")
    for r in result.trials:
        t.add_row(r.label, "yes" if r.centered else ("reached" if r.reached else "no"),
                  _f(r.time_ms, 0), str(r.steps),
                  *((_f(r.final_mm), _f(r.final_pct)) if ends else ()))
    err.print(t)
    lines = _side_by_side(j, "visual servo", _outcome)
    if "final_error_mm" in j:
        line = (f"final error median {_f(j['final_error_mm'])} mm, "
                f"{_f(j['final_error_pct'])}% of the path")
        if "repeat_error_pct" in j:
            line += (f" (the person's own repeats from the same start: {_f(j['repeat_error_pct'])}%;"
                     f" their mean end: {_f(j['repeat_mean_error_pct'])}%)")
        if "servo_step_pct" in j:
            line += (f"; one servo step at the end: {_f(j['servo_step_pct'])}% of the path, the "
                     f"person's end rounded to it: {_f(j['servo_rounding_pct'])}%")
        lines.append(line)
    for line in lines:
        err.print(line, markup=False, highlight=False)
    err.print("held: in the centre area over the last 0.5 s; reached: it stayed there 0.1 s "
              "at some time (both by where the object truly was)", style="dim")
    if j.get("train_places") is not None and j["success_rate"] < 0.95 and j["train_places"] < 20:
        err.print(f"the model learned from {j['train_places']} places; for places it never saw, "
                  "teach it more of them (hgtool record --places 20)")


def print_grasp_replay(result: GraspReplay) -> None:
    """Each new place and whether it was lifted, then the three figures side by side."""
    from hgtool.replay_grasp import lift_line

    j = result.to_json()
    t = Table(title=f"replay (dry run, grasp, {j['controller']}): {result.out}",
              title_justify="left")
    for col in ("place x (m)", "y (m)", "yaw (°)", "lifted", "time to lift (s)"):
        t.add_column(col, justify="right")
    for p, r in zip(j["places"], result.driven.results, strict=True):
        t.add_row(f"{p['x_m']:.3f}", f"{p['y_m']:.3f}", f"{p['yaw_deg']:.0f}",
                  "yes" if p["lifted"] else r.outcome,
                  _f(r.time_to_lift_ms / 1000) if p["lifted"] else "—")
    err.print(t)
    for line in _side_by_side(j, "grasp servo", lift_line):
        err.print(line, markup=False, highlight=False)
    err.print(f"lifted: gripped, raised and held, within {j['seconds']:.0f} s of the start "
              "(by the simulation's truth)", style="dim")


MAX_TRIAL_ROWS = 40  # more trials than this are summed up per condition


def print_inspection(found: Inspection) -> None:
    j = found.to_json()
    if j["damage"] or j["malformed_messages"]:
        state = "DAMAGED (hgtool recover keeps every good chunk)"
    else:
        state = "complete" if j["complete"] else "CUT SHORT (hgtool recover rescues it)"
    err.print(f"{j['file']}: {state}, {j['duration_s']:.1f} s; hgtool {j['version']}, seed "
              f"{j['seed']}; dropped frames {j['dropped_frames']}", markup=False)
    if j["guidance_law"]:
        err.print(f"  guided by {j['guidance_law']}", markup=False)
    for damage in j["damage"]:
        err.print(f"  skipped: {damage}", markup=False)
    if j["malformed_messages"]:
        err.print(f"  skipped: {j['malformed_messages']} malformed message(s)", markup=False)
    t = Table(title="topics", title_justify="left")
    for col in ("topic", "schema", "messages", "rate (Hz)"):
        t.add_column(col, justify="right" if col in ("messages", "rate (Hz)") else "left")
    for name, v in j["topics"].items():
        t.add_row(name, v["schema"], str(v["messages"]), _f(v["rate_hz"], 1))
    err.print(t)
    picks = any(tr.get("task") == "grasp" for tr in j["trials"])  # then lifted, and when
    if len(j["trials"]) > MAX_TRIAL_ROWS:  # a long session: one row per condition
        t = Table(title=f"trials (each of the {len(j['trials'])}: --json)", title_justify="left")
        for col in ("guidance", "trials", "centred", "median time to centre (ms)",
                    *(("lifted", "median time to lift (ms)") if picks else ())):
            t.add_column(col, justify="right")
        for guided in (True, False):
            mine = [tr for tr in j["trials"] if tr["guidance"] == guided]
            if mine:
                cells = [str(len(mine))]
                for key in ("time_to_center_ms", *(("time_to_lift_ms",) if picks else ())):
                    times = [tr[key] for tr in mine if tr.get(key) is not None]
                    cells += [str(len(times)), _f(statistics.median(times) if times else None, 0)]
                t.add_row("on" if guided else "off", *cells)
        err.print(t)
    elif j["trials"]:
        t = Table(title="trials", title_justify="left")
        for col in ("trial", "place", "guidance", "outcome", "time to centre (ms)",
                    *(("time to lift (ms)",) if picks else ())):
            t.add_column(col, justify="right")
        for tr in j["trials"]:
            # counted from 1, as record's summary shows them (the file counts from 0)
            t.add_row(str(tr["trial"] + 1), str(tr["place"] + 1), "on" if tr["guidance"] else "off",
                      tr["outcome"], _f(tr["time_to_center_ms"], 0),
                      *((_f(tr.get("time_to_lift_ms"), 0),) if picks else ()))
        err.print(t)

