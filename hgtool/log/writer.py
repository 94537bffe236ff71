"""The recording: a queue and a writer thread in front of an MCAP file.

The loop only puts Python objects on a queue; JPEG and JSON encoding, compression and disk
writes happen on the writer thread, so a slow disk never delays the force. With hardware
the queue never blocks the loop (what does not fit is counted as dropped); in virtual
time, where nothing is real-time, the loop waits for the writer instead, and no message
is lost. Chunks are zstd-compressed and flushed at least every ``flush_s`` seconds, so a
crash loses at most about that much. (Sessions in virtual time host this in a process of
its own, :mod:`hgtool.log.writer_process`, which has it write each tick as it is handed
over, with no thread.)
"""

from __future__ import annotations

import base64
import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import orjson
from mcap.well_known import MessageEncoding, SchemaEncoding

from hgtool.errors import RunFault
from hgtool.log.guarded_file import GuardedFile
from hgtool.log.handoff import Handoff
from hgtool.log.jpeg import Basis, JpegEncoder
from hgtool.log.schemas import SCHEMAS, TOPICS, log_message, stamp
from hgtool.log.sink import McapSink

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Image:
    """A frame to be logged as JPEG on ``/camera/image`` (encoded on the writer thread);
    ``basis``: what it was made from, if its camera says (a ``FrameBasis``: a writer process
    is then handed only the pixels drawn over the bank's frame, and the JPEG is spliced)."""

    bgr: np.ndarray
    frame_id: str = "camera"
    basis: Basis | None = None


# a message's dict, a frame, a dict made on the writer thread, or bytes already encoded
Encodable = dict[str, Any] | Image | Callable[[], dict[str, Any]]
Payload = Encodable | bytes
Item = tuple[str, int, Payload]
_STOP = object()


class RunLog(Protocol):
    """What a session logs to: :class:`McapLog` (the file, written by a thread), the same
    written by a process of its own (:class:`hgtool.log.writer_process.ProcessLog`, in
    virtual time), or a log kept in memory for a dry run that only its caller reads
    (:class:`hgtool.log.memory.MemoryLog`)."""

    dropped: int
    encode_us: list[float]
    write_us: list[float]
    mirror_us: list[float]
    mirror: Callable[[str, int, bytes], None] | None

    @property
    def topics(self) -> frozenset[str] | None:
        """The topics it keeps (None: every one)."""
        ...

    @property
    def error(self) -> BaseException | None: ...

    def put(self, items: Iterable[Item]) -> None: ...

    def drain(self) -> None: ...

    def close(self) -> None: ...


def encode(t_ns: int, payload: Encodable, jpeg: JpegEncoder) -> bytes:
    if isinstance(payload, Image):
        data = jpeg.encode(payload.bgr, payload.basis)
        # the JSON of {timestamp, frame_id, data, format}, built around the base64 text (which
        # needs no escaping) rather than scanned again by the JSON encoder
        head = to_json({"timestamp": stamp(t_ns), "frame_id": payload.frame_id})
        return b"".join((head[:-1], b',"data":"', base64.b64encode(data),
                         b'","format":"jpeg"}'))
    if callable(payload):
        payload = payload()
    return to_json(payload)


def to_json(payload: Any) -> bytes:
    """A message's JSON: orjson's (a tenth of the json module's time), with the json
    module's rules: a NaN or an infinity is a ValueError, not the null orjson writes for
    it, and what orjson cannot take (an int over 64 bits, a float subclass) is the json
    module's to write or refuse."""
    try:
        data = orjson.dumps(payload, option=orjson.OPT_NON_STR_KEYS)
    except orjson.JSONEncodeError:
        return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
    if b"null" in data:  # a None, or a number json refuses: it says which (ValueError)
        json.dumps(payload, allow_nan=False)
    return data


class McapLog:
    """A recording being written. It owns its file (created new, locked, with a disk
    reserve beside it) and its writer thread; :meth:`close` (or leaving ``with``) writes
    what is queued, the summary and the footer, and releases both. ``inline`` (in virtual
    time only): no thread, each tick written as it is put, by the caller (a writer process,
    whose thread has nothing else to do: a hand-over between two threads of one process
    costs more than it overlaps).

    Raises: OSError when the file cannot be created (it exists, a link is there, the
    folder is missing or full)."""

    topics: frozenset[str] | None = None  # it keeps every topic

    def __init__(self, path: Path, metadata: dict[str, str], *, blocking: bool,
                 flush_s: float = 1.0, max_queue: int = 4096, disk: Any = None,
                 inline: bool = False) -> None:
        if inline and not blocking:
            raise ValueError("an inline writer makes its caller wait: virtual time only")
        self.path = path
        self._file = GuardedFile(path, disk)
        try:
            self._writer = McapSink(self._file)
            self._channels = {
                topic: self._writer.channel(topic, MessageEncoding.JSON, schema,
                                            SchemaEncoding.JSONSchema,
                                            json.dumps(SCHEMAS[schema]).encode())
                for topic, schema in TOPICS.items()}
            self._writer.metadata("hgtool", metadata)
            self._file.flush()  # the header and the metadata on disk: a recording from the start
            self._loggers = {t: McapSink.logger(c) for t, c in self._channels.items()}
        except BaseException:  # not even the header fits: leave no empty file behind
            self._file.close()
            path.unlink(missing_ok=True)
            raise
        self._queue: Handoff[Any] = Handoff(max_queue)
        self._blocking = blocking
        self._flush_s = flush_s
        self.dropped = 0
        self.written = 0
        self.bad_messages = 0  # left out because they could not be encoded
        self._jpeg = JpegEncoder()  # on the writer thread only
        # per batch (one tick's messages), on the writer thread: encoding, then writing (µs)
        self.encode_us: list[float] = []
        self.write_us: list[float] = []
        self.mirror_us: list[float] = []  # and handing it to the mirror, if there is one
        # also hand each encoded message to this (topic, log time, bytes), on the writer
        # thread: the live stream to the Foxglove app (hgtool.log.foxglove_live)
        self.mirror: Callable[[str, int, bytes], None] | None = None
        self._error: BaseException | None = None  # the session must stop (see _run)
        self._told: BaseException | None = None  # what `error` says in virtual time
        self._broken = False  # nothing more can be written
        self._closed = False
        # chunks close every flush_s: of wall time with hardware (a crash loses no more);
        # in virtual time of log time, so that where they close is the seed's alone
        self._last_flush = time.monotonic()
        self._last_log: int | None = None
        self._thread: threading.Thread | None = None
        if not inline:
            self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
            self._thread.start()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def put(self, items: Iterable[Item]) -> None:
        """Queue one tick's messages (never blocks with hardware; see the module docs), or
        write them now if the writer is inline."""
        batch = list(items)
        if self._thread is None:
            if not self._closed:
                self._write(batch)
            return
        if not self._queue.put(batch, block=self._blocking):
            self.dropped += len(batch)

    @property
    def error(self) -> BaseException | None:
        """Why the session must stop (a full disk, a failed write, a message that could not
        be encoded), or None. With hardware, as soon as the writer knows; in virtual time,
        as of the last :meth:`drain`, so that the tick a run stops at is the seed's alone."""
        return self._told if self._blocking else self._error

    def drain(self) -> None:
        """Wait until the writer has written everything queued.

        Virtual-time runs call this every so many ticks: the writer then works beside the
        loop (on the other core) but never falls more than those ticks behind, so memory
        stays bounded, and a writer's error reaches the loop at a tick the seed decides.
        """
        if self._thread is not None:
            self._queue.join()
        self._told = self._error

    def _run(self) -> None:
        while True:
            try:
                batch = self._queue.get(timeout=self._flush_s / 2)
            except queue.Empty:
                batch = None
            if batch is _STOP:
                self._queue.done()
                return
            try:
                self._write(batch)
            finally:
                if batch is not None:
                    self._queue.done()

    def _write(self, batch: list[Item] | None) -> None:
        """One tick's messages into the file (None: none came for half a flush period),
        and the chunk closed when it is time."""
        if self._broken:
            return  # the thread keeps draining, so that the loop never blocks on a dead writer
        try:
            if batch is not None:
                self._log(batch)
            if self._blocking:
                if batch:
                    t_log = batch[0][1]
                    self._last_log = t_log if self._last_log is None else self._last_log
                    if t_log - self._last_log >= self._flush_s * 1e9:
                        self._writer.flush()
                        self._last_log = t_log
            elif time.monotonic() - self._last_flush >= self._flush_s:
                self._writer.flush()
                self._last_flush = time.monotonic()
            if self._file.full is not None and self._error is None:
                self._error = self._file.full  # written so far, but the disk is full: stop
        except BaseException as exc:  # the disk, or a bad message: the loop decides
            self._error, self._broken = exc, True
            log.error("recording failed: %s", exc)

    def _log(self, batch: list[Item]) -> None:
        """The batch's messages into the file, each encoded first unless it is bytes
        already, and on to the mirror; the time spent encoding and the rest, for the
        writer's figures."""
        clock = time.perf_counter_ns
        t0 = clock()
        encode_ns = 0
        log_to = self._loggers
        sent: list[tuple[str, int, bytes]] | None = [] if self.mirror is not None else None
        for topic, t_ns, payload in batch:
            if not isinstance(payload, bytes):
                t1 = clock()
                topic, payload = self._encode(topic, t_ns, payload)
                encode_ns += clock() - t1
            log_to[topic](payload, t_ns)
            if sent is not None:
                sent.append((topic, t_ns, payload))
        self.written += len(batch)
        self.encode_us.append(encode_ns / 1e3)
        self.write_us.append((clock() - t0 - encode_ns) / 1e3)
        if sent is not None:
            self._mirror(sent)

    def _encode(self, topic: str, t_ns: int, payload: Encodable) -> tuple[str, bytes]:
        """A message as bytes. One that cannot be encoded (a NaN from a bad input, say) is
        left out, a ``/log`` error says which, and the session is told to stop: the rest of
        the batch and of the run is still written."""
        try:
            return topic, encode(t_ns, payload, self._jpeg)
        except (ValueError, TypeError, OverflowError) as exc:
            self.bad_messages += 1
            why = f"a {topic} message could not be recorded ({exc}); the session stops"
            log.error("recording: %s", why)
            if self._error is None:
                self._error = RunFault(f"recording: {why}")
            return "/log", encode(t_ns, log_message(t_ns, "error", why), self._jpeg)

    def _mirror(self, encoded: list[tuple[str, int, bytes]]) -> None:
        """Pass the batch on to the mirror; one that fails is dropped, the file goes on."""
        if self.mirror is None:
            return
        t0 = time.perf_counter_ns()
        try:
            for topic, t_ns, data in encoded:
                self.mirror(topic, t_ns, data)
            self.mirror_us.append((time.perf_counter_ns() - t0) / 1e3)
        except Exception as exc:
            log.warning("the live stream stopped (the recording goes on): %s", exc)
            self.mirror = None

    def close(self) -> None:
        """Write what is queued, then the summary and footer: a complete, indexed file."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._queue.put(_STOP)
            self._thread.join()
        try:
            self._writer.close()
        except BaseException as exc:
            self._error = self._error or exc
        finally:
            self._told = self._error
            self._file.close()
