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
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

from hgtool.guidance.vision import paper_marks

log = logging.getLogger(__name__)

BOUNDARY = "hgtoolframe"
YELLOW, GREEN, CYAN, WHITE = (26, 217, 255), (51, 230, 26), (255, 200, 0), (255, 255, 255)

PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>hgtool: live view</title>
<style>
 body { background:#111; color:#ddd; font:14px system-ui, sans-serif; margin:16px; }
 #view { width:640px; image-rendering:pixelated; border:1px solid #333; display:block; }
 #state { margin-top:8px; font-size:16px; }
</style></head>
<body>
<img id="view" src="/stream.mjpg" alt="camera">
<div id="state">connecting…</div>
<script>
async function poll() {
  try {
    const s = await (await fetch('/state.json', {cache: 'no-store'})).json();
    document.getElementById('state').textContent =
      `trial ${s.trial}/${s.trials}  place ${s.place}  ` +
      `${s.guided ? 'guided' : 'unguided'}  ${s.phase}  ${s.elapsed_s.toFixed(1)} s`;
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
                 fps: float = 30.0, quality: int = 80) -> None:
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
        self._stop = threading.Event()
        view = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, fmt: str, *args: Any) -> None:
                log.debug("view: " + fmt, *args)

            def do_GET(self) -> None:
                path = self.path.split("?")[0]
                if path == "/":
                    self._send(200, "text/html; charset=utf-8", PAGE.encode())
                elif path == "/state.json":
                    self._send(200, "application/json", json.dumps(view._state).encode())
                elif path == "/frame.jpg":
                    with view._watching():
                        view._new.set()  # draw the newest frame now, not at the next tick
                        jpeg = view.wait_jpeg(-1, 2.0)
                    self._send(200, "image/jpeg", jpeg[1]) if jpeg else self._send(503, "text/plain", b"")
                elif path == "/stream.mjpg":
                    self.stream()
                else:
                    self._send(404, "text/plain", b"not found")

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
                    except (BrokenPipeError, ConnectionResetError):
                        pass  # the viewer left

        self.server = ThreadingHTTPServer((host, port), Handler)
        self.server.daemon_threads = True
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
            if self.viewers <= 0 or self._latest is None:
                continue
            frame, target, force, stick = self._latest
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
