"""Camera frames handed from one process to another through a ring of shared-memory
slots: the loop's process places each frame in the next slot (:class:`FrameRing`), the
writer's reads it from there (:class:`RingReader`), and only the slot's number crosses the
socket. A frame drawn over one of a bank of frames the writer holds (the simulated
camera's) is placed by the box drawn, all that changes from frame to frame. Whoever places
the frames says when the reader has read up to where (:attr:`FrameRing.read`), so that no
slot is written again before it is read.

The memory has no name: a file descriptor of an anonymous file (``memfd_create``; an
unlinked temporary file where there is none) crosses the socket itself, so nothing is left
behind however the two processes end, and neither needs multiprocessing's resource
tracker, a Python interpreter of its own that ``SharedMemory`` starts in each process.
"""

from __future__ import annotations

import logging
import mmap
import os
import socket
import tempfile
from collections.abc import Callable
from multiprocessing.connection import Connection

import numpy as np

from hgtool.pinhole import Box

log = logging.getLogger(__name__)

RING = 64  # frame slots; the loop learns what was read far more often (every DRAIN_TICKS)


def anonymous_memory(size: int) -> tuple[int, mmap.mmap]:
    """A file descriptor of ``size`` bytes of memory no other process can find by name,
    and this process's map of it. Raises OSError (a file-size limit counts here too)."""
    try:
        fd = os.memfd_create("hgtool-frames", os.MFD_CLOEXEC)
    except (AttributeError, OSError):  # none (macOS), or refused (a sandbox's seccomp):
        fd, name = tempfile.mkstemp(prefix="hgtool-frames-")  # a file nobody can open
        os.unlink(name)  # again, its pages in the page cache
    try:
        os.ftruncate(fd, size)
        return fd, mmap.mmap(fd, size)
    except BaseException:
        os.close(fd)
        raise


def send_fd(conn: Connection, fd: int) -> None:
    """Hand a file descriptor to the process at the other end of ``conn`` (a Unix socket),
    after a message that tells it to :func:`receive_fd`."""
    with socket.fromfd(conn.fileno(), socket.AF_UNIX, socket.SOCK_STREAM) as s:
        socket.send_fds(s, [b"f"], [fd])


def receive_fd(conn: Connection) -> int:
    """The file descriptor :func:`send_fd` sent. Raises EOFError if none came."""
    with socket.fromfd(conn.fileno(), socket.AF_UNIX, socket.SOCK_STREAM) as s:
        _, fds, _, _ = socket.recv_fds(s, 1, 1)
    if not fds:
        raise EOFError("no file descriptor came")
    return fds[0]


class FrameRing:
    """Camera frames handed to the writer through ``RING`` slots of shared memory, made
    when the first frame (or one of another size) comes. ``sync``: wait until the writer
    has read every frame placed (it sets :attr:`read`); ``announce``: hand the writer a
    new ring (its memory's file descriptor, the frames' shape)."""

    def __init__(self, sync: Callable[[], None],
                 announce: Callable[[int, tuple[int, ...]], None]) -> None:
        self._sync, self._announce = sync, announce
        self._map: mmap.mmap | None = None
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
        if self._map is not None:
            self._sync()  # the writer has read every slot of the old ring: it can go
            self.close()
        fd, self._map = anonymous_memory(RING * int(np.prod(shape)))
        try:
            self._ring = np.ndarray((RING, *shape), np.uint8, buffer=self._map)
            self._announce(fd, shape)
        finally:
            os.close(fd)  # the map holds the memory; the writer has its own descriptor

    def close(self) -> None:
        if self._map is not None:
            self._ring = None  # no view of the memory may outlive its map
            self._map.close()
            self._map = None


class RingReader:
    """The other end: the ring in the memory of file descriptor ``fd`` (a
    :class:`FrameRing`'s, which this closes) of frames of ``shape``."""

    def __init__(self, fd: int, shape: tuple[int, ...]) -> None:
        try:
            self._map = mmap.mmap(fd, RING * int(np.prod(shape)))
        finally:
            os.close(fd)
        self._ring: np.ndarray | None = np.ndarray((RING, *shape), np.uint8, buffer=self._map)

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
        self._map.close()
