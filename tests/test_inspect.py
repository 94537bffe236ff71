"""inspect, recover and plot: on a simulated recording, on one killed with kill -9, and
on bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import one_line_exit_2, run_cli
from mcap.reader import make_reader

from hgtool.log.inspection import inspect, recover
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("inspect") / "r.mcap"
    Session(Rig(), RecordOptions(out=path, trials=3, seed=2, guidance="alternate",
                                 command="hgtool test")).run()
    return path


def test_inspect_a_complete_recording(recording, capsys):
    code, out, err = run_cli(["inspect", str(recording), "--json"], capsys)
    assert code == 0, err
    j = json.loads(out)
    assert j["complete"] and j["seed"] == "2" and j["version"]
    assert j["topics"]["/camera/image"]["schema"] == "foxglove.CompressedImage"
    assert j["topics"]["/camera/image"]["rate_hz"] == pytest.approx(30, abs=0.5)
    assert [t["outcome"] for t in j["trials"]] == ["centered"] * 3
    assert [t["guidance"] for t in j["trials"]] == [True, False, True]
    assert j["dropped_frames"] == 0


def test_recover_a_recording_cut_short(recording, tmp_path, capsys):
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert not inspect(cut).complete
    out = tmp_path / "fixed.mcap"
    code, stdout, err = run_cli(["recover", str(cut), "-o", str(out), "--json"], capsys)
    assert code == 0, err
    j = json.loads(stdout)
    with out.open("rb") as f:  # the plain reader: summary, index, every message
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == j["messages"] > 0
    assert inspect(out).complete
    assert inspect(out).metadata["hgtool"]["seed"] == "2"
    # nothing overwritten: not the input, not an existing output without --force
    err = one_line_exit_2(["recover", str(cut), "-o", str(cut)], capsys)
    assert "never writes over" in err
    err = one_line_exit_2(["recover", str(cut), "-o", str(out)], capsys)
    assert "already exists" in err
    # without -o: beside it, by its name, and never over a file there either
    code, _, err = run_cli(["recover", str(cut)], capsys)
    assert code == 0 and "cut-recovered.mcap" in err.replace("\n", "")
    assert inspect(tmp_path / "cut-recovered.mcap").complete
    assert "already exists" in one_line_exit_2(["recover", str(cut)], capsys)


def test_a_recording_killed_with_kill_9_loses_about_a_second_at_most(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "hgtool", "record", "--sim", "--realtime",
                             "--trials", "50", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    while (not out.exists() or out.stat().st_size < 200_000) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)
    os.kill(proc.pid, signal.SIGKILL)
    killed_at = time.time()
    proc.wait()
    assert not inspect(out).complete
    fixed = tmp_path / "fixed.mcap"
    result = recover(out, fixed)
    with fixed.open("rb") as f:
        make_reader(f).get_summary()
    last = result.span_ns[1] / 1e9
    # chunks are flushed every second; the slack is for a writer thread that a busy 2-core
    # machine (the other test worker) runs a few hundred ms late
    assert killed_at - last < 2.0
    assert not (tmp_path / ".killed.mcap.hgtool-reserve").exists()


def test_plot(recording, tmp_path, capsys):
    out = tmp_path / "fig.png"
    code, _, err = run_cli(["plot", str(recording), "--trial", "1", "-o", str(out)], capsys)
    assert code == 0, err
    assert out.read_bytes()[:4] == b"\x89PNG"
    err = one_line_exit_2(["plot", str(recording), "--trial", "9", "-o", str(out)], capsys)
    assert "already exists" in err  # not replaced without --force
    err = one_line_exit_2(["plot", str(recording), "--trial", "9", "-o", str(out), "--force"],
                          capsys)
    assert "no trial 9" in err
    # numbered as inspect's table numbers them: the third of three is 3, and there is no 0
    code, _, err = run_cli(["plot", str(recording), "--trial", "3", "-o", str(out), "--force"],
                           capsys)
    assert code == 0, err
    assert "no trial 4" in one_line_exit_2(
        ["plot", str(recording), "--trial", "4", "-o", str(out), "--force"], capsys)
    assert "'--trial'" in one_line_exit_2(
        ["plot", str(recording), "--trial", "0", "-o", str(out), "--force"], capsys)
    mine = tmp_path / "demo.mcap"  # without -o: beside it, by its name
    mine.write_bytes(recording.read_bytes())
    code, _, err = run_cli(["plot", str(mine), "--trial", "1"], capsys)
    assert code == 0 and (tmp_path / "demo-trial1.png").read_bytes()[:4] == b"\x89PNG"
    assert run_cli(["plot", str(mine)], capsys)[0] == 0 and (tmp_path / "demo.png").exists()


@pytest.mark.parametrize(("content", "message"), [
    (b"", "empty file"),
    (b"hello, world", "not an MCAP file"),
    (b"\x89MCAP0\r\n", "no messages"),
])
def test_bad_input_is_one_line(tmp_path, capsys, content, message):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    assert message in one_line_exit_2(["inspect", str(bad)], capsys)
    # plot says the same of it as inspect
    assert message in one_line_exit_2(["plot", str(bad), "-o", str(tmp_path / "x.png")], capsys)


def test_not_hgtools_topics(tmp_path, capsys):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/chatter", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(ch, 1, b"{}", 1)
        w.finish()
    assert "not an hgtool recording" in one_line_exit_2(["inspect", str(path)], capsys)


def test_bench_read_compares_inspect_and_recover_with_a_plain_read(recording, capsys):
    code, out, err = run_cli(["bench", "read", str(recording), "--repeats", "1", "--json"], capsys)
    assert code == 0, err
    import json

    r = json.loads(out)
    assert set(r["median_s"]) == {"plain read", "inspect", "plain read, cut file",
                                  "recover, cut file"}
    assert r["inspect_over_read"] > 0 and r["recover_over_read"] > 0


def test_trials_are_read_from_their_events_whatever_the_task():
    from pathlib import Path

    from hgtool.log.reader import Message, Recording

    def ev(t, trial, event, task=None):
        data = {"trial": trial, "event": event, **({"task": task} if task else {})}
        return Message("/trial", t, data)

    rec = Recording(Path("r.mcap"), [
        ev(1, 0, "start"), ev(2, 0, "centered"), ev(3, 0, "centered"),  # ends at the first
        ev(4, 1, "start", "grasp"), ev(5, 1, "centered"), ev(6, 1, "closed"), ev(7, 1, "lifted"),
        ev(8, 2, "start"), ev(9, 3, "start", "grasp"),  # 2 cut by a new start: left out
        ev(10, 2, "centered"),  # of no trial under way
        ev(11, 3, "centered"),  # 3 centred on the way, then cut short
    ])
    assert [(s.log_time, None if e is None else e.log_time) for s, e in rec.trial_spans()] == \
        [(1, 2), (4, 7), (9, None)]
    assert {k: m.log_time for k, m in rec.centrings().items()} == {1: 2, 4: 5, 9: 11}


def test_reading_pauses_the_cycle_collector_and_leaves_it_as_it_was(recording):
    import gc

    from hgtool.log.reader import gc_paused, read_recording

    seen = []
    tally = lambda *_: seen.append(gc.isenabled())  # noqa: E731
    assert gc.isenabled()
    rec = read_recording(recording, topics=["/trial"], tally=tally)
    assert rec.complete and seen and not any(seen)  # off while the messages pile up
    assert gc.isenabled()
    gc.disable()
    try:
        with pytest.raises(KeyError), gc_paused():
            raise KeyError("a reader's error")
        assert not gc.isenabled()  # it was off: it stays off, even after an error
    finally:
        gc.enable()
    with pytest.raises(KeyError), gc_paused():
        raise KeyError("a reader's error")
    assert gc.isenabled()
