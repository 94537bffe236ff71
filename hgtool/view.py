"""The operator's live view in the browser: what the eye-in-hand camera sees, with the
paper's marks ('+' at the object sized by it, '□' the centre area), the guidance force as an
arrow, the stick's position, and the trial, place, guidance and timer.

It never slows the loop: the loop only hands over references to its latest tick
(:meth:`LiveView.publish`, a few µs). The view's own thread draws and encodes a JPEG only
while someone is watching, at most once per frame, and every viewer gets the newest JPEG
(a viewer that falls behind skips frames; nothing queues). Standard library HTTP server,
loopback only unless told otherwise; the stream is MJPEG (``multipart/x-mixed-replace``),
which every browser shows in an ``<img>``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import sys
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import TYPE_CHECKING, Any, cast

import cv2
import numpy as np

from hgtool.errors import BadInput
from hgtool.guidance.vision import paper_marks

if TYPE_CHECKING:
    from hgtool.browser_stick import BrowserStick

log = logging.getLogger(__name__)

MAX_CLIENTS = 16  # connections served at once; more are turned away at once (503)
CLIENT_TIMEOUT_S = 5.0  # a client that sends nothing, or reads nothing, this long is dropped
HEADER_DEADLINE_S = 3.0  # a request not complete by then is dropped (a trickle is no excuse)
ACCEPT_RATE_HZ, ACCEPT_BURST = 60.0, 30  # new connections taken per second: a viewer needs ~5,
# a browser operator ~25 (the stick 20 times a second)
MAX_POST_BYTES = 1024  # a stick message is ~60 bytes
DISCONNECTS = (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, TimeoutError)


class BoundedServer(ThreadingHTTPServer):
    """ThreadingHTTPServer with a bounded pool: at most ``MAX_CLIENTS`` handler threads, so
    that a crowd of slow or hostile clients cannot take the CPU from the loop; a client
    that leaves is not an error (nothing is printed into the operator's terminal)."""

    daemon_threads = True
    request_queue_size = 64

    def __init__(self, address: tuple[str, int], handler: type[BaseHTTPRequestHandler],
                 max_clients: int = MAX_CLIENTS) -> None:
        self._slots = threading.BoundedSemaphore(max_clients)
        self.turned_away = 0
        self._tokens, self._refilled = float(ACCEPT_BURST), time.monotonic()
        # connections whose request is not yet read: socket → when it was accepted
        self._pending: dict[Any, float] = {}
        self._pending_lock = threading.Lock()
        super().__init__(address, handler)
        threading.Thread(target=self._reap, name="view-reaper", daemon=True).start()

    def _throttle(self) -> None:
        """A token bucket on the accept thread: a flood waits in the kernel's backlog,
        costing the loop's process nothing, instead of being parsed in Python."""
        now = time.monotonic()
        self._tokens = min(ACCEPT_BURST, self._tokens + (now - self._refilled) * ACCEPT_RATE_HZ)
        self._refilled = now
        if self._tokens < 1.0:
            time.sleep((1.0 - self._tokens) / ACCEPT_RATE_HZ)
            self._tokens, self._refilled = 1.0, time.monotonic()
        self._tokens -= 1.0

    def _reap(self) -> None:
        """Drop connections that have not sent a whole request by the deadline."""
        while True:
            time.sleep(0.25)
            late = time.monotonic() - HEADER_DEADLINE_S
            with self._pending_lock:
                gone = [r for r, t in self._pending.items() if t < late]
                for r in gone:
                    del self._pending[r]
            for r in gone:
                with contextlib.suppress(OSError):
                    r.shutdown(socket.SHUT_RDWR)

    def request_read(self, request: Any) -> None:
        """The handler has the whole request: no more deadline."""
        with self._pending_lock:
            self._pending.pop(request, None)

    def process_request(self, request: Any, client_address: Any) -> None:
        self._throttle()
        if not self._slots.acquire(blocking=False):
            self.turned_away += 1
            with contextlib.suppress(OSError):
                request.settimeout(0.2)
                request.sendall(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\n"
                                b"Retry-After: 1\r\n\r\n")
            self.shutdown_request(request)
            return
        with self._pending_lock:
            self._pending[request] = time.monotonic()
        try:
            super().process_request(request, client_address)
        except BaseException:
            self.request_read(request)
            self._slots.release()
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.request_read(request)
            self._slots.release()

    def handle_error(self, request: Any, client_address: Any) -> None:
        log.debug("view: client %s: %s", client_address, sys.exc_info()[1])

BOUNDARY = "hgtoolframe"
YELLOW, GREEN, CYAN, WHITE = (26, 217, 255), (51, 230, 26), (255, 200, 0), (255, 255, 255)

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>hgtool: live view</title>
<style>
 body { background:#111; color:#ddd; font:14px system-ui, sans-serif; margin:16px; }
 #view { width:640px; image-rendering:pixelated; border:1px solid #333; display:block; }
 #state { margin-top:8px; font-size:16px; }
 #pad { position:relative; width:64px; height:64px; border:1px solid #888; margin-top:8px; }
 #dot { position:absolute; width:10px; height:10px; border-radius:5px; background:#fff;
        left:27px; top:27px; }
</style></head>
<body>
<img id="view" src="/stream.mjpg" alt="camera">
<div id="state">connecting…</div>
<div id="stick"></div>
<div id="pad" hidden><div id="dot"></div></div>
<script>
// A browser operator (hgtool record --operator browser): the keyboard or a gamepad is the
// stick, sent 20 times a second; nothing is sent unless the session asked for it.
const keys = new Set();
addEventListener('keydown', e => {
  keys.add(e.key.toLowerCase());
  if (e.key.startsWith('Arrow') || e.key === ' ') e.preventDefault();
});
addEventListener('keyup', e => keys.delete(e.key.toLowerCase()));
addEventListener('blur', () => keys.clear());
function stick() {
  let x = 0, y = 0, twist = 0, throttle = 0; const buttons = [];
  if (keys.has('arrowleft') || keys.has('a')) x -= 0.6;
  if (keys.has('arrowright') || keys.has('d')) x += 0.6;
  if (keys.has('arrowup') || keys.has('w')) y += 0.6;
  if (keys.has('arrowdown') || keys.has('s')) y -= 0.6;
  if (keys.has('r')) throttle += 0.6;  // --task grasp: up and down, turn the jaws, grip
  if (keys.has('f')) throttle -= 0.6;
  if (keys.has('z')) twist -= 0.6;
  if (keys.has('c')) twist += 0.6;
  if (keys.has('g')) buttons.push('grip');
  if (keys.has(' ')) buttons.push('start');
  if (keys.has('x')) buttons.push('abort');
  if (keys.has('q')) buttons.push('end');
  for (const pad of (navigator.getGamepads ? navigator.getGamepads() : [])) {
    if (!pad) continue;
    if (Math.abs(pad.axes[0]) > 0.05) x = pad.axes[0];
    if (Math.abs(pad.axes[1]) > 0.05) y = -pad.axes[1];
    if (pad.buttons[0] && pad.buttons[0].pressed) buttons.push('start');
    if (pad.buttons[1] && pad.buttons[1].pressed) buttons.push('abort');
    if (pad.buttons[2] && pad.buttons[2].pressed) buttons.push('grip');
    if (pad.axes.length > 3) {
      if (Math.abs(pad.axes[2]) > 0.05) twist = pad.axes[2];
      if (Math.abs(pad.axes[3]) > 0.05) throttle = -pad.axes[3];
    }
  }
  return {x, y, twist, throttle, buttons};
}
let operating = false;
async function send() {
  const s = stick();
  document.getElementById('stick').textContent =
    `stick x ${s.x.toFixed(2)}  y ${s.y.toFixed(2)}  ${s.buttons.join(' ')}  ` +
    '(arrows or WASD; space: start, X: abort, Q: end; grasp: R/F up/down, Z/C turn, G grip; ' +
    'or a gamepad)';
  const dot = document.getElementById('dot');  // the deflection, seen from above
  dot.style.left = `${27 + 27 * s.x}px`; dot.style.top = `${27 - 27 * s.y}px`;
  try { await fetch('/stick', {method: 'POST', body: JSON.stringify(s)}); } catch (e) {}
  setTimeout(send, 50);
}
async function poll() {
  try {
    const s = await (await fetch('/state.json', {cache: 'no-store'})).json();
    if (s.operator && !operating) {
      operating = true; document.getElementById('pad').hidden = false; send();
    }
    const f = s.force ? `  force ${s.force[0].toFixed(2)}, ${s.force[1].toFixed(2)}` : '';
    document.getElementById('state').textContent =
      `trial ${s.trial}/${s.trials}  place ${s.place}  ` +
      `${s.guided ? 'guided' : 'unguided'}  ${s.phase}  ${s.elapsed_s.toFixed(1)} s${f}`;
  } catch (e) {}
  setTimeout(poll, 250);
}
poll();
</script>
</body></html>
"""


def draw_overlay(image: np.ndarray, target: Any, force: Any, stick: Any, center: tuple[float, float],
                 half_side: float, caption: str) -> np.ndarray:
    """A copy of the frame with the paper's marks, the force arrow, the stick and a caption."""
    out = image.copy()
    cx, cy = center
    s = 16  # coordinates in 1/16 px: the drawing calls' 4 bits of sub-pixel precision
    p = lambda x, y: (round(x * s), round(y * s))  # noqa: E731
    box, strokes = paper_marks(center, half_side, target)
    cv2.rectangle(out, p(*box[0]), p(*box[2]), YELLOW, 1, cv2.LINE_AA, 4)
    for a, b in strokes:
        cv2.line(out, p(*a), p(*b), GREEN, 2, cv2.LINE_AA, 4)
    if force is not None and (force.fx or force.fy):
        length = 0.25 * min(image.shape[:2])  # full force: a quarter of the image
        tip = (cx + force.fx * length, cy - force.fy * length)  # stick forward = image up
        cv2.arrowedLine(out, p(cx, cy), p(*tip), CYAN, 2, cv2.LINE_AA, 4, 0.25)
    h, w = image.shape[:2]
    side = max(24, h // 6)
    x0, y0 = w - side - 6, h - side - 6  # the stick, seen from above, bottom right
    cv2.rectangle(out, (x0, y0), (x0 + side, y0 + side), WHITE, 1)
    if stick is not None:
        sx, sy = x0 + side / 2 * (1 + stick.x), y0 + side / 2 * (1 - stick.y)
        cv2.circle(out, p(sx, sy), 3 * s, WHITE, -1, cv2.LINE_AA, 4)
    cv2.putText(out, caption, (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, WHITE, 1, cv2.LINE_AA)
    return out


class LiveView:
    def __init__(self, host: str, port: int, center: tuple[float, float], half_side: float,
                 fps: float = 30.0, quality: int = 80, stick: BrowserStick | None = None) -> None:
        """``stick``: a browser operator's stick, fed by the page's POST /stick."""
        self.stick = stick
        self.center, self.half_side, self.period, self.quality = center, half_side, 1.0 / fps, quality
        self._latest: tuple[Any, ...] | None = None
        self._state: dict[str, Any] = {"trial": 0, "trials": 0, "place": 0, "guided": False,
                                       "phase": "starting", "elapsed_s": 0.0}
        self._new = threading.Event()
        self._cond = threading.Condition()
        self._jpeg: tuple[int, bytes] = (-1, b"")
        self.viewers = 0  # changed only through _watching: handler threads come and go at once
        self._viewers_lock = threading.Lock()
        self.encoded = 0
        self._encoded_tick: tuple[Any, ...] | None = None
        self._stop = threading.Event()
        view = self

        class Handler(BaseHTTPRequestHandler):
            timeout = CLIENT_TIMEOUT_S  # the socket's: a silent or stalled client goes

            def log_message(self, fmt: str, *args: Any) -> None:
                log.debug("view: " + fmt, *args)

            def do_GET(self) -> None:
                cast(BoundedServer, self.server).request_read(self.request)
                path = self.path.split("?")[0]
                if path == "/":
                    self._send(200, "text/html; charset=utf-8", PAGE.encode())
                elif path == "/state.json":
                    state = {**view._state, "operator": view.stick is not None}
                    self._send(200, "application/json", json.dumps(state).encode())
                elif path == "/frame.jpg":
                    with view._watching():
                        view._new.set()  # draw the newest frame now, not at the next tick
                        jpeg = view.wait_jpeg(-1, 2.0)
                    self._send(200, "image/jpeg", jpeg[1]) if jpeg else self._send(503, "text/plain", b"")
                elif path == "/stream.mjpg":
                    self.stream()
                else:
                    self._send(404, "text/plain", b"not found")

            def do_POST(self) -> None:
                server = cast(BoundedServer, self.server)
                server.request_read(self.request)
                if self.path.split("?")[0] != "/stick" or view.stick is None:
                    self._send(404, "text/plain", b"not found")
                    return
                try:
                    size = int(self.headers.get("Content-Length", "0"))
                except ValueError:
                    size = -1
                if not 0 < size <= MAX_POST_BYTES:
                    self._send(413 if size > MAX_POST_BYTES else 400, "text/plain", b"")
                    return
                try:
                    view.stick.update(json.loads(self.rfile.read(size)))
                except (ValueError, BadInput) as exc:
                    self._send(400, "text/plain", str(exc).encode()[:200])
                    return
                self._send(204, "text/plain", b"")

            def _send(self, code: int, kind: str, body: bytes) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def stream(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                seq = -1
                with view._watching():
                    try:
                        while not view._stop.is_set():
                            got = view.wait_jpeg(seq, 1.0)
                            if got is None:
                                continue
                            seq, jpeg = got
                            self.wfile.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                                             f"Content-Length: {len(jpeg)}\r\n\r\n".encode())
                            self.wfile.write(jpeg + b"\r\n")
                    except DISCONNECTS:
                        pass  # the viewer left, or stopped reading

        self.server = BoundedServer((host, port), Handler)
        self.host, self.port = host, self.server.server_address[1]
        self._threads = [threading.Thread(target=self.server.serve_forever, name="view-http", daemon=True),
                         threading.Thread(target=self._encode, name="view-encode", daemon=True)]
        for t in self._threads:
            t.start()

    @contextlib.contextmanager
    def _watching(self) -> Iterator[None]:
        """Counts a viewer in for the duration (handler threads change the count at once)."""
        with self._viewers_lock:
            self.viewers += 1
        try:
            yield
        finally:
            with self._viewers_lock:
                self.viewers -= 1

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def publish(self, frame: Any, target: Any, force: Any, stick: Any, state: dict[str, Any]) -> None:
        """From the loop, once a tick: references only."""
        self._latest = (frame, target, force, stick)
        self._state = state
        if self.viewers > 0:  # waking the encoder costs the loop a thread switch: only if watched
            self._new.set()

    def wait_jpeg(self, after: int, timeout: float) -> tuple[int, bytes] | None:
        """The newest JPEG once it is newer than ``after`` (None on timeout)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._jpeg[0] <= after:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(left)
            return self._jpeg

    def _encode(self) -> None:
        seq = 0
        while not self._stop.is_set():
            if not self._new.wait(0.5):
                continue
            self._new.clear()
            latest = self._latest
            if self.viewers <= 0 or latest is None or latest is self._encoded_tick:
                continue  # nobody watching, or this tick is already encoded
            self._encoded_tick = latest
            frame, target, force, stick = latest
            st = self._state
            caption = (f"trial {st['trial']}/{st['trials']}  place {st['place']}  "
                       f"{'guided' if st['guided'] else 'unguided'}  {st['elapsed_s']:.1f} s")
            image = draw_overlay(frame.image, target, force, stick, self.center, self.half_side,
                                 caption)
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if ok:
                seq += 1
                self.encoded += 1
                with self._cond:
                    self._jpeg = (seq, jpeg.tobytes())
                    self._cond.notify_all()

    def close(self) -> None:
        self._stop.set()
        self._new.set()
        with self._cond:
            self._cond.notify_all()
        self.server.shutdown()
        self.server.server_close()
