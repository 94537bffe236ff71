"""Batches handed from the loop to the recording's writer thread.

:class:`queue.Queue` does this with a lock and three conditions in Python, about 5 µs of
CPU a hand-over; here a :class:`queue.SimpleQueue` (in C) carries the batches, and two
counts give what the writer needs of the rest: a bound on what waits (with hardware, what
does not fit is dropped) and a wait until everything handed over is written (virtual
time's drain). Any thread may put; one thread takes.
"""

from __future__ import annotations

import queue
import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class Handoff(Generic[T]):
    """A FIFO of at most ``maxsize`` items waiting to be got, as :class:`queue.Queue`."""

    def __init__(self, maxsize: int) -> None:
        self._items: queue.SimpleQueue[T] = queue.SimpleQueue()
        self._maxsize = maxsize
        self._lock = threading.Lock()  # the putters' count, if several threads put
        self._put = 0  # items put (under the lock)
        self._got = 0  # items got, and done (by the taking thread only)
        self._done = 0
        self._want: int | None = None  # a waiter's: wake it when this many are done
        self._reached = threading.Event()

    def put(self, item: T, block: bool = True) -> bool:
        """Hand ``item`` over; when ``maxsize`` wait, with ``block`` until there is room,
        without it return False (the item is not taken)."""
        while True:
            with self._lock:
                if self._put - self._got < self._maxsize:
                    self._put += 1
                    self._items.put(item)
                    return True
                if not block:
                    return False
                # room comes when the item got next is done (the taker tells no sooner)
                room_at = self._got + 1
            self._wait_done(room_at)

    def get(self, timeout: float) -> T:
        """The next item (for the taking thread); raises :class:`queue.Empty` after
        ``timeout`` seconds without one."""
        item = self._items.get(timeout=timeout)
        self._got += 1
        return item

    def done(self) -> None:
        """The item last got is dealt with (the taking thread calls this once for each)."""
        self._done += 1
        want = self._want
        if want is not None and self._done >= want:
            self._reached.set()

    def join(self) -> None:
        """Wait until every item put so far is done."""
        with self._lock:
            target = self._put
        self._wait_done(target)

    def _wait_done(self, n: int) -> None:
        while self._done < n:
            self._reached.clear()
            self._want = n
            if self._done >= n:
                break
            # a second waiter may have taken the slot: look again now and then
            self._reached.wait(0.05)
        self._want = None
