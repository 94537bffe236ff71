"""A person at the live view's page as the stick: the messages it takes, a stick let go
when they stop, and a whole trial driven over HTTP."""

import json
import shutil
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
    stick.update({"twist": -0.6, "throttle": 2.0, "buttons": ["grip"]})  # --task grasp's keys
    s = stick.read()
    assert (s.twist, s.throttle, s.buttons) == (-0.6, 1.0, ("BTN_TOP",))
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


def browser_session(tmp_path, timeout_s: float, seed: int):
    """One trial on the simulated rig with the page as the stick, running on a thread, its
    live view up: (session, thread, {"r": its result once done})."""
    from hgtool.session import RecordOptions, Session

    rig = Rig()
    rig = rig.model_copy(update={"trials": rig.trials.model_copy(update={"timeout_s": timeout_s})})
    opts = RecordOptions(out=tmp_path / "r.mcap", trials=1, seed=seed, command="test",
                         joystick="browser", view_port=0, say=lambda s: None)
    session = Session(rig, opts)
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(r=session.run()), daemon=True)
    runner.start()
    deadline = time.monotonic() + 10
    while session.view is None and time.monotonic() < deadline:
        time.sleep(0.02)
    return session, runner, result


def test_a_person_drives_the_simulated_rig_from_the_page(tmp_path):
    from hgtool.log.reader import read_recording

    session, runner, result = browser_session(tmp_path, timeout_s=1.0, seed=1)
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


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Chromium (.ci/run installs it)")
def test_a_person_at_headless_chromium_centres_the_object_with_the_arrow_keys(tmp_path):
    """The whole way a laptop user goes: the live view's page in a real browser, key
    presses on it (as a person's fingers), the page's own script turning them into the
    stick, the simulated rig moving, the object centred. The "person" here looks at the
    offset the page shows and taps the arrow key toward it."""
    sync_api = pytest.importorskip("playwright.sync_api")
    from hgtool.log.reader import read_recording

    session, runner, result = browser_session(tmp_path, timeout_s=30.0, seed=2)
    url = session.view.url

    def state() -> dict:
        try:
            with urllib.request.urlopen(url + "state.json", timeout=5) as r:
                return json.loads(r.read())
        except OSError:  # turned away for a moment (the page's own requests come first)
            return {"phase": "", "offset_px": None}

    deflections = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=shutil.which("chromium"),
                                     args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page()
            page.goto(url)
            page.wait_for_selector("#pad", state="visible", timeout=10_000)  # an operator
            page.keyboard.down(" ")  # space: start the trial
            time.sleep(0.3)
            page.keyboard.up(" ")
            end = time.monotonic() + 40
            while runner.is_alive() and time.monotonic() < end:
                s = state()
                if s["phase"] != "centring" or s["offset_px"] is None:
                    time.sleep(0.1)
                    continue
                u, v = s["offset_px"]
                if max(abs(u), abs(v)) <= 5:
                    time.sleep(0.2)  # inside the '□': hands off, let it count
                    continue
                # the object right of centre: push right (the camera follows it)
                key = (("ArrowRight" if u > 0 else "ArrowLeft") if abs(u) >= abs(v) else
                       ("ArrowDown" if v > 0 else "ArrowUp"))
                page.keyboard.down(key)
                time.sleep(min(0.4, 0.06 + 0.004 * max(abs(u), abs(v))))
                deflections.append(page.eval_on_selector("#dot", "e => e.style.left + e.style.top"))
                page.keyboard.up(key)
                time.sleep(0.25)  # see what it did
            if runner.is_alive():
                page.keyboard.down("q")  # Q: end the session
                time.sleep(0.5)
                page.keyboard.up("q")
        finally:
            browser.close()
    runner.join(timeout=20)
    assert not runner.is_alive()
    assert result["r"].fault is None
    assert result["r"].trials[0].centered  # centred by a person at a browser
    assert any(d != "27px27px" for d in deflections)  # the page showed the deflection
    rec = read_recording(tmp_path / "r.mcap")
    xs = {round(m.data["x"], 2) for m in rec.topic("/joystick/state")}
    ys = {round(m.data["y"], 2) for m in rec.topic("/joystick/state")}
    assert {0.6, -0.6} & (xs | ys)  # the page's keyboard stick drove the rig
