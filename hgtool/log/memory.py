"""A recording kept in memory: what a run logs, for the one caller who reads it back.

A dry run whose only reader is the code that started it (the held-out trials' closed-loop
evaluation in ``train``) has no use for a file: encoding every frame and message and
reading them back was more than half of its time. :class:`MemoryLog` stands where
:class:`hgtool.log.writer.McapLog` would and keeps the messages of the topics asked for, as
:func:`hgtool.log.reader.read_recording` would have decoded them (through JSON, so that a
reader sees the same lists and numbers), and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable
from pathlib import Path

import orjson

from hgtool.errors import RunFault
from hgtool.log.reader import Message, Recording
from hgtool.log.writer import Image, Item, to_json


class MemoryLog:
    """The log of a run, in memory: the messages of ``topics`` (decoded), in log-time order,
    and the metadata a file would hold. It has what a session asks of a recording
    (``put``, ``drain``, ``error``, ``close``, the counters), and :meth:`recording`."""

    def __init__(self, topics: Collection[str]) -> None:
        self.topics = frozenset(topics)
        self.name = Path("memory.mcap")
        self.metadata: dict[str, dict[str, str]] = {}
        self.messages: list[Message] = []
        self.error: BaseException | None = None
        self.mirror: Callable[[str, int, bytes], None] | None = None  # never called
        self.dropped = self.written = self.bad_messages = 0
        self.encode_us: list[float] = []
        self.write_us: list[float] = []
        self.mirror_us: list[float] = []

    def __enter__(self) -> MemoryLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def opened(self, name: Path, metadata: dict[str, str]) -> MemoryLog:
        """This log, for the run recorded as ``name`` with ``metadata`` (what a session's
        ``Hooks.log`` is given)."""
        self.name, self.metadata = name, {"hgtool": dict(metadata)}
        return self

    def put(self, items: Iterable[Item]) -> None:
        keep = self.topics
        for topic, t_ns, payload in items:
            if topic not in keep or isinstance(payload, Image):
                continue
            try:
                # as a reader of the file would see it: the writer's JSON (lists, not
                # tuples; plain numbers; no NaN), decoded as the reader decodes it
                data = orjson.loads(payload if isinstance(payload, bytes) else
                                    to_json(payload() if callable(payload) else payload))
            except (ValueError, TypeError, OverflowError) as exc:  # as McapLog: the run stops
                self.bad_messages += 1
                self.error = self.error or RunFault(f"a {topic} message could not be kept ({exc})")
                continue
            self.messages.append(Message(topic, t_ns, data))
            self.written += 1

    def drain(self) -> None:
        pass  # nothing is queued

    def close(self) -> None:
        pass

    def recording(self) -> Recording:
        """What was kept, as :func:`hgtool.log.reader.read_recording` returns a file."""
        return Recording(self.name, sorted(self.messages, key=lambda m: m.log_time),
                         self.metadata)
