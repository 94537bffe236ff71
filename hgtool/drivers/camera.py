"""Cameras through OpenCV: a USB webcam (V4L2), or a video file for repeatable runs.

A live camera is read on its own thread, which keeps only the newest frame with its
capture time: the loop always gets the latest view, never a queue of old ones. Frames the
loop never took are counted as dropped; frames identical to the one before (some webcams
repeat frames in low light) as repeated. No new frame for ``timeout_s`` is a camera fault.

A video file is read frame by frame in order, each stamped at the file's frame rate on
the loop's clock: the same file gives the same run.

Either way the loop gets frames of the rig file's size, on which the camera's intrinsics
and every setting in pixels rest (the centre area, the force per pixel): a camera or file
that gives another size of the same shape is scaled to it; another shape is refused.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from hgtool.clock import Clock
from hgtool.drivers.base import Device, Frame
from hgtool.errors import BadInput, CameraFault

log = logging.getLogger(__name__)


def is_device(source: str) -> bool:
    return source.isdigit() or source.startswith("/dev/video")


def open_camera(source: str, width: int, height: int, fps: float, timeout_s: float,
                clock: Clock) -> LiveCamera | VideoFileCamera:
    if is_device(source):
        return LiveCamera(source, width, height, fps, timeout_s, clock)
    return VideoFileCamera(Path(source), clock, (width, height))


def must_scale(cap: cv2.VideoCapture, want: tuple[int, int], source: str) -> bool:
    """Whether the frames of ``cap`` are to be scaled to ``want``, the rig file's size; a
    different shape (aspect ratio) cannot be, and is refused (``cap`` is then released)."""
    got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) or want[0],
           int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) or want[1])
    if got == want:
        return False
    (gw, gh), (ww, wh) = got, want
    if abs(gw * wh - gh * ww) > 0.01 * gw * wh:
        cap.release()
        raise BadInput(f"camera {source}: gives {gw}x{gh}, not the rig file's {ww}x{wh}, and "
                       "not of that shape: set camera.width and camera.height to a size it gives")
    log.warning("camera %s gives %dx%d: its frames are scaled to the rig file's %dx%d",
                source, gw, gh, ww, wh)
    return True


def resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


class LiveCamera(Device):
    def __init__(self, source: str, width: int, height: int, fps: float, timeout_s: float,
                 clock: Clock) -> None:
        self.source, self.timeout_s, self.clock = source, timeout_s, clock
        index: int | str = int(source) if source.isdigit() else source
        self.cap = cv2.VideoCapture(index, cv2.CAP_V4L2)
        if not self.cap.isOpened():
            raise CameraFault(f"camera: cannot open {source}")
        self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.cap.set(cv2.CAP_PROP_FPS, fps)
        self.scale = must_scale(self.cap, (width, height), source)
        self.width, self.height = width, height  # what read() gives
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._taken = -1  # seq of the last frame the loop took
        self._seq = -1
        self._dropped = 0
        self.repeated = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._capture, name="camera", daemon=True)
        self._thread.start()

    def _capture(self) -> None:
        previous: np.ndarray | None = None
        while not self._stop.is_set():
            ok, image = self.cap.read()
            t_ns = round(self.clock.now() * 1e9)
            if not ok:
                self.error = f"camera: {self.source} stopped delivering frames"
                with self._cond:
                    self._cond.notify_all()
                time.sleep(0.01)
                continue
            self.error = None  # it delivers again: a later silence is not this failure
            if previous is not None and image.shape == previous.shape and \
                    np.array_equal(image, previous):
                self.repeated += 1
            previous = image
            if self.scale:  # on this thread: the loop gets the frame ready
                image = resized(image, (self.width, self.height))
            with self._cond:
                if self._latest is not None and self._latest.seq != self._taken:
                    self._dropped += 1  # replaced before the loop took it
                self._seq += 1
                self._latest = Frame(image, t_ns, self._seq)
                self._cond.notify_all()

    def read(self) -> Frame:
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            while self._latest is None or self._latest.seq == self._taken:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CameraFault(self.error or
                                   f"camera: no frame from {self.source} for {self.timeout_s:.1f} s")
                self._cond.wait(left)
            frame = self._latest
            self._taken = frame.seq
        return frame

    @property
    def dropped_frames(self) -> int:
        return self._dropped

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.cap.release()


class VideoFileCamera(Device):
    def __init__(self, path: Path, clock: Clock, size: tuple[int, int] | None = None) -> None:
        """``size``: the rig file's frame size (default: the file's own)."""
        if not path.is_file():
            raise BadInput(f"{path}: no such video file (--camera takes a device index, "
                           "/dev/videoN or a video file)")
        self.path, self.clock = path, clock
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise BadInput(f"{path}: OpenCV cannot read this video file")
        self.fps = self.cap.get(cv2.CAP_PROP_FPS) or 30.0
        self.scale = size is not None and must_scale(self.cap, size, str(path))
        self.width, self.height = size if size is not None else (
            int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self.t0_ns = round(clock.now() * 1e9)
        self.seq = -1
        self.repeated = 0

    def read(self) -> Frame:
        ok, image = self.cap.read()
        if not ok:
            raise CameraFault(f"camera: the video {self.path} ended after {self.seq + 1} frames")
        if self.scale:
            image = resized(image, (self.width, self.height))
        self.seq += 1
        t_ns = self.t0_ns + round(self.seq * 1e9 / self.fps)
        self.clock.sleep_until(t_ns / 1e9)
        return Frame(image, t_ns, self.seq)

    @property
    def dropped_frames(self) -> int:
        return 0

    def close(self) -> None:
        self.cap.release()
