"""Reading recordings back: decoded messages, metadata, and files cut short by a crash.

A complete file is read through its index. A file without a summary (the process died)
is read from the start with the non-seeking reader up to its last complete chunk; the
result says so, and how much was read.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from hgtool.errors import BadInput


@dataclass(frozen=True)
class Message:
    topic: str
    log_time: int  # ns since the Unix epoch
    data: dict[str, Any]


@dataclass
class Recording:
    path: Path
    messages: list[Message]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True  # False: cut short, read up to its last complete chunk

    def topic(self, name: str) -> list[Message]:
        return [m for m in self.messages if m.topic == name]


    def trial_spans(self) -> list[tuple[Message, Message | None]]:
        """Each trial's ``/trial`` start event with its end event (centered, timeout or
        abort); a last trial cut short by a crash has None for its end."""
        spans: list[tuple[Message, Message | None]] = []
        start: Message | None = None
        for ev in self.topic("/trial"):
            if ev.data["event"] == "start":
                start = ev
            elif start is not None and ev.data["trial"] == start.data["trial"]:
                spans.append((start, ev))
                start = None
        if start is not None:
            spans.append((start, None))
        return spans


_TAIL_ERRORS = (McapError, struct.error, EOFError, ValueError, OSError)  # a damaged tail
MAGIC = b"\x89MCAP0\r\n"


def read_recording(path: Path | str, topics: Iterable[str] | None = None) -> Recording:
    """Every message (JSON-decoded, in log-time order) and the metadata of a recording."""
    path = Path(path)
    wanted = set(topics) if topics is not None else None
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise BadInput(f"{path}: cannot read the recording: {exc.strerror}") from None
    with stream:
        if stream.read(8) != MAGIC:
            raise BadInput(f"{path}: not an MCAP file")
        stream.seek(0)
        try:
            reader = make_reader(stream)
            reader.get_summary()
            messages = _decode(reader.iter_messages(topics=wanted, log_time_order=True), path)
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            return Recording(path, messages, metadata, complete=True)
        except _TAIL_ERRORS:
            stream.seek(0)
    return _read_truncated(path, wanted)


def _read_truncated(path: Path, wanted: set[str] | None) -> Recording:
    messages: list[Message] = []
    metadata: dict[str, dict[str, str]] = {}
    with path.open("rb") as stream:
        reader = NonSeekingReader(stream)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                del schema
                if wanted is None or channel.topic in wanted:
                    messages.append(Message(channel.topic, message.log_time,
                                            json.loads(message.data)))
        except _TAIL_ERRORS:
            pass
        try:
            stream.seek(0)
            for record in NonSeekingReader(stream).iter_metadata():
                metadata[record.name] = dict(record.metadata)
        except _TAIL_ERRORS:
            pass
    messages.sort(key=lambda m: m.log_time)
    return Recording(path, messages, metadata, complete=False)


def _decode(items: Iterable[Any], path: Path) -> list[Message]:
    out = []
    for _schema, channel, message in items:
        try:
            data = json.loads(message.data)
        except ValueError:
            raise BadInput(f"{path}: {channel.topic}: a message is not JSON") from None
        out.append(Message(channel.topic, message.log_time, data))
    return out
