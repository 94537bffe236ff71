"""The evdev force-feedback driver against a fake device (there is no /dev/uinput here),
and against a real uinput device where one exists."""

import errno
import os
import time
from collections import deque
from types import SimpleNamespace

import pytest

evdev = pytest.importorskip("evdev")
from conftest import wait_for  # noqa: E402
from evdev import ecodes as ec  # noqa: E402

from hgtool.drivers.evdev_haptics import EvdevHaptics, force_to_effect  # noqa: E402
from hgtool.errors import RunFault  # noqa: E402
from hgtool.rig import JoystickCfg  # noqa: E402


class FakeStick:
    """What EvdevHaptics uses of an evdev.InputDevice, recording every call. Like
    python-evdev before 2.0, upload_effect does not write the id back."""

    path = "/dev/input/event7"
    name = "Microsoft SideWinder Force Feedback 2 Joystick"
    info = SimpleNamespace(vendor=0x045E, product=0x001B)

    def __init__(self):
        self.uploads, self.writes, self.erased = [], [], []
        self.events: deque = deque()
        self.next_id = 0
        self.gone = False

    def capabilities(self):
        return {ec.EV_ABS: [ec.ABS_X, ec.ABS_Y, ec.ABS_RZ, ec.ABS_THROTTLE],
                ec.EV_KEY: [ec.BTN_TRIGGER, ec.BTN_THUMB],
                ec.EV_FF: [ec.FF_CONSTANT, ec.FF_GAIN, ec.FF_AUTOCENTER]}

    def absinfo(self, code):
        if code in (ec.ABS_X, ec.ABS_Y):
            return evdev.AbsInfo(512, 0, 1023, 0, 16, 0)
        return evdev.AbsInfo(128, 0, 255, 0, 0, 0)

    def upload_effect(self, effect):
        if self.gone:
            raise OSError(errno.ENODEV, "No such device")
        c = effect.u.ff_constant_effect
        self.uploads.append({"type": effect.type, "id": effect.id, "direction": effect.direction,
                             "level": c.level, "length": effect.ff_replay.length})
        if effect.id == -1:
            self.next_id += 1
            return self.next_id - 1
        return effect.id

    def erase_effect(self, ff_id):
        self.erased.append(ff_id)

    def write(self, etype, code, value):
        if self.gone:
            raise OSError(errno.ENODEV, "No such device")
        self.writes.append((etype, code, value))

    def read_one(self):
        if self.gone:
            raise OSError(errno.ENODEV, "No such device")
        return self.events.popleft() if self.events else None

    closed = False

    def close(self):
        self.closed = True


class ScriptedStick(FakeStick):
    """A person's hand on the fake stick: at the n-th read() (one per frame), the button
    events ``script[n]`` arrive, as (code, value) pairs (1 pressed, 0 released)."""

    def __init__(self, script):
        super().__init__()
        self.script, self.reads, self.in_read = script, 0, False

    def read_one(self):
        if self.events:
            return self.events.popleft()
        if self.in_read:  # this read() has drained its events
            self.in_read = False
            return None
        self.in_read = True
        self.reads += 1
        self.events.extend(evdev.InputEvent(0, 0, ec.EV_KEY, code, value)
                           for code, value in self.script.get(self.reads, []))
        return self.read_one()


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def make(**cfg):
    dev, clock = FakeStick(), Clock()
    return EvdevHaptics(dev, JoystickCfg(**cfg), clock=clock), dev, clock


def test_direction_and_level_follow_the_kernels_convention():
    assert force_to_effect(0.0, -1.0) == (0x0000, 0x7FFF)  # down (toward the person)
    assert force_to_effect(-0.5, 0.0) == (0x4000, 16384)  # left
    assert force_to_effect(0.0, 0.25) == (0x8000, 8192)  # up (forward)
    assert force_to_effect(1.0, 0.0) == (0xC000, 0x7FFF)  # right
    assert force_to_effect(0.0, 0.0) == (0, 0)
    assert force_to_effect(3.0, 4.0)[1] == 0x7FFF  # capped at full strength


def test_start_sets_gain_and_autocenter_and_plays_one_effect():
    h, dev, _ = make(gain=0.5)
    try:
        assert dev.writes[:2] == [(ec.EV_FF, ec.FF_GAIN, 0x8000), (ec.EV_FF, ec.FF_AUTOCENTER, 0)]
        assert dev.uploads[0] == {"type": ec.FF_CONSTANT, "id": -1, "direction": 0, "level": 0,
                                  "length": 0xFFFF}
        assert dev.writes[2] == (ec.EV_FF, 0, 1)  # play the effect (id 0)
    finally:
        h.close()


def test_one_effect_updated_in_place():
    h, dev, clock = make()
    try:
        for k in range(50):
            clock.t += 0.05
            h.set_force(0.1 + 0.01 * k, 0.0)
        ids = {u["id"] for u in dev.uploads[1:]}
        assert ids == {0}  # the same effect every time: never a new allocation
        assert dev.next_id == 1
        assert all(u["type"] == ec.FF_CONSTANT for u in dev.uploads)
        assert dev.uploads[-1]["direction"] == 0xC000
        assert dev.uploads[-1]["level"] == round(0.59 * 0x7FFF)
    finally:
        h.close()


def test_signs_from_the_rig_file():
    h, dev, clock = make(force_signs=[-1.0, 1.0])
    try:
        clock.t += 1
        h.set_force(0.5, 0.0)
        assert dev.uploads[-1]["direction"] == 0x4000  # x flipped: pushes left
    finally:
        h.close()


def test_only_changes_are_sent_and_at_a_bounded_rate():
    h, dev, clock = make(max_update_hz=100.0)
    try:
        clock.t += 1
        h.set_force(0.3, 0.0)
        n = len(dev.uploads)
        h.set_force(0.3, 0.0)  # unchanged: nothing sent
        assert len(dev.uploads) == n
        clock.t += 0.001
        h.set_force(0.4, 0.0)  # changed, but 1 ms after the last update: held back
        assert len(dev.uploads) == n
        clock.t += 0.02
        assert wait_for(lambda: len(dev.uploads) == n + 1)  # sent once allowed
        assert dev.uploads[-1]["level"] == round(0.4 * 0x7FFF)
    finally:
        h.close()


def test_watchdog_zeroes_a_stale_force():
    h, dev, clock = make(watchdog_ms=100.0)
    try:
        clock.t += 1
        h.set_force(0.6, 0.2)
        assert dev.uploads[-1]["level"] > 0
        clock.t += 0.05
        time.sleep(0.03)
        assert dev.uploads[-1]["level"] > 0  # 50 ms: still fine
        clock.t += 0.06
        assert wait_for(lambda: dev.uploads[-1]["level"] == 0)  # 110 ms: zeroed
        assert dev.uploads[-1]["id"] == 0
    finally:
        h.close()


def test_stop_and_erase_at_exit():
    h, dev, _ = make()
    h.close()
    assert dev.writes[-2:] == [(ec.EV_FF, 0, 0), (ec.EV_FF, ec.FF_AUTOCENTER, 0xFFFF)]
    assert dev.erased == [0]
    h.close()  # twice is harmless
    assert dev.erased == [0]


def test_axes_and_buttons():
    h, dev, _ = make(axis_signs=[1.0, -1.0])
    try:
        ev = evdev.InputEvent
        dev.events.extend([ev(0, 0, ec.EV_ABS, ec.ABS_X, 1023), ev(0, 0, ec.EV_ABS, ec.ABS_Y, 0),
                           ev(0, 0, ec.EV_ABS, ec.ABS_THROTTLE, 255),
                           ev(0, 0, ec.EV_KEY, ec.BTN_TRIGGER, 1)])
        js = h.read()
        assert js.x == pytest.approx(1.0)
        assert js.y == pytest.approx(1.0)  # pushed forward (raw minimum), sign flipped
        assert js.throttle == pytest.approx(1.0)
        assert js.buttons == ("BTN_JOYSTICK", "BTN_TRIGGER")  # both of evdev's names
        dev.events.extend([ev(0, 0, ec.EV_ABS, ec.ABS_X, 520), ev(0, 0, ec.EV_KEY, ec.BTN_TRIGGER, 0)])
        js = h.read()
        assert js.x == 0.0  # inside absinfo's flat
        assert js.buttons == ()
    finally:
        h.close()


def test_unplugged_is_a_fault():
    h, dev, _ = make()
    dev.gone = True
    with pytest.raises(RunFault, match="unplugged"):
        h.read()
    with pytest.raises(RunFault):
        h.set_force(0.2, 0.0)
    h.close()  # must not raise: the kernel dropped the effect with the device


def test_a_device_without_a_stick_is_refused():
    dev = FakeStick()
    dev.capabilities = lambda: {ec.EV_KEY: [ec.KEY_A]}  # a keyboard
    with pytest.raises(RunFault, match="has no stick"):
        EvdevHaptics(dev, JoystickCfg())


@pytest.mark.skipif(not os.path.exists("/dev/uinput") or not os.access("/dev/uinput", os.W_OK),
                    reason="needs /dev/uinput")
def test_with_a_real_uinput_force_feedback_device():
    """A virtual FF stick: the kernel hands our uploads to this process to serve."""
    import threading

    caps = {ec.EV_ABS: [(ec.ABS_X, evdev.AbsInfo(0, -512, 511, 0, 8, 0)),
                        (ec.ABS_Y, evdev.AbsInfo(0, -512, 511, 0, 8, 0))],
            ec.EV_KEY: [ec.BTN_TRIGGER], ec.EV_FF: [ec.FF_CONSTANT, ec.FF_GAIN, ec.FF_AUTOCENTER]}
    ui = evdev.UInput(caps, name="hgtool test stick", max_effects=4)
    seen, stop = [], threading.Event()

    def serve():
        while not stop.is_set():
            event = ui.read_one()
            if event is None:
                time.sleep(0.001)
                continue
            if event.type == ec.EV_UINPUT and event.code == ec.UI_FF_UPLOAD:
                up = ui.begin_upload(event.value)
                up.retval = 0
                seen.append((up.effect.id, up.effect.u.ff_constant_effect.level))
                ui.end_upload(up)
            elif event.type == ec.EV_UINPUT and event.code == ec.UI_FF_ERASE:
                er = ui.begin_erase(event.value)
                er.retval = 0
                ui.end_erase(er)

    threading.Thread(target=serve, daemon=True).start()
    try:
        time.sleep(0.2)
        h = EvdevHaptics(evdev.InputDevice(ui.device.path), JoystickCfg())
        time.sleep(0.05)
        h.set_force(0.5, 0.0)
        time.sleep(0.05)
        h.close()
        assert len({i for i, _ in seen[1:]}) == 1  # one effect, updated in place
        assert seen[-1][1] == round(0.5 * 0x7FFF)
    finally:
        stop.set()
        ui.close()


def test_with_zeroes_the_force_and_closes_the_device():
    import hgtool

    dev = FakeStick()
    with hgtool.EvdevHaptics(dev, JoystickCfg()) as stick:
        stick.set_force(0.5, 0.0)
    assert dev.closed and dev.erased  # the effect erased, the device's descriptor closed


class FakePad(FakeStick):
    """An ordinary gamepad: two sticks and buttons, rumble motors, no directed force."""

    name = "Generic X-Box pad"
    info = SimpleNamespace(vendor=0x045E, product=0x028E)

    def capabilities(self):
        return {ec.EV_ABS: [ec.ABS_X, ec.ABS_Y], ec.EV_KEY: [ec.BTN_SOUTH, ec.BTN_EAST],
                ec.EV_FF: [ec.FF_RUMBLE, ec.FF_GAIN]}


class PlainPad(FakePad):
    def capabilities(self):
        return {ec.EV_ABS: [ec.ABS_X, ec.ABS_Y], ec.EV_KEY: [ec.BTN_SOUTH]}


def test_a_gamepad_rumbles_at_the_forces_magnitude():
    pad = FakePad()
    h = EvdevHaptics(pad, JoystickCfg(), clock=lambda: 0.0)
    assert h.rendering == "rumble"
    h.set_force(0.6, -0.8)  # magnitude 1.0: both motors full
    assert pad.uploads[-1]["type"] == ec.FF_RUMBLE
    h.close()
    assert pad.closed


def test_a_pad_without_motors_renders_nothing_but_still_drives():
    pad = PlainPad()
    h = EvdevHaptics(pad, JoystickCfg(), clock=lambda: 0.0)
    assert h.rendering == "none"
    h.set_force(0.5, 0.0)
    assert pad.uploads == [] and pad.writes == []  # nothing sent to a pad that cannot take it
    pad.events.append(SimpleNamespace(type=ec.EV_ABS, code=ec.ABS_X, value=1023))
    assert h.read().x == pytest.approx(1.0)
    h.close()


def test_auto_prefers_a_directed_force_then_rumble_then_any_stick(monkeypatch):
    from hgtool.drivers import evdev_haptics

    devices = {"/dev/input/event1": PlainPad(), "/dev/input/event2": FakePad()}
    monkeypatch.setattr(evdev, "list_devices", lambda: list(devices))
    monkeypatch.setattr(evdev, "InputDevice", lambda path: devices[path])
    assert evdev_haptics.find_device("auto") is devices["/dev/input/event2"]
    assert devices["/dev/input/event1"].closed  # the one not taken is closed
