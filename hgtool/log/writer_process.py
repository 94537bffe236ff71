"""The recording written by a process of its own, for runs in virtual time.

In virtual time the loop runs as fast as it can, and the writer's work (JSON, JPEG,
compression) is about as large as the loop's; on a thread, what of it holds the
interpreter lock is serialised with the loop (docs/loop.md). :class:`ProcessLog` hosts an
:class:`~hgtool.log.writer.McapLog` in a process of its own (``python -m
hgtool.log.writer_process``): each frame through a ring of shared-memory slots
(:mod:`hgtool.log.frame_ring`; a frame drawn over a bank's, by its box), the rest of a
tick's messages through a socket, a few ticks at a time (the lazily built ones built here,
but for those whose arguments cross for less than their messages), as :mod:`hgtool.log.wire`
says.

The file is the one McapLog writes, byte for byte, with its guarantees: created new and
locked, the disk reserve, chunks closed every ``flush_s`` of log time, a complete file at
:meth:`close`. A :meth:`drain` marks the point it is called at and learns what the writer
had done by the drain before (waiting only if it is not there yet): the writer works up to
a drain behind the loop instead of the loop waiting for its last few ticks at every drain,
and what the loop is told (``error``) is still the same at the same tick for a seed. If
the loop's process dies, the writer finishes the file with what it was given; if the
writer dies, one of the next two drains says so and the session stops. Each exchange with
the writer is :func:`~hgtool.signals.held` whole: a Ctrl-C cutting a message in half would
leave the writer waiting for its rest, and the file without an end.
"""

from __future__ import annotations

import logging
import os
import pickle
import signal
import sys
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from hgtool import signals
from hgtool.errors import RunFault, portable
from hgtool.log.frame_ring import FrameRing, RingReader, receive_fd, send_fd
from hgtool.log.jpeg import fits
from hgtool.log.wire import SLOT, pickled, unwired, wired
from hgtool.log.writer import Image, Item, McapLog
from hgtool.log.writer_start import WriterDidNotStart, WriterProcess

log = logging.getLogger(__name__)

SEND_TICKS = 6  # ticks handed over at a time: each send wakes the writer, a cost of its own
CLOSE_TIMEOUT_S = 120.0  # to write what is queued, the summary and the footer


@dataclass(frozen=True)
class _Raise:
    """A lazily built message that failed in the loop: the writer records it as a message
    that could not be encoded (as McapLog does), with the same reason."""

    error: BaseException

    def __call__(self) -> Any:
        raise self.error


def _as_batch() -> None:
    """Tell Linux's scheduler this process is throughput work (``SCHED_BATCH``): woken by
    the loop's send, it then waits for a free core instead of preempting the loop on its
    own. Without it the writer was woken onto the loop's core often enough to cost the
    loop 0.3 s of waiting in its sends over a 260 s run (docs/loop.md). Elsewhere, or
    where it is refused, the writer runs as it is."""
    batch = getattr(os, "SCHED_BATCH", None)
    if batch is not None:
        try:
            os.sched_setscheduler(0, batch, os.sched_param(0))
        except OSError as exc:
            log.debug("the writer process stays in the normal scheduling class (%s)", exc)


def _built(lazy: Callable[[], Any]) -> Any:
    """The message ``lazy`` builds, or, if it fails as McapLog's encoder would record, that."""
    try:
        return lazy()
    except (ValueError, TypeError, OverflowError) as exc:  # McapLog's reasons
        return _Raise(exc)


def _sendable(payload: Any) -> Any:
    """``payload``, or, if it cannot be pickled, the message it builds (a lazily built one),
    else a message that fails to encode, saying why."""
    try:
        pickle.dumps(payload)
        return payload
    except Exception as exc:
        if callable(payload) and not isinstance(payload, _Raise):
            return _sendable(_built(payload))
        return _Raise(TypeError(f"it cannot be handed to the writer process ({exc})"))


class ProcessLog:
    """A recording being written by a writer process (see the module's docs): what a
    session asks of a :class:`~hgtool.log.writer.RunLog`. ``disk``: as McapLog's, sent to
    the writer (so it must pickle); if it has ``advance(t)``, the writer tells it each
    message's log time (s), the time in the run as it is written. ``process``: one started
    ahead (:class:`WriterProcess`), else one is started now.

    Raises: OSError when the file cannot be created (as McapLog's); WriterDidNotStart when
    the writer process ended before it could try."""

    topics: frozenset[str] | None = None  # it keeps every topic

    def __init__(self, path: Path, metadata: dict[str, str], *, flush_s: float = 1.0,
                 disk: Any = None, process: WriterProcess | None = None) -> None:
        self.path = path
        self.dropped = self.written = self.bad_messages = 0
        self.encode_us: list[float] = []
        self.write_us: list[float] = []
        self.mirror_us: list[float] = []
        self._error: BaseException | None = None
        self._frames = FrameRing(self._sync, self._announce)
        self._banks: dict[int, tuple[int, Any]] = {}  # id → the number the writer knows it by
        self._marks: deque[int] = deque()  # drains not yet answered: the frames before each
        self._pending: list[list[tuple[str, int, Any]]] = []  # batches not yet sent
        self._closed = False
        self._writer = process or WriterProcess()
        self._proc, self._conn = self._writer.proc, self._writer.conn
        with signals.held():
            self._send(("open", str(path), metadata, flush_s, disk))
            started = self._reply()
        if started is not True:
            self._end()
            if isinstance(started, BaseException):
                raise started
            raise WriterDidNotStart(f"the recording's writer process did not start ({self._error})")

    @property
    def mirror(self) -> Callable[[str, int, bytes], None] | None:
        return None  # the live stream reads a thread's bytes: sessions with it use McapLog

    @mirror.setter
    def mirror(self, value: Callable[[str, int, bytes], None] | None) -> None:
        if value is not None:
            raise ValueError("a ProcessLog has no live mirror: use McapLog for that")

    @property
    def error(self) -> BaseException | None:
        """Why the session must stop: as of the drain before the last (see :meth:`drain`),
        or the writer process gone."""
        return self._error

    def __enter__(self) -> ProcessLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def put(self, items: Iterable[Item]) -> None:
        """Hand one tick's messages over: a frame into the ring, lazy ones built now or, for
        :data:`~hgtool.log.wire.BUILT_THERE`'s builders, by the writer."""
        if self._closed:
            return
        batch: list[tuple[str, int, Any]] = []
        for topic, t_ns, payload in items:
            sent: Any = payload
            if isinstance(payload, Image):
                sent = self._into_ring(payload)
            elif callable(payload):
                sent = wired(payload)
                if sent is None:
                    sent = _built(payload)
            batch.append((topic, t_ns, sent))
        self._pending.append(batch)
        if len(self._pending) >= SEND_TICKS:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        with signals.held():  # a Ctrl-C must neither lose these ticks nor cut a message in half
            pending, self._pending = self._pending, []
            try:
                data = pickled(("put", pending))
            except Exception:  # one that cannot cross: recorded as one that cannot be encoded
                data = pickled(("put", [[(topic, t_ns, _sendable(unwired(payload)))
                                         for topic, t_ns, payload in batch] for batch in pending]))
            self._send_bytes(data)

    def _into_ring(self, image: Image) -> Any:
        """``image`` as it crosses: its slot in the ring (:data:`~hgtool.log.wire.SLOT`), or
        itself, through the socket, if the ring cannot take it."""
        if image.basis is None or not fits(image.basis[0], image.bgr):
            k = self._frames.place(image.bgr)
            return image if k is None else (SLOT, (k, image.frame_id, None))
        # only the box drawn over the bank's frame: 12–15 µs a tick less (docs/loop.md)
        bank, which, box = image.basis
        k = self._frames.place(image.bgr, box)
        return image if k is None else (SLOT, (k, image.frame_id, (self._bank(bank), which, box)))

    def _bank(self, bank: Any) -> int:
        """The number the writer knows ``bank`` by (sent once; held, so its id stays its own)."""
        if id(bank) not in self._banks:
            self._banks[id(bank)] = (len(self._banks), bank)
            with signals.held():
                self._send(("bank", len(self._banks) - 1, bank))
        return self._banks[id(bank)][0]

    def _announce(self, fd: int, shape: tuple[int, ...]) -> None:
        with signals.held():
            self._send(("ring", shape))
            try:
                send_fd(self._conn, fd)
            except OSError as exc:
                self._lost(exc)

    def drain(self) -> None:
        """Mark this point; learn what the writer had done by the drain before (its error,
        what it wrote), waiting until it got there."""
        if self._closed:
            return
        with signals.held():  # a question and its answer, whole: or the next answer is this one
            self._flush()
            self._send(("drain",))
            self._marks.append(self._frames.placed)
            self._answers(keep=1)

    def _sync(self) -> None:
        """Wait until the writer has written everything handed over."""
        self.drain()
        with signals.held():
            self._answers(keep=0)

    def _answers(self, keep: int) -> None:
        """Read the drains' answers until ``keep`` are left unanswered."""
        while len(self._marks) > keep:
            reply = self._reply()
            if reply is None:  # the writer is gone (``error`` says so): nothing more to read
                self._marks.clear()
                return
            error, self.written, self.bad_messages = reply
            self._error = self._error or error  # one told stays told
            self._frames.read = self._marks.popleft()

    def close(self) -> None:
        """Write what is queued, then the summary and footer: a complete, indexed file."""
        if self._closed:
            return
        with signals.held():
            self._flush()
            self._send(("close",))
            self._answers(keep=0)
            reply = self._reply(CLOSE_TIMEOUT_S)
            self._closed = True
        if reply is not None:
            error, self.written, self.bad_messages, self.encode_us, self.write_us = reply
            self._error = self._error or error
        self._end()

    def _send(self, message: tuple[Any, ...]) -> None:
        self._send_bytes(pickled(message))

    def _send_bytes(self, data: bytes) -> None:
        try:
            self._conn.send_bytes(data)
        except (OSError, ValueError) as exc:  # the writer is gone (or the socket closed)
            self._lost(exc)

    def _reply(self, timeout_s: float | None = None) -> Any:
        """The writer's answer, or None if it ended first (then ``error`` says so)."""
        waited = 0.0
        try:
            while not self._conn.poll(0.2):
                waited += 0.2
                if self._proc.poll() is not None and not self._conn.poll(0):
                    raise EOFError
                if timeout_s is not None and waited >= timeout_s:
                    raise TimeoutError(f"no answer in {timeout_s:.0f} s")
            return self._conn.recv()
        except (EOFError, OSError) as exc:
            self._lost(exc)
            return None

    def _lost(self, exc: BaseException) -> None:
        if self._error is None:
            code = self._proc.returncode
            self._error = RunFault("the recording's writer process ended"
                                   + (f" (exit code {code})" if code is not None else f" ({exc})")
                                   + f"; what it wrote can be read with hgtool recover {self.path}")
            log.error("recording: %s", self._error)

    def _end(self) -> None:
        self._writer.close()
        self._frames.close()


def _state(mcap: McapLog) -> tuple[BaseException | None, int, int]:
    """What a drain's or the close's answer says: the writer's error, what it wrote."""
    error = None if mcap.error is None else portable(mcap.error)
    return error, mcap.written, mcap.bad_messages


def _unwired(payload: tuple[int, tuple[Any, ...]], ring: RingReader | None,
             banks: dict[int, Any]) -> Any:
    """What ``payload`` (see :mod:`hgtool.log.wire`) stands for: the frame in its slot of the
    ring, or the builder of its message."""
    if payload[0] != SLOT:
        return unwired(payload)
    assert ring is not None
    slot, frame_id, placed = payload[1]
    basis = None if placed is None else (banks[placed[0]], *placed[1:])  # kept: the JPEG
    over = () if basis is None else (basis[0][basis[1]], basis[2])
    return Image(ring.frame(slot, *over), frame_id, basis)


def _serve(conn: Connection) -> None:
    """The writer process: an McapLog, fed what the loop's process sends."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle: it closes
    _as_batch()
    try:
        _, path, metadata, flush_s, disk = conn.recv()
    except (EOFError, OSError):
        return
    advance = getattr(disk, "advance", None)
    try:
        mcap = McapLog(Path(path), metadata, blocking=True, flush_s=flush_s, disk=disk,
                       inline=True)
    except BaseException as exc:
        conn.send(portable(exc))
        return
    conn.send(True)
    ring: RingReader | None = None
    banks: dict[int, Any] = {}
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break  # the loop's process is gone: finish the file with what there is
            kind = message[0]
            if kind == "put":
                for sent in message[1]:
                    batch = []
                    for topic, t_ns, payload in sent:
                        if type(payload) is tuple:  # a frame in the ring, or a builder's arguments
                            payload = _unwired(payload, ring, banks)
                        batch.append((topic, t_ns, payload))
                    if advance is not None and batch:
                        advance(batch[-1][1] / 1e9)
                    mcap.put(batch)
            elif kind == "bank":
                banks[message[1]] = message[2]
            elif kind == "ring":
                if ring is not None:
                    ring.close()
                    ring = None
                try:
                    ring = RingReader(receive_fd(conn), message[1])
                except (EOFError, OSError):
                    break  # the loop's process is gone: finish the file with what there is
            elif kind == "drain":
                mcap.drain()
                conn.send(_state(mcap))
            elif kind == "close":
                mcap.close()
                conn.send((*_state(mcap), mcap.encode_us, mcap.write_us))
                return
    finally:
        mcap.close()
        if ring is not None:
            ring.close()


if __name__ == "__main__":  # started by ProcessLog: python -m hgtool.log.writer_process FD
    # the module by its name, not this __main__ copy: the classes the loop pickles are its
    from hgtool.log import writer_process

    writer_process._serve(Connection(int(sys.argv[1])))
