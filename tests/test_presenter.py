"""Which devices a session uses, and a session with a person at a (scripted) real stick."""

from pathlib import Path

import pytest

from hgtool.devices import device_sources
from hgtool.drivers.base import JoystickState
from hgtool.errors import BadInput
from hgtool.log.reader import read_recording
from hgtool.presenter import HumanPresenter, SessionEnded
from hgtool.rig import JoystickCfg, PlaceCfg, Rig, load_rig
from hgtool.rig_file import RIGS
from hgtool.session import RecordOptions, Session

PIONEER = load_rig(RIGS / "pioneer-sidewinder.toml")


def opts(**kw) -> RecordOptions:
    return RecordOptions(out=Path("x.mcap"), **kw)


class TestDeviceSources:
    def test_sim_simulates_what_the_command_line_does_not_name(self):
        assert device_sources(PIONEER, opts(sim=True)) == {"camera": "sim", "joystick": "sim",
                                                           "arm": "sim"}
        assert device_sources(Rig(), opts(sim=True, arm_port="/dev/pts/3", arm_protocol="ssc32")
                              )["arm"] == "ssc32"

    def test_without_sim_the_rig_files_devices(self):
        assert device_sources(PIONEER, opts(sim=False)) == {
            "camera": "/dev/video0", "joystick": "auto", "arm": "p2os"}
        assert device_sources(PIONEER, opts(sim=False, camera="clip.avi"))["camera"] == "clip.avi"

    def test_inconsistent_choices_are_bad_input(self):
        with pytest.raises(BadInput, match="simulated person"):
            device_sources(Rig(), opts(sim=True, camera="clip.avi"))
        with pytest.raises(BadInput, match="--arm-protocol"):
            device_sources(Rig(), opts(sim=True, arm_port="/dev/pts/3"))


def scripted_wait(states):
    """A stand-in for the session's idle loop: feeds stick states until done."""
    seen = []

    def wait(done):
        for s in states:
            seen.append(s)
            if done(s):
                return
        raise AssertionError("never started")

    return wait, seen


class TestHumanStage:
    cfg = JoystickCfg()
    place = PlaceCfg(x_m=0.3, y_m=0.05)

    def test_a_button_held_from_before_does_not_start_the_trial(self):
        said = []
        stage = HumanPresenter(self.cfg, said.append, enter=lambda: False)
        held, free = JoystickState(buttons=("BTN_TRIGGER",)), JoystickState()
        wait, seen = scripted_wait([held, held, free, held])
        stage.prepare(0, 3, 1, self.place, wait)
        assert len(seen) == 4  # released, then pressed again
        assert said == ["trial 1/3: put the object at place 2 (x 0.300 m, y 0.050 m); press "
                        "BTN_TRIGGER or Enter to start"]

    def test_enter_starts_and_end_button_ends(self):
        stage = HumanPresenter(self.cfg, lambda s: None, enter=lambda: True)
        wait, seen = scripted_wait([JoystickState()])
        stage.prepare(0, 1, 0, self.place, wait)
        assert len(seen) == 1
        stage = HumanPresenter(self.cfg, lambda s: None, enter=lambda: False)
        wait, _ = scripted_wait([JoystickState(buttons=("BTN_BASE",))])
        with pytest.raises(SessionEnded):
            stage.prepare(0, 1, 0, self.place, wait)

    def test_a_person_is_told_each_phase_of_a_grasp(self):
        said = []
        stage = HumanPresenter(self.cfg, said.append, grip_label="BTN_TOP")
        for event in ("centered", "pushed", "grasped", "missed", "dropped", "lifted"):
            stage.tell(event)
        assert len(said) == 5  # lifted ends the trial: its end is said elsewhere
        assert said[0].startswith("centred: bring it between the jaws") and "BTN_TOP" in said[0]
        assert said[2] == "gripped: lift it (throttle up) and hold it"
        assert said[3] == "missed: BTN_TOP to open, rise, and try again"

    def test_buttons_during_a_trial(self):
        stage = HumanPresenter(self.cfg, lambda s: None)
        assert stage.during(JoystickState()) is None
        assert stage.during(JoystickState(buttons=("BTN_THUMB",))) == "abort"
        assert stage.during(JoystickState(buttons=("BTN_BASE",))) == "end"


def test_a_session_with_a_person_at_a_real_stick(tmp_path, monkeypatch):
    """Simulated camera and arm, a real stick driver (on a scripted fake device): the person
    starts trial 1, aborts it, starts trial 2, and ends the session."""
    pytest.importorskip("evdev")
    from evdev import ecodes as ec
    from test_evdev_haptics import ScriptedStick

    from hgtool.clock import VirtualClock

    stick = ScriptedStick({3: [(ec.BTN_TRIGGER, 1)], 4: [(ec.BTN_TRIGGER, 0)],
                           20: [(ec.BTN_THUMB, 1)], 21: [(ec.BTN_THUMB, 0)],
                           40: [(ec.BTN_TRIGGER, 1)], 41: [(ec.BTN_TRIGGER, 0)],
                           60: [(ec.BTN_BASE, 1)]})
    monkeypatch.setattr("hgtool.drivers.evdev_haptics.find_device", lambda spec: stick)
    monkeypatch.setattr("hgtool.session.WallClock", VirtualClock)  # no need to wait in a test
    said = []
    out = tmp_path / "r.mcap"
    session = Session(Rig(), RecordOptions(out=out, trials=3, sim=True, joystick="/dev/input/event7",
                                           say=said.append, command="test", view=False))
    result = session.run()
    assert result.fault is None  # the person ended it: not a failure
    assert [t.outcome for t in result.trials] == ["abort", "abort"]
    events = [(m.data["trial"], m.data["event"]) for m in read_recording(out).topic("/trial")]
    assert events == [(0, "start"), (0, "abort"), (1, "start"), (1, "abort")]
    assert said[0].startswith("trial 1/3: the object is in place")
    assert stick.erased == [0]  # the effect was stopped and erased at the end


def test_fftest_turns_answers_into_signs():
    from hgtool.drivers.fftest import run_fftest, signs_from_answers

    assert signs_from_answers("r", "f") == (1.0, 1.0)
    assert signs_from_answers("l", "b") == (-1.0, -1.0)
    with pytest.raises(ValueError, match="hand is on the grip"):
        signs_from_answers("n", "f")
    with pytest.raises(ValueError, match="swapped"):
        signs_from_answers("f", "r")
    played = []
    answers = iter(["l", "f"])
    signs = run_fftest(lambda fx, fy, s: played.append((fx, fy, s)), lambda q: next(answers),
                       0.5, 1.0)
    assert played == [(0.5, 0.0, 1.0), (0.0, 0.5, 1.0)] and signs == (-1.0, 1.0)


@pytest.mark.parametrize("arm", ["sim", "p2os"])
def test_a_real_camera_session_reports_its_status(tmp_path, monkeypatch, arm):
    """A camera driver (here a video file) with a person at a real stick, and the status
    line the command shows: the session reports without asking the camera for anything
    that only the simulated one has. With ``p2os``, every device goes through its real
    driver: the arm is the pty-simulated controller behind the P2OS driver."""
    pytest.importorskip("evdev")
    import cv2
    import numpy as np
    from evdev import ecodes as ec
    from test_evdev_haptics import ScriptedStick

    from hgtool.clock import VirtualClock

    clip = tmp_path / "clip.avi"
    video = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 30, (320, 240))
    for i in range(300):
        frame = np.full((240, 320, 3), 150, np.uint8)
        cv2.circle(frame, (100 + i % 100, 120), 10, (40, 70, 225), -1)
        video.write(frame)
    video.release()

    # the person starts a trial at the third read of the stick, ends the session at the 30th
    stick = ScriptedStick({3: [(ec.BTN_TRIGGER, 1)], 30: [(ec.BTN_BASE, 1)]})
    monkeypatch.setattr("hgtool.drivers.evdev_haptics.find_device", lambda spec: stick)
    monkeypatch.setattr("hgtool.session.WallClock", VirtualClock)
    statuses = []
    rig, controller = Rig(), None
    if arm == "p2os":
        from test_p2os import fast_rig

        from hgtool.sim.pty_arm import P2OSController

        rig = fast_rig()
        controller = P2OSController(rig, init_s=0.05).start()
    try:
        session = Session(rig, RecordOptions(
            out=tmp_path / "r.mcap", trials=2, sim=True, camera=str(clip),
            joystick="/dev/input/event7", arm_port=controller.path if controller else None,
            arm_protocol="p2os" if controller else None, say=lambda s: None, command="test",
            view=False), status=statuses.append)
        result = session.run()
    finally:
        if controller is not None:
            controller.stop()
    assert result.fault is None, result.fault
    assert statuses and statuses[-1].trial == 1 and statuses[-1].elapsed_s >= 0
    rec = read_recording(tmp_path / "r.mcap")
    assert rec.complete and rec.topic("/trial")[0].data["event"] == "start"
    if controller is not None:  # the arm really was driven through its protocol
        from hgtool.drivers import p2os_protocol as p2

        sent = list(p2.PacketReader().feed(bytes(controller.received)))
        assert bytes([p2.ARM_INFO]) in sent and bytes([p2.ARM_POWER, 0x3B, 1, 0]) in sent
