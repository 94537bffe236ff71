"""A simulated run's loop and writer kept on cores of their own, and the loop's thread
given its cores back after (Linux, two cores or more)."""

import os
import subprocess
import sys

import pytest

from hgtool.affinity import cores_apart, cpu_now

linux_2_cores = pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="core affinity is Linux's, and needs two cores")


@linux_2_cores
def test_the_thread_stays_on_its_core_and_the_other_process_takes_the_rest():
    allowed = os.sched_getaffinity(0)
    other = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"],
                             stdin=subprocess.PIPE)
    try:
        with cores_apart(other.pid):
            (here,) = os.sched_getaffinity(0)
            assert cpu_now() == here
            assert os.sched_getaffinity(other.pid) == allowed - {here}
        assert os.sched_getaffinity(0) == allowed
    finally:
        other.communicate(b"")


@linux_2_cores
def test_a_process_already_gone_leaves_the_thread_as_it_was():
    allowed = os.sched_getaffinity(0)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    with cores_apart(gone.pid):
        assert os.sched_getaffinity(0) == allowed
    assert os.sched_getaffinity(0) == allowed


def test_one_core_or_no_affinity_changes_nothing(monkeypatch):
    import hgtool.affinity as affinity

    if hasattr(os, "sched_getaffinity"):
        here = os.sched_getaffinity(0)
        monkeypatch.setattr(affinity.os, "sched_getaffinity", lambda pid: {min(here)})
        monkeypatch.setattr(affinity, "cpu_now", lambda: min(here))
    calls = []
    monkeypatch.setattr(affinity.os, "sched_setaffinity", lambda *a: calls.append(a),
                        raising=False)
    with cores_apart(os.getpid()):
        pass
    assert calls == []


@linux_2_cores
def test_a_simulated_recording_runs_apart_from_its_writer_and_gives_the_cores_back(tmp_path):
    from hgtool import session
    from hgtool.log.reader import read_recording
    from hgtool.log.writer_start import WriterProcess
    from hgtool.rig import Rig

    allowed = os.sched_getaffinity(0)
    seen = []
    opts = session.RecordOptions(out=tmp_path / "r.mcap", trials=1, seed=1, command="test",
                                 view=False)
    with WriterProcess() as writer:
        def status(_):
            seen.append((os.sched_getaffinity(0), os.sched_getaffinity(writer.proc.pid)))

        assert session.Session(Rig(), opts, status=status, writer=writer).run().fault is None
    assert seen and all(len(loop) == 1 and theirs == allowed - loop for loop, theirs in seen)
    assert os.sched_getaffinity(0) == allowed
    assert read_recording(tmp_path / "r.mcap").complete
