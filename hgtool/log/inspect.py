"""Looking at a recording (``hgtool inspect``) and rescuing one a crash cut short
(``hgtool recover``)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

from hgtool.errors import BadInput
from hgtool.log.reader import _TAIL_ERRORS, MAGIC, read_recording
from hgtool.log.schemas import TOPICS
from hgtool.log.writer import CHUNK_SIZE


@dataclass
class TopicInfo:
    schema: str
    count: int = 0
    first: int | None = None
    last: int | None = None


@dataclass
class Inspection:
    path: Path
    complete: bool
    topics: dict[str, TopicInfo]
    metadata: dict[str, dict[str, str]]
    trials: list[dict[str, Any]] = field(default_factory=list)
    dropped_frames: int = 0

    @property
    def span_ns(self) -> tuple[int, int] | None:
        times = [(t.first, t.last) for t in self.topics.values()
                 if t.first is not None and t.last is not None]
        if not times:
            return None
        return (min(a for a, _ in times), max(b for _, b in times))

    @property
    def duration_s(self) -> float:
        span = self.span_ns
        return 0.0 if span is None else (span[1] - span[0]) / 1e9

    def to_json(self) -> dict[str, Any]:
        d = self.duration_s
        meta = self.metadata.get("hgtool", {})
        return {
            "file": str(self.path), "complete": self.complete, "duration_s": round(d, 3),
            "version": meta.get("version"), "seed": meta.get("seed"),
            "command": meta.get("command"),
            "topics": {name: {"schema": t.schema, "messages": t.count,
                              "rate_hz": round(t.count / d, 2) if d > 0 else None}
                       for name, t in sorted(self.topics.items())},
            "trials": self.trials, "dropped_frames": self.dropped_frames,
        }


def _scan(path: Path) -> tuple[dict[str, TopicInfo], bool]:
    """Per-topic counts and time spans; tolerant of a file cut short."""
    topics: dict[str, TopicInfo] = {}
    complete = True
    with path.open("rb") as f:
        try:
            for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                info = topics.setdefault(channel.topic, TopicInfo(schema.name if schema else ""))
                info.count += 1
                t = message.log_time
                info.first = t if info.first is None else min(info.first, t)
                info.last = t if info.last is None else max(info.last, t)
        except _TAIL_ERRORS:
            complete = False
    return topics, complete


def check_mcap(path: Path) -> None:
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise BadInput(f"{path}: cannot read: {exc.strerror}") from None
    if not head:
        raise BadInput(f"{path}: empty file")
    if head != MAGIC:
        raise BadInput(f"{path}: not an MCAP file")


def inspect(path: Path) -> Inspection:
    check_mcap(path)
    topics, complete = _scan(path)
    if not topics:
        raise BadInput(f"{path}: an MCAP file with no messages" +
                       ("" if complete else " (cut short before its first chunk)"))
    if not set(topics) & set(TOPICS):
        raise BadInput(f"{path}: not an hgtool recording (none of its topics: "
                       f"{', '.join(sorted(topics)[:4])}…)")
    rec = read_recording(path, topics=["/trial", "/loop/timing"])
    complete = complete and rec.complete
    trials = []
    for start, end in rec.trial_spans():
        d = start.data
        outcome = end.data["event"] if end is not None else "cut short"
        ms = end.data.get("elapsed_ms") if end is not None else None
        trials.append({"trial": d["trial"], "place": d["place"], "guidance": d["guidance"],
                       "outcome": outcome,
                       "time_to_center_ms": ms if outcome == "centered" else None})
    seqs = [m.data["frame_seq"] for m in rec.topic("/loop/timing")]
    dropped = sum(max(0, b - a - 1) for a, b in itertools.pairwise(seqs))
    return Inspection(path, complete, topics, rec.metadata, trials, dropped)


@dataclass
class Recovery:
    source: Path
    out: Path
    messages: int
    span_ns: tuple[int, int] | None

    def to_json(self) -> dict[str, Any]:
        span = self.span_ns
        return {"in": str(self.source), "out": str(self.out), "messages": self.messages,
                "from_ns": span[0] if span else None, "to_ns": span[1] if span else None,
                "duration_s": round((span[1] - span[0]) / 1e9, 3) if span else 0.0}


def recover(source: Path, out: Path, force: bool = False) -> Recovery:
    """Every message of ``source``'s complete chunks, rewritten as a complete, indexed MCAP
    (schemas, channels and metadata kept)."""
    check_mcap(source)
    if out.resolve() == source.resolve():
        raise BadInput(f"{out}: recover never writes over the file it reads")
    if out.exists() and not force:
        raise BadInput(f"{out}: already exists (--force to replace it)")
    tmp = out.with_name(f".{out.name}.recovering")
    count, first, last = 0, math.inf, -math.inf
    with source.open("rb") as f, tmp.open("wb") as o:
        writer = Writer(o, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start(profile="", library="hgtool recover")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        try:
            for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                                schema.data)
                if channel.id not in channels:
                    channels[channel.id] = writer.register_channel(
                        channel.topic, channel.message_encoding,
                        schemas.get(channel.schema_id, 0), dict(channel.metadata))
                writer.add_message(channels[channel.id], message.log_time, message.data,
                                   message.publish_time, message.sequence)
                count += 1
                first, last = min(first, message.log_time), max(last, message.log_time)
        except _TAIL_ERRORS:
            pass  # the damaged tail: what came before is kept
        f.seek(0)
        try:
            for record in NonSeekingReader(f).iter_metadata():
                writer.add_metadata(record.name, dict(record.metadata))
        except _TAIL_ERRORS:
            pass
        writer.finish()
    tmp.replace(out)
    # the crashed writer's disk reserve, if it left one, is no longer needed
    source.with_name(f".{source.name}.hgtool-reserve").unlink(missing_ok=True)
    return Recovery(source, out, count, (int(first), int(last)) if count else None)
