"""A person at the live view's page as the stick: the messages it takes, a stick let go
when they stop, and a whole trial driven over HTTP."""

import json
import threading
import time
import urllib.error
import urllib.request

import pytest

from hgtool.browser_stick import STALE_S, BrowserStick
from hgtool.errors import BadInput
from hgtool.rig import JoystickCfg, Rig


def test_messages_are_clipped_and_buttons_named():
    t = [0.0]
    stick = BrowserStick(JoystickCfg(), clock=lambda: t[0])
    stick.update({"x": 3.0, "y": -0.5, "buttons": ["start"]})
    s = stick.read()
    assert (s.x, s.y, s.buttons) == (1.0, -0.5, ("BTN_TRIGGER",))
    t[0] += STALE_S + 0.01  # the tab was closed: the stick is let go
    assert stick.read().x == 0.0 and stick.read().buttons == ()


@pytest.mark.parametrize("bad", [[], {"x": "left"}, {"x": float("nan")}, {"x": True},
                                 {"buttons": ["fire"]}, {"buttons": "start"},
                                 {"buttons": ["start"] * 9}])
def test_bad_messages_are_refused(bad):
    with pytest.raises(BadInput):
        BrowserStick(JoystickCfg()).update(bad)


def post(url: str, body: bytes) -> int:
    req = urllib.request.Request(url + "stick", data=body, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code
    except (urllib.error.URLError, ConnectionError):
        return -1  # the session has ended and closed the view


def test_a_person_drives_the_simulated_rig_from_the_page(tmp_path):
    from hgtool.log.reader import read_recording
    from hgtool.session import RecordOptions, Session

    rig = Rig()
    rig = rig.model_copy(update={"trials": rig.trials.model_copy(update={"timeout_s": 1.0})})
    opts = RecordOptions(out=tmp_path / "r.mcap", trials=1, seed=1, command="test",
                         joystick="browser", view_port=0, say=lambda s: None)
    session = Session(rig, opts)
    result = {}
    runner = threading.Thread(target=lambda: result.update(r=session.run()), daemon=True)
    runner.start()
    deadline = time.monotonic() + 10
    while session.view is None and time.monotonic() < deadline:
        time.sleep(0.02)
    url = session.view.url
    with urllib.request.urlopen(url + "state.json", timeout=5) as r:
        assert json.loads(r.read())["operator"] is True
    assert post(url, b"not json") == 400
    assert post(url, b"x" * 5000) == 413
    # the stick at rest, press start, let go, then push right until the trial's 1 s is up
    for msg in [{}] * 3 + [{"buttons": ["start"]}] * 3 + [{}] * 2 + [{"x": 0.5}] * 40 + \
            [{"buttons": ["end"]}] * 20:
        if not runner.is_alive():
            break
        post(url, json.dumps(msg).encode())
        time.sleep(0.05)
    runner.join(timeout=20)
    assert not runner.is_alive()
    rec = read_recording(tmp_path / "r.mcap")
    assert next(m.data["event"] for m in rec.topic("/trial")) == "start"
    assert any(m.data["x"] == 0.5 for m in rec.topic("/joystick/state"))  # the page's stick
    assert result["r"].fault is None
