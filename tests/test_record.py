"""A short simulated recording, end to end: what the file holds, and how a session ends."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import tomllib
from conftest import one_line_exit_2, run_cli
from mcap.reader import make_reader

from hgtool.log.reader import read_recording
from hgtool.log.schemas import TOPICS
from hgtool.rig import Rig
from hgtool.session import RecordOptions, Session
from hgtool.sim.devices import SimArm, SimCamera, SimHaptics


def record(path: Path, trials: int = 3, seed: int = 1, **kw) -> tuple:
    rig = kw.pop("rig", Rig())
    opts = RecordOptions(out=path, trials=trials, seed=seed, command="hgtool test", **kw)
    session = Session(rig, opts)
    return session, session.run()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "r.mcap"
    _session, result = record(path, trials=3, guidance="alternate")
    return path, result


def test_every_trial_centres_with_guidance(tmp_path):
    _, result = record(tmp_path / "r.mcap", trials=5, seed=3)
    assert result.fault is None
    assert [t.centered for t in result.trials] == [True] * 5
    assert all(0 < t.time_ms < 10_000 for t in result.trials)


@pytest.mark.parametrize("settle_s", [0.0, 0.5])
def test_a_centred_trial_goes_on_while_the_person_comes_to_rest(tmp_path, settle_s):
    rig = Rig().model_copy(update={"trials": Rig().trials.model_copy(update={"settle_s": settle_s})})
    _, result = record(tmp_path / "r.mcap", trials=2, seed=3, rig=rig)
    rec = read_recording(tmp_path / "r.mcap")
    period = 1 / rig.camera.fps
    for (start, end), trial in zip(rec.trial_spans(), result.trials, strict=True):
        assert trial.centered and end.data["elapsed_ms"] == pytest.approx(trial.time_ms, abs=1e-3)
        # centred once the stay lasted hold_s; the trial ends settle_s after that
        span = (end.log_time - start.log_time) / 1e9
        assert span == pytest.approx(trial.time_ms / 1000 + rig.trials.hold_s + settle_s,
                                     abs=1.5 * period)


def test_the_plain_mcap_reader_opens_it(recorded):
    path, result = recorded
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: reader_schema(summary, c) for c in summary.channels.values()}
        counts = {summary.channels[k].topic: v
                  for k, v in summary.statistics.channel_message_counts.items()}
    # every channel with a message, under its schema (one with none is not in the file)
    assert topics == {t: s for t, s in TOPICS.items() if t not in ("/log", "/replay/prediction")}
    assert counts["/camera/image"] == counts["/vision/target"] == result.frames
    assert counts["/guidance/force"] == result.frames + 1  # and the zeroed force at the end
    for topic in ("/joystick/state", "/arm/command", "/arm/state", "/tf", "/scene",
                  "/loop/timing", "/sim/truth", "/camera/annotations"):
        assert counts[topic] == result.frames


def test_an_image_message_is_the_json_a_foxglove_compressed_image_is():
    """The writer builds the image's JSON around its base64 text: the same bytes as the
    dict through json.dumps, and the JPEG the frame is."""
    import base64

    import cv2

    from hgtool.log.jpeg import JpegEncoder
    from hgtool.log.writer import Image, encode

    frame = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    data = encode(1_234_567_890_123, Image(frame), JpegEncoder())
    msg = json.loads(data)
    assert set(msg) == {"timestamp", "frame_id", "data", "format"}
    assert msg["timestamp"] == {"sec": 1234, "nsec": 567_890_123} and msg["format"] == "jpeg"
    assert data == json.dumps(msg, separators=(",", ":")).encode()
    seen = cv2.imdecode(np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert seen.shape == frame.shape


def reader_schema(summary, channel) -> str:
    schema = summary.schemas[channel.schema_id]
    assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
    json.loads(schema.data)
    return schema.name


def test_contents(recorded):
    path, result = recorded
    rec = read_recording(path)
    assert rec.complete
    meta = rec.metadata["hgtool"]
    assert meta["seed"] == "1" and meta["command"] == "hgtool test"
    assert tomllib.loads(meta["config"])["guidance"]["sigma"] == 0.5
    # log times: the frames' capture times, 30 fps, in ns since the epoch
    images = rec.topic("/camera/image")
    stamps = [m.log_time for m in images]
    assert stamps == sorted(stamps) and stamps[0] > 1_600_000_000 * 10**9
    assert stamps[1] - stamps[0] in (33_333_333, 33_333_334)
    assert images[0].data["format"] == "jpeg" and len(images[0].data["data"]) > 1000
    events = [(m.data["trial"], m.data["event"], m.data["guidance"]) for m in rec.topic("/trial")]
    assert events == [(0, "start", True), (0, "centered", True), (1, "start", False),
                      (1, "centered", False), (2, "start", True), (2, "centered", True)]
    elapsed = [m.data["elapsed_ms"] for m in rec.topic("/trial") if m.data["event"] == "centered"]
    assert elapsed == pytest.approx([t.time_ms for t in result.trials], abs=0.01)
    target = rec.topic("/vision/target")[0].data
    assert target["detected"] and target["category"] in ("far", "near", "too_close")
    force = rec.topic("/guidance/force")
    assert any(abs(m.data["fx"]) > 0 for m in force)
    cmd = rec.topic("/arm/command")[0].data
    assert [j["name"] for j in cmd["joints"]] == ["j1", "j2", "j3", "j4", "j5", "gripper"]
    tf = rec.topic("/tf")[0].data["transforms"]
    assert [t["child_frame_id"] for t in tf] == ["link1", "link2", "link3", "link4", "gripper",
                                                "camera"]
    # virtual time: the frame's number only; the measured stages stay in memory
    assert rec.topic("/loop/timing")[0].data == {"frame_seq": 0}
    assert set(result.stages_us) == {"capture", "detect", "guidance", "force_write",
                                     "joystick_read", "arm_write", "log", "view"}
    ann = rec.topic("/camera/annotations")[0].data["points"]
    assert [a["type"] for a in ann] == [2, 4]  # '□' then '+'
    arrows = [m.data["entities"][0]["arrows"] for m in rec.topic("/scene")]
    assert any(arrows) and all(e == [] or e[0]["shaft_length"] > 0 for e in arrows)
    truth = rec.topic("/sim/truth")[0].data
    assert truth["object"][2] == pytest.approx(-0.39)


def test_no_guidance_force_without_guidance(recorded):
    path, _ = recorded
    rec = read_recording(path)
    starts = [m.log_time for m in rec.topic("/trial") if m.data["event"] == "start"]
    ends = [m.log_time for m in rec.topic("/trial") if m.data["event"] == "centered"]
    unguided = [m for m in rec.topic("/guidance/force") if starts[1] <= m.log_time <= ends[1]]
    assert unguided and all(m.data["fx"] == 0 and m.data["fy"] == 0 for m in unguided)


def test_same_seed_same_trials(tmp_path):
    _, a = record(tmp_path / "a.mcap", seed=5)
    _, b = record(tmp_path / "b.mcap", seed=5)
    _, c = record(tmp_path / "c.mcap", seed=6)
    assert [(t.time_ms, t.centered) for t in a.trials] == [(t.time_ms, t.centered) for t in b.trials]
    assert a.frames == b.frames
    ra, rb = read_recording(tmp_path / "a.mcap"), read_recording(tmp_path / "b.mcap")
    cmds = [m.data["joints"] for m in ra.topic("/arm/command")]
    assert cmds == [m.data["joints"] for m in rb.topic("/arm/command")]
    assert [t.time_ms for t in a.trials] != [t.time_ms for t in c.trials]


def test_cli_json(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    code, stdout, err = run_cli(["record", "--sim", "--trials", "2", "--places", "7",
                                 "--seed", "2", "--out", str(out), "--json"], capsys)
    assert code == 0, err
    data = json.loads(stdout)
    assert set(data) >= {"out", "frames", "dropped_frames", "duration_s", "trials"}
    assert data["out"] == str(out) and data["dropped_frames"] == 0
    assert [set(t) for t in data["trials"]] == [{"index", "place", "guidance", "centered",
                                                "time_ms", "reach_ms"}] * 2
    assert all(t["reach_ms"] <= t["time_ms"] for t in data["trials"] if t["centered"])
    assert "per-tick work p50" in err  # the summary goes to stderr


def test_never_overwrites_a_recording(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    out.write_bytes(b"precious")
    err = one_line_exit_2(["record", "--sim", "--trials", "1", "--out", str(out)], capsys)
    assert "already exists" in err
    assert out.read_bytes() == b"precious"


def _fail_at(monkeypatch, cls, method: str, after: int, exc: BaseException):
    original = getattr(cls, method)
    calls = {"n": 0}

    def failing(self, *a, **k):
        calls["n"] += 1
        if calls["n"] > after:
            raise exc
        return original(self, *a, **k)

    monkeypatch.setattr(cls, method, failing)


@pytest.mark.parametrize("exc", [RuntimeError("camera exploded"), KeyboardInterrupt()])
def test_any_failure_ends_safely_with_a_valid_file(tmp_path, monkeypatch, exc):
    forces = []
    real_set = SimHaptics.set_force
    monkeypatch.setattr(SimHaptics, "set_force",
                        lambda self, fx, fy: (forces.append((fx, fy)), real_set(self, fx, fy)))
    calls = []
    for name in ("hold", "close"):
        real = getattr(SimArm, name)
        monkeypatch.setattr(SimArm, name, lambda self, _r=real, _n=name: (calls.append(_n), _r(self)))
    _fail_at(monkeypatch, SimCamera, "read", 30, exc)  # 1 s into the first trial
    session, result = record(tmp_path / "r.mcap", trials=3)
    assert result.fault is not None
    assert forces[-1] == (0.0, 0.0)  # the last force sent was zero
    assert session.world.force == (0.0, 0.0)
    assert calls == ["hold", "close"]  # the arm holds, then parks (the default at_exit)
    assert session.arm.ending == "park"
    assert session.world.servos.ticks != [s.target for s in session.world.servos.servos]
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete  # finished with summary and footer
    events = [m.data["event"] for m in rec.topic("/trial")]
    assert events[-1] == "abort"
    assert any("session aborted" in m.data["message"] for m in rec.topic("/log"))
    assert result.trials[-1].outcome == "abort" and math.isnan(result.trials[-1].time_ms)


def test_cli_reports_a_fault_in_one_line_and_exits_1(tmp_path, monkeypatch, capsys):
    _fail_at(monkeypatch, SimCamera, "read", 10, RuntimeError("camera exploded"))
    out = tmp_path / "r.mcap"
    code, _, err = run_cli(["record", "--sim", "--trials", "1", "--out", str(out)], capsys)
    assert code == 1
    last = err.strip().splitlines()[-1]
    assert last.startswith("hgtool: error: unexpected error: RuntimeError: camera exploded")
    assert "was closed and is readable" in last
    assert read_recording(out).complete


def test_dropped_frames_are_counted_and_logged(tmp_path, monkeypatch):
    """A loop that falls a few frames behind (in wall time) loses those frames and says so."""
    from hgtool.clock import VirtualClock

    real_read = SimCamera.read
    calls = {"n": 0}

    def slow_read(self):
        calls["n"] += 1
        if calls["n"] == 20:  # the loop stalls for 0.21 s once
            assert isinstance(self.clock, VirtualClock)
            self.clock.sleep_until(self.clock.now() + 0.21)
        return real_read(self)

    monkeypatch.setattr(SimCamera, "read", slow_read)
    _, result = record(tmp_path / "r.mcap", trials=1)
    assert result.dropped_frames == 5  # 6.3 frame periods late: 5 lost, the newest kept
    rec = read_recording(tmp_path / "r.mcap")
    assert [m.data["message"] for m in rec.topic("/log")] == ["dropped 5 frame(s)"]
    seqs = [m.data["frame_seq"] for m in rec.topic("/loop/timing")]
    assert len(seqs) == result.frames and seqs[-1] == result.frames - 1 + 5


def test_a_busy_view_port_leaves_no_file(tmp_path, capsys):
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        out = tmp_path / "r.mcap"
        err = one_line_exit_2(["record", "--sim", "--view", "--view-port", str(port),
                               "--trials", "1", "--out", str(out)], capsys)
    assert "cannot serve the live view" in err
    assert not out.exists()


def test_a_second_ctrl_c_during_shutdown_still_closes_the_recording(tmp_path, monkeypatch):
    calls = {"n": 0}

    def impatient(self):
        calls["n"] += 1
        raise KeyboardInterrupt  # the person presses Ctrl-C again while hgtool is stopping

    _fail_at(monkeypatch, SimCamera, "read", 30, KeyboardInterrupt())
    monkeypatch.setattr(SimHaptics, "close", impatient)
    with pytest.raises(KeyboardInterrupt):
        record(tmp_path / "r.mcap", trials=2)
    assert calls["n"] == 1
    assert read_recording(tmp_path / "r.mcap").complete  # closed all the same


def test_the_zeroed_force_is_logged_after_the_tick_a_ctrl_c_cut_short(tmp_path, monkeypatch):
    """The Ctrl-C comes once a tick is logged, at a frame whose exact ns lies past the
    float clock's ``round(t * 1e9)`` (epoch seconds step by 238 ns): the zeroed force still
    sorts after that tick's force, so a reader's last force is the zero."""
    from hgtool.loop import Loop

    real_tick = Loop.tick
    cut: list[int] = []

    def tick(self):
        done = real_tick(self)
        if self.ticks > 30 and round(done.frame.t * 1e9) < done.frame.t_ns:
            cut.append(done.frame.t_ns)
            raise KeyboardInterrupt
        return done

    monkeypatch.setattr(Loop, "tick", tick)
    _, result = record(tmp_path / "r.mcap", trials=2)
    assert result.fault == "interrupted (Ctrl-C)" and len(cut) == 1
    forces = read_recording(tmp_path / "r.mcap").topic("/guidance/force")
    assert forces[-2].log_time == cut[0]
    assert forces[-1].log_time >= cut[0]
    assert (forces[-1].data["fx"], forces[-1].data["fy"]) == (0.0, 0.0)


def test_command_noise_disturbs_the_arm_not_the_log(tmp_path):
    from hgtool.loop import Disturbance

    d1, d2 = Disturbance(1.0, 3), Disturbance(1.0, 3)
    a = np.array([d1(1 / 30) for _ in range(3000)])
    assert np.array_equal(a, np.array([d2(1 / 30) for _ in range(3000)]))  # seeded
    assert np.degrees(a.std(axis=0)) == pytest.approx([1.0] * 5, rel=0.25)  # its std, per joint
    _, plain = record(tmp_path / "a.mcap", trials=2, seed=4)
    _, noisy = record(tmp_path / "b.mcap", trials=2, seed=4, command_noise_deg=1.0)
    assert noisy.fault is None and len(noisy.trials) == 2
    rec = read_recording(tmp_path / "b.mcap")
    start = rec.topic("/trial")[0].log_time
    cmd = {m.log_time: m.data["joints"][0]["position"] for m in rec.topic("/arm/command")}
    state = {m.log_time: m.data["joints"][0]["position"] for m in rec.topic("/arm/state")}
    gaps = [abs(state[t] - cmd[t]) for t in cmd if t > start + 5e8]
    # the arm is off the person's commands by about the noise (servo steps aside)
    assert np.degrees(np.median(gaps)) > 0.3
    assert [t.time_ms for t in plain.trials] != [t.time_ms for t in noisy.trials]


def test_the_log_is_held_with_with(tmp_path):
    import hgtool

    path = tmp_path / "r.mcap"
    with hgtool.McapLog(path, {"a": "b"}, blocking=True) as log:
        log.put([("/log", 1, {"timestamp": {"sec": 0, "nsec": 1}, "level": 2, "message": "hi",
                              "name": "t", "file": "", "line": 0})])
    rec = hgtool.read_recording(path)
    assert rec.complete and rec.topic("/log")[0].data["message"] == "hi"


def test_a_seed_makes_the_same_file_byte_for_byte(tmp_path):
    """Virtual time starts at the same instant, chunks close by log time, and the
    computer's timings stay out of the file: two simulated runs of one seed are one file."""
    from hgtool.rig import Rig
    from hgtool.session import RecordOptions, Session

    files = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        out = tmp_path / name / "r.mcap"
        Session(Rig(), RecordOptions(out=out, trials=3, seed=4, command="hgtool record",
                                     view=False, say=lambda s: None)).run()
        files.append(out.read_bytes())
    assert len(files[0]) > 500_000 and files[0] == files[1]
    assert read_recording(tmp_path / "a" / "r.mcap").complete


def test_the_cli_runs_opencv_on_one_thread_unless_the_user_says_otherwise(monkeypatch, capsys):
    """OpenCV's worker pool costs the simulation more than it gives a frame (docs/loop.md);
    the writer process inherits the setting; a user's own setting stands."""
    import os

    monkeypatch.delenv("OPENCV_FOR_THREADS_NUM", raising=False)
    assert run_cli(["--version"], capsys)[0] == 0
    assert os.environ["OPENCV_FOR_THREADS_NUM"] == "1"
    monkeypatch.setenv("OPENCV_FOR_THREADS_NUM", "4")
    assert run_cli(["--version"], capsys)[0] == 0
    assert os.environ["OPENCV_FOR_THREADS_NUM"] == "4"
