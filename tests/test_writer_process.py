"""The recording written by a process of its own (virtual time): the same file as the
writer thread's, and every way it can end: the writer killed, the loop's process killed,
Ctrl-C to both, a file that cannot be made."""

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from functools import partial

import numpy as np
import pytest

from hgtool import signals
from hgtool.arm_model import CameraMount
from hgtool.drivers.base import FrameBasis
from hgtool.errors import RunFault
from hgtool.log.frame_ring import RING
from hgtool.log.inspection import inspect
from hgtool.log.reader import read_recording
from hgtool.log.schemas import joint_states, view_annotations
from hgtool.log.transforms import tf_message
from hgtool.log.wire import unwired
from hgtool.log.writer import Image, McapLog
from hgtool.log.writer_process import SEND_TICKS, ProcessLog

META = {"hgtool": "test"}
NAMES = ("j1", "j2", "j3", "j4", "j5", "gripper")
T0 = 1_700_000_000 * 10**9


def ticks(n: int, start: int = 0, size=(48, 64, 3)):
    """``n`` ticks' messages: a frame, a plain dict and a lazily built one."""
    rng = np.random.default_rng(start)
    for i in range(start, start + n):
        t = T0 + i * 33_333_333
        frame = rng.integers(0, 256, size, dtype=np.uint8)
        yield [("/camera/image", t, Image(frame)),
               ("/joystick/state", t, {"x": i / 10, "y": -i / 10, "twist": 0.0, "throttle": 0.0,
                                       "buttons": []}),
               ("/guidance/force", t, lambda i=i: {"fx": i * 0.01, "fy": 0.0, "category": "far"})]


def write(log, batches, drain_every=30):
    for k, batch in enumerate(batches, 1):
        log.put(batch)
        if k % drain_every == 0:
            log.drain()
    log.close()


def test_the_file_is_the_writer_threads_byte_for_byte(tmp_path):
    """More ticks between drains than the ring has slots, and a frame of another size."""
    write(McapLog(tmp_path / "thread.mcap", META, blocking=True),
          [*ticks(200), *ticks(5, 200, (24, 32, 3))], drain_every=150)
    write(ProcessLog(tmp_path / "process.mcap", META),
          [*ticks(200), *ticks(5, 200, (24, 32, 3))], drain_every=150)
    assert RING < 150
    assert (tmp_path / "thread.mcap").read_bytes() == (tmp_path / "process.mcap").read_bytes()


def test_an_inline_writer_writes_the_threads_file_and_only_in_virtual_time(tmp_path):
    """The writer process's McapLog writes each tick as it is put, with no thread: the
    same file; one that would make a real-time loop wait is refused."""
    write(McapLog(tmp_path / "thread.mcap", META, blocking=True), ticks(70))
    write(inline := McapLog(tmp_path / "inline.mcap", META, blocking=True, inline=True),
          ticks(70))
    assert inline._thread is None and inline.written == 70 * 3
    assert (tmp_path / "thread.mcap").read_bytes() == (tmp_path / "inline.mcap").read_bytes()
    with pytest.raises(ValueError, match="virtual time only"):
        McapLog(tmp_path / "never.mcap", META, blocking=False, inline=True)
    assert not (tmp_path / "never.mcap").exists()


def drawn_over_a_bank(n: int, size=(48, 64, 3)):
    """Ticks whose frames are each one of a bank's with a box drawn over it, saying so (as
    the simulated camera's do): boxes inside, at the borders, empty and the whole frame."""
    rng = np.random.default_rng(7)
    bank = rng.integers(0, 256, (4, *size), dtype=np.uint8)
    h, w = size[:2]
    for i, batch in enumerate(ticks(n)):
        k = i % len(bank)
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        box = [(x0, y0, int(rng.integers(x0, w + 1)), int(rng.integers(y0, h + 1))),
               (0, 0, 0, 0), (0, 0, w, h), (0, y0, w, h)][i % 4]
        frame = bank[k].copy()
        frame[box[1]:box[3], box[0]:box[2]] = batch[0][2].bgr[box[1]:box[3], box[0]:box[2]]
        yield [("/camera/image", batch[0][1], Image(frame, basis=FrameBasis(bank, k, box))),
               *batch[1:]]


def test_frames_handed_over_by_the_box_drawn_over_a_bank_are_the_same_file(tmp_path):
    write(McapLog(tmp_path / "thread.mcap", META, blocking=True), drawn_over_a_bank(150))
    write(ProcessLog(tmp_path / "process.mcap", META), drawn_over_a_bank(150))
    assert (tmp_path / "thread.mcap").read_bytes() == (tmp_path / "process.mcap").read_bytes()




SCRIPT = """
import os, sys
sys.path.insert(0, {tests!r})
from test_writer_process import META, ticks
from hgtool.log.writer_process import ProcessLog
log = ProcessLog(__import__("pathlib").Path({out!r}), META)
for batch in ticks({n}):
    log.put(batch)
log.drain()
{then}
"""
NO_TRACKER = """
from multiprocessing import resource_tracker
log.drain()  # answered: the writer has mapped the ring and read from it
assert log._frames.placed == 10
def parent(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (FileNotFoundError, ProcessLookupError):  # it ended since the listing
        return None
children = [p for p in os.listdir("/proc") if p.isdigit() and parent(p) == log._proc.pid]
log.close()
assert children == [], children
assert resource_tracker._resource_tracker._pid is None
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux's /proc")
def test_the_frames_memory_has_no_name_and_needs_no_resource_tracker(tmp_path):
    """The ring's memory crosses the socket as a file descriptor: nothing for either
    process to unlink, or to leave behind if both are killed, and no resource tracker (the
    interpreter multiprocessing's SharedMemory starts in each process) in either."""
    script = SCRIPT.format(tests=os.path.dirname(__file__), out=str(tmp_path / "r.mcap"), n=10,
                           then=NO_TRACKER)
    subprocess.run([sys.executable, "-c", script], check=True, timeout=60)
    assert read_recording(tmp_path / "r.mcap").complete


def test_without_memfd_the_ring_is_an_unlinked_file_and_the_same_recording(tmp_path,
                                                                           monkeypatch):
    """Where there is no memfd_create (macOS), or a sandbox refuses it."""
    def refused(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "memfd_create", refused, raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    write(McapLog(tmp_path / "thread.mcap", META, blocking=True), ticks(80))
    write(log := ProcessLog(tmp_path / "process.mcap", META), ticks(80))
    assert log._frames.placed == 80  # through the ring, not the socket
    assert list((tmp_path / "tmp").iterdir()) == []  # unlinked as soon as it was made
    assert (tmp_path / "thread.mcap").read_bytes() == (tmp_path / "process.mcap").read_bytes()


@pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="Linux's scheduling classes")
def test_the_writer_process_is_batch_work_that_does_not_preempt_the_loop(tmp_path):
    with ProcessLog(tmp_path / "r.mcap", META) as log:  # it answered: it is serving
        assert os.sched_getscheduler(log._proc.pid) == os.SCHED_BATCH


def test_a_message_that_cannot_be_recorded_stops_the_run_as_the_threads_does(tmp_path):
    def broken():
        raise ValueError("no such thing")

    log = ProcessLog(tmp_path / "r.mcap", META)
    log.put([("/guidance/force", T0, {"fx": float("nan"), "fy": 0.0, "category": "far"})])
    log.put([("/scene", T0, broken)])
    assert log.error is None  # told at the drain after the next, at a tick the seed decides
    log.drain()
    assert log.error is None  # the writer may not be there yet: this drain learns the last one's
    log.drain()
    assert isinstance(log.error, RunFault) and "could not be recorded" in str(log.error)
    log.close()
    assert log.bad_messages == 2
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete and len(rec.topic("/log")) == 2


def test_a_writer_that_dies_is_an_error_within_two_drains_and_nothing_hangs(tmp_path):
    out = tmp_path / "r.mcap"
    log = ProcessLog(out, META)
    for batch in ticks(40):
        log.put(batch)
    log.drain()
    log.drain()  # answers the first: all 40 ticks are written
    assert log.error is None and log.written == 120
    os.kill(log._proc.pid, signal.SIGKILL)
    log._proc.wait()
    for batch in ticks(5, 40):
        log.put(batch)  # never raises: the loop goes on to its safe ending
    log.drain()  # may still read the answer the writer gave before it died
    log.drain()
    assert isinstance(log.error, RunFault) and "hgtool recover" in str(log.error)
    log.close()
    assert not inspect(out).complete  # cut where it died: recover reads it


def test_when_the_loops_process_is_killed_the_writer_finishes_the_file(tmp_path):
    out = tmp_path / "r.mcap"
    script = SCRIPT.format(tests=os.path.dirname(__file__), out=str(out), n=100,
                           then="os.kill(os.getpid(), 9)")
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert p.returncode == -signal.SIGKILL, p.stderr
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not inspect(out).complete:
        time.sleep(0.1)
    rec = read_recording(out)
    assert rec.complete and len(rec.topic("/camera/image")) == 100
    assert not (tmp_path / ".r.mcap.hgtool-reserve").exists()


def test_a_file_that_cannot_be_made_is_the_same_error_as_the_threads(tmp_path):
    (tmp_path / "there.mcap").write_bytes(b"mine")
    for path in (tmp_path / "there.mcap", tmp_path / "no-such-folder" / "r.mcap"):
        with pytest.raises(OSError) as thread:
            McapLog(path, META, blocking=True)
        with pytest.raises(OSError) as process:
            ProcessLog(path, META)
        assert type(process.value) is type(thread.value)
        assert process.value.errno == thread.value.errno
    assert (tmp_path / "there.mcap").read_bytes() == b"mine"


def test_ctrl_c_to_both_processes_still_ends_with_a_complete_file(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group: the writer leaves it to the
    loop, which ends the trial and closes the file."""
    p = subprocess.Popen([sys.executable, "-m", "hgtool", "record", "--sim", "--trials", "200",
                          "--out", "r.mcap"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 30
    out = tmp_path / "r.mcap"
    while (not out.exists() or out.stat().st_size < 500_000) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 1, err
    assert "interrupted (Ctrl-C)" in err.strip().splitlines()[-1]
    rec = read_recording(out)
    assert rec.complete
    force = rec.topic("/guidance/force")[-1].data
    assert (force["fx"], force["fy"]) == (0.0, 0.0)


def test_a_ctrl_c_in_the_middle_of_a_hand_over_acts_after_it(tmp_path):
    """The signal arrives between two writes of one message to the writer (as a Ctrl-C can
    while the socket is full): the message goes whole, the Ctrl-C acts after it, and the
    ticks after it and the file's end are still written."""
    batches = list(ticks(SEND_TICKS + 1))
    log = ProcessLog(tmp_path / "r.mcap", META)
    log.put(batches[0])  # the ring is made: what is cut next is the ticks' hand-over
    conn = log._conn
    whole = conn._send  # type: ignore[attr-defined]

    def cut(buf, *args):
        view = memoryview(buf)
        whole(view[: len(view) // 2])
        signal.raise_signal(signal.SIGINT)
        whole(view[len(view) // 2:])

    conn._send = cut  # type: ignore[attr-defined]
    with signals.installed(), pytest.raises(KeyboardInterrupt):
        for batch in batches[1:SEND_TICKS]:
            log.put(batch)
    del conn._send  # type: ignore[attr-defined]
    log.put(batches[-1])
    log.close()
    assert log.error is None
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete and len(rec.topic("/joystick/state")) == SEND_TICKS + 1


@pytest.mark.parametrize("interpreter", ["/bin/false", "/nonexistent/python"])
def test_a_writer_process_that_cannot_start_leaves_a_thread_to_write(tmp_path, monkeypatch,
                                                                     caplog, interpreter):
    """An interpreter that cannot run the writer (one that exits at once, or none at all)
    creates nothing; the session's recording is then written by a thread, the same file."""
    from hgtool.log.writer_process import WriterDidNotStart
    from hgtool.rig import Rig
    from hgtool.session import RecordOptions, Session

    monkeypatch.setattr(sys, "executable", interpreter)
    with pytest.raises(WriterDidNotStart):
        ProcessLog(tmp_path / "p.mcap", META)
    assert not (tmp_path / "p.mcap").exists()
    result = Session(Rig(), RecordOptions(out=tmp_path / "r.mcap", trials=1, seed=1,
                                          command="test", view=False)).run()
    assert result.fault is None and read_recording(tmp_path / "r.mcap").complete
    assert "a writer thread takes its place" in caplog.text


def test_a_message_that_cannot_reach_the_writer_is_one_that_cannot_be_recorded(tmp_path):
    """As the thread's encoder says of a message it cannot encode: that one is left out, a
    /log error says which, the rest is written, and the session is told to stop."""
    import threading

    log = ProcessLog(tmp_path / "r.mcap", META)
    batches = list(ticks(3))
    batches[1].append(("/scene", T0, {"lock": threading.Lock()}))  # neither JSON nor pickle
    for batch in batches:
        log.put(batch)
    log.drain()
    log.drain()  # the one that answers the first
    assert isinstance(log.error, RunFault) and "handed to the writer process" in str(log.error)
    log.close()
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete and len(rec.topic("/camera/image")) == 3 and len(rec.topic("/log")) == 1


def with_built_there(n: int):
    """Ticks with messages the writer process builds from their arguments (BUILT_THERE):
    /arm/state and /tf, one /tf of which cannot be encoded (a NaN pose), and the marks."""
    mount = CameraMount()
    for i, batch in enumerate(ticks(n)):
        t = batch[0][1]
        q = np.array([0.02 * i, 0.5, -0.7, 0.0, 0.3, 0.4])
        steps = mount.arm.joint_transforms(q[:5])
        pose = ((math.nan,) * 4,) * 4 if i == 7 else mount.rows_in_gripper
        yield [*batch, ("/arm/state", t, partial(joint_states, t, NAMES, q)),
               ("/tf", t, partial(tf_message, t, steps, mount.arm.links, pose)),
               ("/camera/annotations", t, partial(view_annotations, t, [(0.0, 0.0)] * 4, []))]


def test_builders_the_writer_builds_cross_unbuilt_and_make_the_threads_file(tmp_path):
    """Built in the writer process, the same bytes as the thread's, and a message that
    cannot be encoded there is one the thread's encoder would refuse: left out, said."""
    log = ProcessLog(tmp_path / "process.mcap", META)
    first = next(with_built_there(1))
    log.put(first)
    sent = [p for _, _, p in log._pending[0][-3:]]
    assert [(unwired(p).func, unwired(p).args) for p in sent] == \
        [(p.func, p.args) for _, _, p in first[-3:]]  # unbuilt: a builder and its arguments
    log.close()
    thread = McapLog(tmp_path / "thread.mcap", META, blocking=True)
    write(thread, with_built_there(40))
    write(process := ProcessLog(tmp_path / "process2.mcap", META), with_built_there(40))
    assert thread.bad_messages == process.bad_messages == 1
    assert (tmp_path / "thread.mcap").read_bytes() == (tmp_path / "process2.mcap").read_bytes()


def test_a_builder_for_the_writer_whose_arguments_cannot_cross_is_built_in_the_loop(tmp_path):
    class Local:  # a class of a function's own: pickle cannot name it
        def tolist(self):
            return [0.25, 0.5, 0.0, 0.0, 0.0, 0.1]

    log = ProcessLog(tmp_path / "r.mcap", META)
    log.put([("/arm/state", T0, partial(joint_states, T0, NAMES, Local()))])
    log.close()
    assert log.bad_messages == 0 and log.error is None
    (state,) = read_recording(tmp_path / "r.mcap").topic("/arm/state")
    assert [j["position"] for j in state.data["joints"]] == [0.25, 0.5, 0.0, 0.0, 0.0, 0.1]


def test_a_writer_started_ahead_writes_the_same_file_and_one_never_used_ends(tmp_path):
    from hgtool.log.writer_start import WriterProcess

    write(McapLog(tmp_path / "thread.mcap", META, blocking=True), ticks(40))
    ahead = WriterProcess()
    write(ProcessLog(tmp_path / "ahead.mcap", META, process=ahead), ticks(40))
    assert ahead.proc.returncode == 0
    assert (tmp_path / "thread.mcap").read_bytes() == (tmp_path / "ahead.mcap").read_bytes()
    unused = WriterProcess()
    unused.close()  # it sees its socket end before any file was named: nothing is made
    assert unused.proc.returncode == 0 and sorted(p.name for p in tmp_path.iterdir()) == [
        "ahead.mcap", "thread.mcap"]


@pytest.mark.parametrize("fails", [False, True])
def test_a_session_starts_its_writer_before_its_world_and_leaves_none_behind(
        tmp_path, monkeypatch, fails):
    """The writer's interpreter starts before the simulated world is built (it overlaps the
    set-up), writes the recording, and ends with the session, even one whose set-up fails."""
    from hgtool import session
    from hgtool.log.writer_start import WriterProcess
    from hgtool.rig import Rig

    started: list[WriterProcess] = []

    class Watched(WriterProcess):
        def __init__(self) -> None:
            super().__init__()
            started.append(self)

    def world(*args, **kwargs):
        assert len(started) == 1 and started[0].proc.poll() is None  # already starting
        if fails:
            raise RuntimeError("a world that cannot be built")
        return built(*args, **kwargs)

    built = session.SimWorld
    monkeypatch.setattr(session, "WriterProcess", Watched)
    monkeypatch.setattr(session, "SimWorld", world)
    opts = session.RecordOptions(out=tmp_path / "r.mcap", trials=1, seed=1, command="test",
                                 view=False)
    if fails:
        with pytest.raises(RuntimeError, match="cannot be built"):
            session.Session(Rig(), opts).run()
        assert not (tmp_path / "r.mcap").exists()
    else:
        assert session.Session(Rig(), opts).run().fault is None
        assert read_recording(tmp_path / "r.mcap").complete
    assert len(started) == 1 and started[0].proc.returncode == 0


def test_record_starts_its_writer_before_it_imports_the_session_and_writes_through_it(tmp_path):
    """``hgtool record --sim`` starts the writer's interpreter before it imports the
    session's modules (the two import side by side), the session writes through that one
    and starts none of its own, and it has ended when the command returns."""
    code = """if True:
        import sys
        from hgtool.log import writer_start
        made = []
        class Watched(writer_start.WriterProcess):
            def __init__(self):
                made.append(("hgtool.session" in sys.modules, "numpy" in sys.modules))
                super().__init__()
                made.append(self)
        writer_start.WriterProcess = Watched
        from hgtool import cli
        sys.argv = ["hgtool", "record", "--sim", "--trials", "1", "--out", sys.argv[1]]
        try:
            cli.main()
        except SystemExit as exc:
            assert not exc.code, exc.code
        assert made[0] == (False, False) and len(made) == 2, made
        assert made[1].proc.returncode == 0
        print("ok")
    """
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "r.mcap")],
                         capture_output=True, text=True, timeout=120)
    assert out.stdout.strip().endswith("ok"), out.stderr
    assert read_recording(tmp_path / "r.mcap").complete


def test_a_writer_started_ahead_for_a_run_written_on_a_thread_is_closed_at_once(tmp_path):
    from hgtool import session
    from hgtool.log.writer_start import WriterProcess
    from hgtool.rig import Rig

    opts = session.RecordOptions(out=tmp_path / "r.mcap", trials=1, seed=1, command="test",
                                 view=False, writer_process=False)
    with WriterProcess() as ahead:
        run = session.Session(Rig(), opts, writer=ahead)
        assert run.run().fault is None
        assert ahead.proc.returncode == 0  # ended before the session did, unused
    assert read_recording(tmp_path / "r.mcap").complete


def test_started_ahead_is_none_when_not_wanted_or_when_no_interpreter_starts(monkeypatch):
    from hgtool.log import writer_start

    with writer_start.started_ahead(False) as writer:
        assert writer is None

    def refuse(*args, **kwargs):
        raise OSError(2, "No such file or directory")

    monkeypatch.setattr(writer_start.subprocess, "Popen", refuse)
    with writer_start.started_ahead(True) as writer:
        assert writer is None
