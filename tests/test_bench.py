"""The centring study's statistics on hand-made times, its protocol, and short runs of the
bench commands."""

import json
import math
from types import SimpleNamespace as NS

import numpy as np
import pytest
from conftest import one_line_exit_2, run_cli

from hgtool.bench import calibrate as cal
from hgtool.bench import tables
from hgtool.bench.stats import compare, faster_pct, spread, table_one, table_row
from hgtool.rig import Rig
from hgtool.rig_file import RIGS
from hgtool.trials import plan_trials

NAN = math.nan


def test_table_one_arithmetic():
    guided = [2000.0] * 10 + [1800.0] * 10
    unguided = [3000.0] * 10 + [2400.0] * 10
    t = table_one(guided, unguided)
    assert t["guided"] == {"first10_ms": 2000.0, "last10_ms": 1800.0, "mean_ms": 1900.0}
    assert t["unguided"] == {"first10_ms": 3000.0, "last10_ms": 2400.0, "mean_ms": 2700.0}
    assert t["faster_pct"]["first10"] == pytest.approx(100 / 3)  # (3000 − 2000) / 3000
    assert t["faster_pct"]["last10"] == pytest.approx(25.0)
    assert t["faster_pct"]["total"] == pytest.approx(100 * 800 / 2700)


def test_the_papers_own_table_checks_out():
    # Table I: 2124 vs 3165 → 33%, 1793 vs 2383 → 25%, 1956 vs 2774 → 29%
    assert round(faster_pct(2124, 3165)) == 33
    assert round(faster_pct(1793, 2383)) == 25
    assert round(faster_pct(1956, 2774)) == 29


def test_timeouts_are_left_out_of_the_means():
    assert table_row([1000.0, NAN, 3000.0, 5000.0]) == {"first10_ms": 1000.0, "last10_ms": 4000.0,
                                                        "mean_ms": 3000.0}


def test_spread_and_interval():
    s = spread([1000.0, 1200.0, 1400.0, NAN])
    assert (s.n, s.mean, s.std) == (3, 1200.0, 200.0)
    # t(0.975, 2) = 4.3027: 1200 ± 4.3027·200/√3
    half = 4.302652729911275 * 200 / math.sqrt(3)
    assert s.ci95 == pytest.approx((1200 - half, 1200 + half))
    assert spread([5.0]).n == 1 and math.isnan(spread([5.0]).std)


def test_welch_against_a_hand_computation():
    g, u = [1.0, 2.0, 3.0, 4.0], [3.0, 5.0, 7.0, 9.0]
    # means 2.5 and 6; variances 5/3 and 20/3; t = −3.5 / √(5/12 + 20/12) = −2.4249
    test = compare(g, u)
    assert test.statistic == pytest.approx(-3.5 / math.sqrt(25 / 12))
    assert 0.05 < test.p_value < 0.1  # Welch's df ≈ 4.41
    assert math.isnan(compare([1.0], [2.0, 3.0]).p_value)


def test_the_papers_protocol_order():
    # 20 trials over five places, in turn; one condition at a time
    plan = plan_trials(20, 5, "on")
    assert [p.place for p in plan] == [0, 1, 2, 3, 4] * 4
    assert all(p.guided for p in plan)


def test_calibration_finds_the_parameters_that_give_the_papers_unguided_row(monkeypatch):
    # a stand-in for the sessions: rows affine in the two fitted parameters, plus a wobble
    # (the sessions' noise), with the paper's row at decision 1.9 s, practice rate 0.05
    def rows(rig, guidance, seeds, jobs=None, places=None):
        d, r = rig.operator.decision_s, rig.operator.practice_rate
        wobble = 15.0 * math.sin(40 * d + 300 * r)
        return cal.Rows(3165 + 900 * (d - 1.9) - 4000 * (r - 0.05) + wobble,
                        2383 + 500 * (d - 1.9) - 9000 * (r - 0.05) - wobble)

    monkeypatch.setattr(cal, "measure", rows)
    start = Rig().operator.model_copy(update={"decision_s": 1.2, "practice_rate": 0.03})
    fit = cal.calibrate(Rig().model_copy(update={"operator": start}), range(4))
    assert cal.within(fit.unguided, cal.TARGET, 2.0)
    assert fit.operator.decision_s == pytest.approx(1.9, abs=0.1)
    assert fit.operator.practice_rate == pytest.approx(0.05, abs=0.006)
    assert fit.unguided == rows(Rig().model_copy(update={"operator": fit.operator}), "off", [])
    # nothing but the two parameters was changed
    assert fit.operator.model_dump(exclude={"decision_s", "practice_rate"}) == \
        start.model_dump(exclude={"decision_s", "practice_rate"})


def test_calibration_out_of_reach_says_no_fit_and_keeps_the_nearest_point(monkeypatch, capsys):
    # a stand-in for an arm too slow for the paper: even deciding at once, the unguided
    # first ten take 3600 ms; the fit's steps overshoot past the floor, and the report must
    # give the nearest point measured, called no fit, not the last one called fitted
    def rows(rig, guidance, seeds, jobs=None, places=None):
        d, r = rig.operator.decision_s, rig.operator.practice_rate
        first = 3600 + 900 * d - 4000 * r
        return cal.Rows(first, 0.77 * first)

    monkeypatch.setattr(cal, "measure", rows)
    fit = cal.calibrate(Rig(), range(2))
    assert not fit.fitted
    off = [cal.Fit(fit.operator, r, []).off_pct for *_, r in fit.steps]
    assert fit.off_pct == pytest.approx(min(off))
    # a half with no centred trial is no nearer for the other half being right
    assert cal.Fit(fit.operator, cal.Rows(3165.0, math.nan), []).off_pct == math.inf
    assert fit.unguided == rows(Rig().model_copy(update={"operator": fit.operator}), "off", [])

    code, stdout, err = run_cli(["bench", "calibrate", "--seeds", "2", "--json"], capsys)
    assert code == 0, err
    assert json.loads(stdout)["fitted"] is False
    assert "no fit:" in err and "fitted:" not in err


def test_bench_centering_short_run(tmp_path, capsys):
    out = tmp_path / "study"
    code, stdout, err = run_cli(["bench", "centering", "--trials", "4", "--places", "2",
                                 "--people", "2", "--out", str(out), "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    assert set(data["conditions"]) == {"guided", "unguided"}
    assert set(data["conditions"]["guided"]) == {"first10_ms", "last10_ms", "mean_ms"}
    assert set(data["faster_pct"]) == {"first10", "last10", "total"}
    assert data["trials"] == 16 and data["out"] == str(out)
    for name in ("table1.md", "trials.csv", "summary.json", "figure7.png", "figure8.png",
                 "guided-1.mcap", "guided-2.mcap", "unguided-1.mcap", "unguided-2.mcap"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "figure7.png").read_bytes()[:4] == b"\x89PNG"
    rows = (out / "trials.csv").read_text().splitlines()
    assert rows[0] == "condition,person,trial,place,guidance,centered,time_ms,reach_ms" \
        and len(rows) == 17
    # the object reaches '□' before (or as) it stays there; the overshoot is what lies between
    times = [(float(r.split(",")[6]), float(r.split(",")[7])) for r in rows[1:]]
    assert all(0 < reach <= t for t, reach in times)
    guided = [t - reach for (t, reach), r in zip(times, rows[1:], strict=True)
              if r.startswith("guided")]
    assert data["overshoot_ms"]["guided"]["mean_ms"] == pytest.approx(np.mean(guided), abs=0.1)
    assert "| First 2 trials |" in (out / "table1.md").read_text()
    # never overwrites an earlier study
    err = one_line_exit_2(["bench", "centering", "--trials", "4", "--out", str(out)], capsys)
    assert "already holds" in err


def test_bench_loop_short_run(capsys):
    code, stdout, err = run_cli(["bench", "loop", "--seconds", "1", "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    # structure only: how fast is for the benchmark to say, not for a test to assert
    assert data["fast"]["ticks"] >= 1 and data["paced"]["ticks"] >= 1
    assert data["paced"]["rate_hz"] <= 30.5  # pacing never runs ahead of the camera
    stages = set(data["fast"]["stages_ms"])
    assert {"capture", "detect", "guidance", "force write", "joystick read", "arm write",
            "log encode (writer)", "log write (writer)"} <= stages
    assert set(data["paced"]) >= {"work_ms", "ticks_over_budget", "cpu_pct", "rate_hz"}


def test_bench_loop_with_a_foxglove_client(capsys):
    code, stdout, err = run_cli(["bench", "loop", "--seconds", "1", "--foxglove-clients", "1",
                                 "--json"], capsys)
    assert code == 0, err
    (run,) = json.loads(stdout)["streamed"]
    assert run["mode"] == "paced, Foxglove, 1 client(s)" and run["ticks"] >= 1
    # the writer handed every tick's batch to the stream, and timed it
    assert run["stages_ms"]["Foxglove stream (writer)"]["p50"] > 0
    assert "streaming a tick's messages" in " ".join(err.split())


def test_replay_bench_runs_the_whole_pipeline():
    from hgtool.bench.replay import run_pipeline, summary
    from hgtool.learn.config import TrainConfig

    steps: list[str] = []
    runs = run_pipeline(Rig(), [4], [1, 2], trials=8, places=8, new_places=2,
                        cfg=TrainConfig(epochs=40, rollout_epochs=5, hidden=8), on_step=steps.append)
    assert [(r.record_seed, r.replay_seed) for r in runs] == [(4, 1), (4, 2)]
    for r in runs:
        assert 0.0 <= r.success_rate <= 1.0 and r.operator_ms and r.operator_ms > 0
        assert r.held_out_final_pct is not None and r.train_final_pct is not None
        assert r.time_ratio is None or r.time_ratio > 0
    assert runs[0].train_seconds == runs[1].train_seconds  # one model for both sets of places
    assert any("training" in s for s in steps)
    assert summary(runs)["success_rate_min"] == min(r.success_rate for r in runs)


def test_guidance_variants_tell_a_force_that_says_nothing_and_one_that_lies():
    from hgtool.bench.variants import run_variants, variants

    rig = Rig()
    chosen = [v for v in variants(rig) if v.name in ("the rig's guidance", "zero gains", "reversed")]
    unguided = cal.measure(rig, "off", [0], trials=4, places=2)
    rows = {r.name: r for r in run_variants(rig, (unguided.first + unguided.last) / 2, people=1,
                                            seed=0, trials=4, places=2, command="test",
                                            chosen=chosen)}
    # nothing felt: exactly the unguided person, trial for trial
    assert (rows["zero gains"].first_ms, rows["zero gains"].last_ms) == \
        pytest.approx((unguided.first, unguided.last))
    assert rows["the rig's guidance"].mean_ms < rows["zero gains"].mean_ms < rows["reversed"].mean_ms


def test_people_whose_recordings_nobody_reads_write_and_build_none_and_do_the_same(tmp_path, monkeypatch):
    from hgtool.bench.people import run_people

    monkeypatch.chdir(tmp_path)
    kept = tmp_path / "kept.mcap"
    recorded = run_people(Rig(), "on", [3], trials=4, places=2, outs=[kept], jobs=1)
    assert kept.stat().st_size > 0
    kept.unlink()

    def no_file(*args, **kwargs):
        raise AssertionError("a recording nobody reads was opened")

    def no_messages(*args, **kwargs):
        raise AssertionError("a tick's messages were built for a log that keeps none")

    monkeypatch.setattr("hgtool.session.open_log", no_file)
    monkeypatch.setattr("hgtool.loop.Loop._messages", no_messages)  # nor any message built
    unread = run_people(Rig(), "on", [3], trials=4, places=2, jobs=1)
    assert list(tmp_path.iterdir()) == []
    assert [t.time_ms for t in unread[0].trials] == [t.time_ms for t in recorded[0].trials]


def test_bench_centering_runs_the_same_study_in_the_hard_scene_too(tmp_path, capsys):
    hard = RIGS / "hard-scene.toml"
    out = tmp_path / "study"
    code, stdout, err = run_cli(["bench", "centering", "--trials", "2", "--places", "1",
                                 "--people", "1", "--out", str(out), "--hard-scene", str(hard),
                                 "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    assert data["hard_scene"]["config"] == str(hard) and data["hard_scene"]["trials"] == 4
    assert set(data["hard_scene"]["conditions"]) == {"guided", "unguided"}
    assert (out / "hard-scene" / "table1.md").exists() and (out / "table1.md").exists()
    err = one_line_exit_2(["bench", "centering", "--out", str(tmp_path / "x"), "--hard-scene",
                           str(tmp_path / "missing.toml")], capsys)
    assert "missing.toml" in err and not (tmp_path / "x").exists()


def test_bench_writer_writes_the_same_ticks_both_ways_and_gives_their_ratio(tmp_path, capsys):
    """The same messages through McapLog and through foxglove-sdk's writer: files of the
    same size, each writer's CPU, and their ratio."""
    from hgtool.bench.writer import bench_writer
    from hgtool.session import RecordOptions, Session

    path = tmp_path / "r.mcap"
    Session(Rig(), RecordOptions(out=path, trials=1, seed=2, command="test", view=False)).run()
    result = bench_writer(path, ticks=40, repeats=1)
    assert result["ticks"] == 40 and result["messages"] >= 40 * 10
    sizes = result["file_bytes"]
    assert sizes["McapLog"] == sizes["foxglove-sdk"] > 0
    cpu = result["cpu_s"]
    assert result["mcaplog_over_foxglove"] == pytest.approx(cpu["McapLog"] / cpu["foxglove-sdk"])


@pytest.fixture
def at_80_columns(monkeypatch):
    """What the bench tables print, on a terminal 80 columns wide."""
    import io

    from rich.console import Console

    out = io.StringIO()
    monkeypatch.setattr(tables, "err", Console(file=out, width=80))
    return out


def test_the_guidance_effects_table_fits_80_columns(at_80_columns):
    """Each row on one line, nothing cut, at a terminal's 80 columns."""
    def row(guidance, teacher, mode):
        j = {"success_rate": 0.7, "reached_rate": 1.0, "time_to_center_ms": {"median": 1233.3}}
        return NS(guidance=guidance, teacher=teacher, to_json=lambda: j, final_pct=14.58,
                  final_mode=mode, train_seconds=10.0)

    rows = [row(g, t, m) for g in ("guided", "unguided")
            for t, m in (("person", "closed loop"), ("commands", "open loop"))]
    tables.print_guidance_effect(rows, rows[0])
    lines = at_80_columns.getvalue().splitlines()
    assert "…" not in at_80_columns.getvalue()
    assert sum("14.58 o" in line for line in lines) == 2  # a row each, on one line
    assert sum("14.58 c" in line for line in lines) == 2


def test_table_one_fits_80_columns_and_says_its_timeouts_in_words(at_80_columns):
    row = {"first10_ms": 1561.3, "last10_ms": 1477.3, "mean_ms": 1519.3}
    study = NS(table={"guided": row, "unguided": row,
                      "faster_pct": {"first10": 51.2, "last10": 37.0, "total": 45.2}},
               test=NS(name="Welch's t", statistic=-25.7, p_value=4e-78),
               timeouts={"guided": 3, "unguided": 0}, out="centering",
               overshoot={c: {"first10_ms": 247.0, "last10_ms": 311.7, "mean_ms": 279.3}
                          for c in ("guided", "unguided")})
    tables.print_table_one(study)
    text = at_80_columns.getvalue()
    assert any("first half" in line for line in text.splitlines())  # on one line
    words = " ".join(text.split())
    assert "timeouts: guided 3, unguided 0;" in words
    assert "first / second half: guided 247 / 312 ms, unguided 247 / 312 ms" in words


def test_the_variants_table_keeps_a_laws_name_whole_at_80_columns(at_80_columns):
    law = "law spring_guidance.py:SpringGuidance"
    rows = [NS(name=n, first_ms=1561.0, last_ms=1477.0, mean_ms=1519.0, faster_pct=-97.2,
               timeouts=200, person=p, overshoot_ms=1279.4)
            for n, p in (("literal coefficient rule", False), (law, False), ("it moves no hand", True))]
    tables.print_variants(rows, {"first10_ms": 3202.0, "last10_ms": 2344.0, "mean_ms": 2773.0,
                                 "overshoot_ms": 165.0})
    lines = at_80_columns.getvalue().splitlines()
    # the widest numbers each column takes, on the law's one line
    assert any(law in line and "1519" in line and "-97%" in line and "1279" in line
               and line.rstrip().endswith("200") for line in lines)
    assert any("literal coefficient rule" in line for line in lines)
