"""The live view: a real `record --sim --realtime --view` read over HTTP, several viewers at
once, and a real browser's screenshot of the page."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import cv2
import numpy as np
import pytest

from hgtool.view import BOUNDARY


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "r.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "hgtool", "record", "--sim", "--realtime",
                             "--view", "--view-port", "0", "--trials", "20", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url = None
    deadline = time.monotonic() + 30
    while url is None and time.monotonic() < deadline:
        line = proc.stderr.readline()
        if "live view: " in line:
            url = line.split("live view: ")[1].strip()
    threading.Thread(target=proc.stderr.read, daemon=True).start()  # keep the pipe drained
    assert url, "the view never said where it is"
    yield url
    proc.terminate()
    proc.wait(timeout=10)


def read_stream(url: str, seconds: float) -> list[bytes]:
    """JPEGs from the MJPEG stream for ``seconds``."""
    frames, buf = [], b""
    with urllib.request.urlopen(url + "stream.mjpg", timeout=5) as r:
        assert r.headers["Content-Type"] == f"multipart/x-mixed-replace; boundary={BOUNDARY}"
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            buf += r.read1(65536)
            while True:
                start = buf.find(b"\xff\xd8")
                stop = buf.find(b"\xff\xd9", start + 2)
                if start < 0 or stop < 0:
                    break
                frames.append(buf[start : stop + 2])
                buf = buf[stop + 2 :]
    return frames


def yellowish(image: np.ndarray) -> int:
    b, g, r = (image[..., i].astype(int) for i in range(3))
    return int(np.sum((r > 190) & (g > 150) & (b < 140)))


def test_the_stream_arrives_at_the_camera_rate_with_the_overlay(served):
    assert served.startswith("http://127.0.0.1:")  # loopback unless told otherwise
    frames = read_stream(served, 2.0)
    # about the camera's 30 fps; never more (a loose bound: the machine may be busy)
    assert 20 <= len(frames) <= 64, len(frames)
    image = cv2.imdecode(np.frombuffer(frames[-1], np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (240, 320, 3)
    square = image[105:136, 145:176]  # the '□' (±10 px) around the centre (160, 120)
    assert yellowish(square) >= 20
    state = json.loads(urllib.request.urlopen(served + "state.json", timeout=5).read())
    assert set(state) == {"trial", "trials", "place", "guided", "phase", "elapsed_s", "operator",
                          "offset_px", "force"}
    assert state["operator"] is False  # nobody drives from the page
    assert state["trials"] == 20


def test_several_viewers_at_once(served):
    counts = [0, 0, 0]

    def watch(i: int) -> None:
        counts[i] = len(read_stream(served, 1.5))

    threads = [threading.Thread(target=watch, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(c >= 10 for c in counts), counts


def test_the_page(served):
    page = urllib.request.urlopen(served, timeout=5).read().decode()
    assert '<img id="view" src="/stream.mjpg"' in page


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Chromium (.ci/run installs it)")
def test_a_real_browser_shows_the_image_and_the_overlay(served, tmp_path):
    shot = tmp_path / "page.png"
    # its own session, its output to a file: on a timeout the whole browser (zygotes and all)
    # is killed, and no child left holding a pipe keeps the test waiting (a page that
    # streams forever can keep a busy headless Chromium from ever taking its screenshot)
    with open(tmp_path / "chromium.log", "wb") as log:
        browser = subprocess.Popen(
            ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
             "--window-size=700,560", "--virtual-time-budget=3000", "--timeout=20000",
             f"--screenshot={shot}", served],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            assert browser.wait(timeout=60) == 0, (tmp_path / "chromium.log").read_text()
        finally:
            if browser.poll() is None:
                os.killpg(browser.pid, signal.SIGKILL)
                browser.wait()
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[1] == 700
    view = image[16:496, 16:656]  # the <img>, 640 px wide at the page's margin
    assert yellowish(view) >= 50  # the '□' (scaled ×2)
    assert float(view.std()) > 10  # a camera image, not an empty box


@pytest.fixture
def view(monkeypatch):
    from types import SimpleNamespace

    from hgtool import view as view_module
    from hgtool.guidance.vision import Target

    monkeypatch.setattr(view_module, "CLIENT_TIMEOUT_S", 0.5)
    v = view_module.LiveView("127.0.0.1", 0, (160.0, 120.0), 10.0)
    frame = SimpleNamespace(image=np.zeros((240, 320, 3), np.uint8))
    stop = threading.Event()

    def ticks():  # a loop publishing at 30 Hz
        while not stop.wait(1 / 30):
            v.publish(SimpleNamespace(image=frame.image.copy()), Target(False), None, None,
                      {"trial": 1, "trials": 1, "place": 1, "guided": True, "phase": "x",
                       "elapsed_s": 0.0})

    t = threading.Thread(target=ticks, daemon=True)
    t.start()
    yield v
    stop.set()
    v.close()


def test_a_crowd_of_idle_connections_is_bounded_and_timed_out(view):
    import socket

    from hgtool.view import MAX_CLIENTS

    idle = [socket.create_connection(("127.0.0.1", view.port)) for _ in range(MAX_CLIENTS + 8)]
    try:
        time.sleep(0.3)
        assert view.server.turned_away >= 8  # the pool is full: the rest are told at once
        t0, state = time.monotonic(), None
        while state is None and time.monotonic() - t0 < 3.0:  # as a browser retries
            try:
                with urllib.request.urlopen(view.url + "state.json", timeout=5) as r:
                    state = json.loads(r.read())
            except urllib.error.HTTPError as exc:
                assert exc.code == 503
                time.sleep(0.1)
        assert state is not None and state["trial"] == 1  # the silent ones were dropped
    finally:
        for s in idle:
            s.close()


def test_a_viewer_that_leaves_is_not_an_error(view, capfd):
    import socket

    for _ in range(5):
        s = socket.create_connection(("127.0.0.1", view.port))
        s.sendall(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
        s.recv(100)
        s.close()  # gone mid-stream
    time.sleep(0.5)
    assert "Traceback" not in capfd.readouterr().err


def test_a_flood_of_still_requests_encodes_each_tick_once(view):
    with urllib.request.urlopen(view.url + "frame.jpg", timeout=5) as r:
        assert r.read()[:2] == b"\xff\xd8"
    t0, before = time.monotonic(), view.encoded
    for _ in range(60):
        with urllib.request.urlopen(view.url + "frame.jpg", timeout=5) as r:
            r.read()
    ticks = (time.monotonic() - t0) * 30
    assert view.encoded - before <= ticks + 2
