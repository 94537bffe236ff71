"""Camera frames handed from one process to another through a ring of shared-memory
slots: the loop's process places each frame in the next slot (:class:`FrameRing`), the
writer's reads it from there (:class:`RingReader`), and only the slot's number crosses the
socket. A frame drawn over one of a bank of frames the writer holds (the simulated
camera's) is placed by the box drawn, all that changes from frame to frame. Whoever places
the frames says when the reader has read up to where (:attr:`FrameRing.read`), so that no
slot is written again before it is read.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from multiprocessing import resource_tracker
from multiprocessing.shared_memory import SharedMemory

import numpy as np

from hgtool.pinhole import Box

log = logging.getLogger(__name__)

RING = 64  # frame slots; the loop learns what was read far more often (every DRAIN_TICKS)


class FrameRing:
    """Camera frames handed to the writer through ``RING`` slots of shared memory, made
    when the first frame (or one of another size) comes. ``sync``: wait until the writer
    has read every frame placed (it sets :attr:`read`); ``announce``: tell the writer of a
    new ring (its name, the frames' shape)."""

    def __init__(self, sync: Callable[[], None],
                 announce: Callable[[str, tuple[int, ...]], None]) -> None:
        self._sync, self._announce = sync, announce
        self._shm: SharedMemory | None = None
        self._ring: np.ndarray | None = None
        self.placed = 0  # frames placed so far
        self.read = 0  # of which the writer has read
        self._off = False  # no shared memory to be had: frames go through the socket

    def place(self, bgr: np.ndarray, box: Box | None = None) -> int | None:
        """The slot ``bgr`` is now in, or None if it is not a frame for the ring; with
        ``box`` (x0, y0, x1, y1) only that part of it (the reader has the rest)."""
        if bgr.ndim != 3 or bgr.dtype != np.uint8 or self._off:
            return None
        if self._ring is None or self._ring.shape[1:] != bgr.shape:
            try:
                self._new(bgr.shape)
            except OSError as exc:  # shared memory counts toward a file-size limit (ulimit -f)
                log.info("frames go through the socket: no shared memory for them (%s)", exc)
                self._off = True
                return None
        if self.placed - self.read >= RING:  # the next slot may be unread: let the writer catch up
            self._sync()
        assert self._ring is not None
        k = self.placed % RING
        if box is None:
            self._ring[k] = bgr
        else:
            x0, y0, x1, y1 = box
            self._ring[k, y0:y1, x0:x1] = bgr[y0:y1, x0:x1]
        self.placed += 1
        return k

    def _new(self, shape: tuple[int, ...]) -> None:
        if self._shm is not None:
            self._sync()  # the writer has read every slot of the old ring: it can go
            self.close()
        self._shm = SharedMemory(create=True, size=RING * int(np.prod(shape)))
        self._ring = np.ndarray((RING, *shape), np.uint8, buffer=self._shm.buf)
        self._announce(self._shm.name, shape)

    def close(self) -> None:
        if self._shm is not None:
            self._ring = None
            self._shm.close()
            self._shm.unlink()
            self._shm = None


class RingReader:
    """The other end: the ring called ``name`` (made by a :class:`FrameRing`) of frames of
    ``shape``."""

    def __init__(self, name: str, shape: tuple[int, ...]) -> None:
        self._shm = SharedMemory(name=name)
        # the placing process made it and unlinks it; this one's resource tracker would
        # unlink it too when this process ends (and warn of a "leak")
        resource_tracker.unregister(self._shm._name, "shared_memory")  # type: ignore[attr-defined]
        self._ring: np.ndarray | None = np.ndarray((RING, *shape), np.uint8, buffer=self._shm.buf)

    def frame(self, slot: int, base: np.ndarray | None = None,
              box: Box = (0, 0, 0, 0)) -> np.ndarray:
        """A copy of the frame in ``slot`` (the slot is written again later); or, for a
        frame placed by its ``box``, ``base`` with that part of the slot over it."""
        assert self._ring is not None
        if base is None:
            return self._ring[slot].copy()
        x0, y0, x1, y1 = box
        frame = base.copy()
        frame[y0:y1, x0:x1] = self._ring[slot, y0:y1, x0:x1]
        return frame

    def close(self) -> None:
        self._ring = None  # no view of the memory may outlive it
        self._shm.close()
