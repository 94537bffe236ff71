"""Looking at a recording (``hgtool inspect``) and rescuing one a crash cut short
(``hgtool recover``)."""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Metadata, Schema

from hgtool.errors import BadInput
from hgtool.log import files
from hgtool.log.reader import check_mcap, read_recording
from hgtool.log.scan import RawMessage, Scan, scan
from hgtool.log.schemas import TOPICS
from hgtool.log.sink import McapSink

log = logging.getLogger(__name__)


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
    damage: list[str] = field(default_factory=list)  # chunks and records skipped
    malformed: int = 0  # messages that are not JSON objects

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
            # another law than the rig's divided force, if one guided it (hgtool.guidance.law)
            "guidance_law": meta.get("guidance_law"),
            "topics": {name: {"schema": t.schema, "messages": t.count,
                              "rate_hz": round(t.count / d, 2) if d > 0 else None}
                       for name, t in sorted(self.topics.items())},
            "trials": self.trials, "dropped_frames": self.dropped_frames,
            "damage": self.damage, "malformed_messages": self.malformed,
        }


def no_messages(path: Path, complete: bool) -> BadInput:
    """What every command says of a recording with no messages at all."""
    return BadInput(f"{path}: an MCAP file with no messages" +
                    ("" if complete else " (cut short before its first chunk)"))


def inspect(path: Path) -> Inspection:
    seen: dict[str, list[int]] = {}  # topic → [count, first, last log time]
    timing: list[bytes] = []  # the first and the latest /loop/timing, undecoded

    def tally(topic: str, t: int, data: bytes) -> None:
        if topic == "/loop/timing":
            del timing[1:]
            timing.append(data)
        c = seen.get(topic)
        if c is None:
            seen[topic] = [1, t, t]
        else:
            c[0] += 1
            c[1], c[2] = min(c[1], t), max(c[2], t)

    # one pass: every topic counted, only what the answer needs decoded
    rec = read_recording(path, topics=["/trial"], tally=tally)
    topics = {name: TopicInfo(rec.schemas.get(name, ""), n, first, last)
              for name, (n, first, last) in seen.items()}
    complete = rec.complete
    if not topics:
        raise no_messages(path, complete)
    if not set(topics) & set(TOPICS):
        raise BadInput(f"{path}: not an hgtool recording (none of its topics: "
                       f"{', '.join(sorted(topics)[:4])}…)")
    trials = []
    centred = rec.centrings()
    for start, end in rec.trial_spans():
        d = start.data
        outcome = end.data["event"] if end is not None else "cut short"
        at = centred.get(start.log_time)
        trial = {"trial": d["trial"], "place": d["place"], "guidance": d["guidance"],
                 "outcome": outcome,
                 "time_to_center_ms": at.data.get("elapsed_ms") if at is not None else None}
        if d.get("task") == "grasp":  # a pick: centred on the way, then lifted or not
            trial["task"] = "grasp"
            trial["time_to_lift_ms"] = end.data.get("elapsed_ms") \
                if end is not None and outcome == "lifted" else None
        trials.append(trial)
    dropped = dropped_frames(timing, seen.get("/loop/timing", [0])[0])
    return Inspection(path, complete, topics, rec.metadata, trials, dropped,
                      [str(d) for d in rec.damage], rec.malformed)


def dropped_frames(ends: list[bytes], ticks: int) -> int:
    """Frames the camera dropped: one ``/loop/timing`` a tick, its ``frame_seq`` counting
    every frame the camera made, so the gaps add up to (last − first + 1) − ticks; only the
    first and the last message need decoding."""
    if not ends:
        return 0
    try:
        first, last = (json.loads(d)["frame_seq"] for d in (ends[0], ends[-1]))
    except (ValueError, KeyError, TypeError):
        return 0
    if not (isinstance(first, int) and isinstance(last, int)):
        return 0
    return max(0, last - first + 1 - ticks)


@dataclass
class Recovery:
    source: Path
    out: Path
    messages: int
    span_ns: tuple[int, int] | None
    skipped: list[str] = field(default_factory=list)  # damaged chunks left out

    def to_json(self) -> dict[str, Any]:
        span = self.span_ns
        return {"in": str(self.source), "out": str(self.out), "messages": self.messages,
                "skipped": self.skipped,
                "from_ns": span[0] if span else None, "to_ns": span[1] if span else None,
                "duration_s": round((span[1] - span[0]) / 1e9, 3) if span else 0.0}


def recover(source: Path, out: Path, force: bool = False) -> Recovery:
    """Every message of ``source``'s good chunks (up to a tail cut short, and around any
    damaged chunk), rewritten in one pass as a complete, indexed MCAP, with its schemas,
    channels and metadata. A recording that a live hgtool still writes is refused; the
    reserve a dead writer left beside it is removed."""
    check_mcap(source)
    if out.resolve() == source.resolve():
        raise BadInput(f"{out}: recover never writes over the file it reads")
    if files.being_written(source):
        raise BadInput(f"{source}: a running hgtool is still writing it; recover it after "
                       "that process has ended")
    files.check_new(out, force)
    count, first, last = 0, math.inf, -math.inf
    found = Scan()
    with files.replacing(out, force) as o, McapSink(o) as writer:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Any] = {}
        for record in scan(source, found):
            if isinstance(record, RawMessage):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue  # its channel was in a damaged chunk
                channel(record.data, record.log_time)
                count += 1
                first, last = min(first, record.log_time), max(last, record.log_time)
            elif isinstance(record, Schema) and record.id not in schemas:
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.id not in channels:
                schema = schemas.get(record.schema_id)
                channels[record.id] = McapSink.logger(writer.channel(
                    record.topic, record.message_encoding, schema.name if schema else "",
                    schema.encoding if schema else "", schema.data if schema else b"",
                    dict(record.metadata)))
            elif isinstance(record, Metadata):
                writer.metadata(record.name, dict(record.metadata))
        if count == 0:
            raise BadInput(f"{source}: no message survives in it; nothing was written")
    for damage in found.damage:
        log.warning("%s: skipped %s", source, damage)
    for reserve in files.reserves_of(source):  # the dead writer's disk reserve
        reserve.unlink(missing_ok=True)
    return Recovery(source, out, count, (int(first), int(last)) if count else None,
                    [str(d) for d in found.damage])
