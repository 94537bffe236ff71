"""Every fault ends the same way: force zero at once, the arm held then parked or stopped,
a complete recording with an abort event and a /log entry, one clear line, exit 1."""

import time

import pytest
from conftest import one_line_exit_2, run_cli
from test_p2os import fast_rig

from hgtool.drivers import p2os_protocol as p2
from hgtool.log.reader import read_recording
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session
from hgtool.sim.devices import SimHaptics
from hgtool.sim.faults import Faults
from hgtool.sim.pty_arm import P2OSController


def run(tmp_path, faults=(), rig=None, **kw):
    opts = RecordOptions(out=tmp_path / "r.mcap", trials=3, seed=2, command="test",
                         faults=tuple(faults), view=False, **kw)
    session = Session(rig or Rig(), opts)
    return session, session.run()


def assert_ended_safely(session, result, path, reason):
    assert result.fault is not None and reason in result.fault
    rec = read_recording(path)
    assert rec.complete  # summary and footer: the plain reader opens it
    events = [m.data["event"] for m in rec.topic("/trial")]
    # every trial that started has ended; one cut short by the fault ended as aborted
    assert events.count("start") == len(events) - events.count("start")
    assert events[-1] != "start"
    assert any(reason in m.data["message"] for m in rec.topic("/log"))
    forces = rec.topic("/guidance/force")
    assert (forces[-1].data["fx"], forces[-1].data["fy"]) == (0.0, 0.0)  # the file shows it
    return rec


def test_a_fault_mid_trial_aborts_it(tmp_path):
    _, result = run(tmp_path, ["camera@0.3s"])
    rec = read_recording(tmp_path / "r.mcap")
    assert [m.data["event"] for m in rec.topic("/trial")] == ["start", "abort"]
    assert "camera" in result.fault


def test_a_fault_before_the_first_trial_aborts_no_trial(tmp_path):
    # the stick is gone while the arm is still going home: no trial had begun
    _, result = run(tmp_path, ["joystick@0.0s"])
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete and "joystick" in result.fault
    assert rec.topic("/trial") == []
    assert any("session aborted" in m.data["message"] for m in rec.topic("/log"))


@pytest.mark.parametrize(("device", "reason"), [
    ("camera", "camera: no frame for 1.0 s"),
    ("arm", "arm: stopped answering"),
    ("joystick", "joystick: the force-feedback device is gone"),
])
def test_device_faults(tmp_path, monkeypatch, device, reason):
    calls = []
    real = SimHaptics.set_force

    def spy(self, fx, fy):
        calls.append((self.clock.now(), fx, fy))
        return real(self, fx, fy)

    monkeypatch.setattr(SimHaptics, "set_force", spy)
    session, result = run(tmp_path, [f"{device}@2.5s"])
    rec = assert_ended_safely(session, result, tmp_path / "r.mcap", reason)
    assert session.world.force == (0.0, 0.0)
    if device != "joystick":  # an unplugged stick takes its force with it
        t_zero, fx, fy = calls[-1]
        assert (fx, fy) == (0.0, 0.0)
        last_frame = rec.topic("/camera/image")[-1].log_time / 1e9
        timeout = 1.0 if device == "camera" else 0.0
        assert t_zero - last_frame - timeout <= 0.1  # zero within 100 ms of noticing
    arm_ending = session.arm.ending
    assert arm_ending == (None if device == "arm" else "park")


@pytest.mark.parametrize("writer_process", [True, False], ids=["writer-process", "writer-thread"])
def test_disk_full_still_leaves_a_complete_file(tmp_path, writer_process):
    session, result = run(tmp_path, ["disk@2s"], writer_process=writer_process)
    assert_ended_safely(session, result, tmp_path / "r.mcap", "No space left on device")
    assert not (tmp_path / ".r.mcap.hgtool-reserve").exists()  # the reserve went to the summary
    assert session.world.force == (0.0, 0.0) and session.arm.ending == "park"


def test_cli_fault_exits_1_with_one_line(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    code, _, err = run_cli(["record", "--sim", "--trials", "2", "--fault", "camera@1s",
                            "--out", str(out)], capsys)
    assert code == 1
    assert err.strip().splitlines()[-1] == ("hgtool: error: camera: no frame for 1.0 s; the "
                                            f"recording {out} was closed and is readable")


def test_bad_fault_spec(tmp_path, capsys):
    err = one_line_exit_2(["record", "--sim", "--fault", "toaster@1s", "--out",
                           str(tmp_path / "r.mcap")], capsys)
    assert "DEVICE@SECONDS" in err


def test_fault_parsing():
    assert Faults.parse(["camera@5s", "arm@3", "disk@0.5s"]).at == {"camera": 5.0, "arm": 3.0,
                                                                     "disk": 0.5}


class TestThroughTheRealDriver:
    """The P2OS driver over a pty: the port vanishes, or the arm stops answering."""

    def record(self, tmp_path, sim, after_s, fault):
        import threading

        def inject():
            time.sleep(after_s)
            fault(sim)

        threading.Thread(target=inject, daemon=True).start()
        return run(tmp_path, rig=fast_rig(), arm_port=sim.path, arm_protocol="p2os")

    def test_serial_port_vanishes(self, tmp_path):
        sim = P2OSController(fast_rig(), init_s=0.05).start()
        session, result = self.record(tmp_path, sim, 1.5, lambda s: s.stop())
        assert_ended_safely(session, result, tmp_path / "r.mcap", "arm: ")
        assert session.world.force == (0.0, 0.0)

    def test_arm_stops_answering(self, tmp_path):
        sim = P2OSController(fast_rig(), init_s=0.05).start()
        try:
            session, result = self.record(tmp_path, sim, 1.5,
                                          lambda s: setattr(s, "fault_silent", True))
            assert_ended_safely(session, result, tmp_path / "r.mcap", "no status")
        finally:
            sim.stop()

    def test_a_normal_session_parks_the_arm_at_the_end(self, tmp_path):
        sim = P2OSController(fast_rig(), init_s=0.05).start()
        try:
            _, result = run(tmp_path, rig=fast_rig(), arm_port=sim.path, arm_protocol="p2os")
            assert result.fault is None and all(t.centered for t in result.trials)
            sent = list(p2.PacketReader().feed(bytes(sim.received)))
            assert sent[-3:] == [bytes([p2.ARM_PARK]), bytes([p2.ARM_STATUS, 0x3B, 0, 0]),
                                 bytes([p2.CLOSE])]
        finally:
            sim.stop()
