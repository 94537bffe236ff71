"""Reading recordings back: decoded messages, metadata, and files cut short by a crash.

Every file is read in one pass over its data section (:mod:`hgtool.log.scan`), whether it
is complete, cut short by a crash, or damaged; the result says which.
"""

from __future__ import annotations

import gc
import logging
import math
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import orjson
from mcap.records import Channel, Metadata, Schema

from hgtool.errors import BadInput
from hgtool.log.scan import Damage, RawMessage, Scan, scan

log = logging.getLogger(__name__)


class Message(NamedTuple):  # a tuple: a recording holds some hundred thousand
    topic: str
    log_time: int  # ns since the Unix epoch
    data: dict[str, Any]


@dataclass
class Recording:
    path: Path
    messages: list[Message]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = True  # False: cut short (read up to its last complete chunk) or damaged
    damage: list[Damage] = field(default_factory=list)  # chunks and records skipped
    malformed: int = 0  # messages skipped: not JSON objects, or lacking what readers use
    schemas: dict[str, str] = field(default_factory=dict)  # topic → schema name

    def topic(self, name: str) -> list[Message]:
        return [m for m in self.messages if m.topic == name]


    def _trials(self) -> list[tuple[Message, list[Message], bool]]:
        """Each trial's ``/trial`` start event, its events after it (up to and with its
        end), and whether it ended: the one walk that :meth:`trial_spans` and
        :meth:`centrings` read."""
        trials: list[tuple[Message, list[Message], bool]] = []
        for ev in self.topic("/trial"):
            if ev.data["event"] == "start":
                trials.append((ev, [], False))
                continue
            if not trials or trials[-1][2] or ev.data["trial"] != trials[-1][0].data["trial"]:
                continue  # no trial under way that it belongs to
            start, events, _ = trials[-1]
            events.append(ev)
            # a trial ends with its first event after the start; a pick with lifted,
            # timeout or abort, its other events in between
            if start.data.get("task") != "grasp" or ev.data["event"] in GRASP_ENDS:
                trials[-1] = (start, events, True)
        return trials

    def trial_spans(self) -> list[tuple[Message, Message | None]]:
        """Each trial's ``/trial`` start event with its end event (centered, timeout or
        abort; a grasp trial's: lifted, timeout or abort, its other events in between); a
        last trial cut short by a crash has None for its end."""
        trials = self._trials()
        spans: list[tuple[Message, Message | None]] = [
            (start, events[-1]) for start, events, ended in trials if ended]
        if trials and not trials[-1][2]:  # the last, cut short (one a new start cut: left out)
            spans.append((trials[-1][0], None))
        return spans

    def centrings(self) -> dict[int, Message]:
        """Each trial's ``centered`` event, by its start event's log time: the end of the
        paper's trial, the event on the way of a pick (a trial that never centred: none)."""
        firsts = ((start, next((ev for ev in events if ev.data["event"] == "centered"), None))
                  for start, events, _ in self._trials())
        return {start.log_time: ev for start, ev in firsts if ev is not None}


MAGIC = b"\x89MCAP0\r\n"
GRASP_ENDS = ("lifted", "timeout", "abort")  # how a grasp trial ends


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _opt_num(v: Any) -> bool:
    return v is None or _num(v)


def _joints(d: dict[str, Any]) -> bool:
    j = d.get("joints")
    if not isinstance(j, list) or len(j) < 5:
        return False
    try:  # two reads of every arm message in a recording: kept to a few operations each
        positions = [x["position"] for x in j]
    except (TypeError, KeyError):  # an entry that is not an object, or has no position
        return False
    # int or float, not bool (JSON gives no subclasses); a finite sum: each finite (and
    # none so large that the sum overflows, which no angle in radians is)
    return all(type(p) in _NUMBER for p in positions) and math.isfinite(sum(positions))


_NUMBER = (int, float)


def _pair(v: Any) -> bool:
    return isinstance(v, list) and len(v) >= 2 and all(_num(x) for x in v)


# What hgtool's own readers use of each topic: a message without it (a damaged or foreign
# recording) is skipped and counted, so that no reader meets a missing key or a NaN.
WELL_FORMED: dict[str, Callable[[dict[str, Any]], bool]] = {
    "/trial": lambda d: (isinstance(d.get("event"), str) and isinstance(d.get("trial"), int)
                         and isinstance(d.get("place"), int)
                         and isinstance(d.get("guidance"), bool)
                         and _opt_num(d.get("elapsed_ms"))),
    "/vision/target": lambda d: "offset_u" in d and _opt_num(d["offset_u"])
    and _opt_num(d.get("offset_v")) and ((d["offset_u"] is None) == (d.get("offset_v") is None)),
    "/arm/command": _joints,
    "/arm/state": _joints,
    "/guidance/force": lambda d: _opt_num(d.get("fx")) and _opt_num(d.get("fy")),
    "/sim/truth": lambda d: _pair(d.get("object")) and _opt_num(d.get("object_yaw_deg"))
    and (d.get("object_px") is None or _pair(d.get("object_px"))),
    # a virtual-time run's holds its frame number only (the timings stay in memory)
    "/loop/timing": lambda d: isinstance(d.get("frame_seq"), int) and (
        "work_us" not in d or (_num(d.get("work_us")) and isinstance(d.get("stages_us"), dict)
                               and all(_num(v) for v in d["stages_us"].values()))),
}


def find_recordings(paths: Iterable[Path | str]) -> list[Path]:
    """MCAP files named directly, or found in folders (sorted, so the order is stable)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found.extend(sorted(p.rglob("*.mcap")))
        elif p.exists():
            found.append(p)
        else:
            raise BadInput(f"{p}: no such file or folder")
    if not found:
        raise BadInput("no recordings (*.mcap) found in " + ", ".join(map(str, paths)))
    return found


def check_mcap(path: Path) -> None:
    """BadInput, one line, unless ``path`` is readable and begins as an MCAP file does."""
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise BadInput(f"{path}: cannot read the recording: {exc.strerror}") from None
    if not head:
        raise BadInput(f"{path}: empty file")
    if head != MAGIC:
        raise BadInput(f"{path}: not an MCAP file")


@contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cycle collector off for the block, as it was after. A recording's messages
    are some ten containers each, none in a cycle: while they pile up, every collection
    walks all of them again for garbage they cannot be (a third of the time to read 300
    trials' topics). Reference counting still frees everything at once."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def read_recording(path: Path | str, topics: Iterable[str] | None = None,
                   tally: Callable[[str, int, bytes], None] | None = None) -> Recording:
    """Every message (JSON-decoded, in log-time order) and the metadata of a recording, in
    one pass (:mod:`hgtool.log.scan`): a file cut short is read up to its last complete
    chunk, a damaged chunk is skipped with a warning naming its offset, and a message that
    is not JSON is skipped and counted; ``complete`` is False for either.

    Args:
        path: the MCAP file.
        topics: decode only these (None: all).
        tally: called with (topic, log time, raw bytes) for every message of every topic,
            decoded or not, in file order (``inspect`` counts with it in the same pass).

    Raises:
        BadInput: the file cannot be read, or is not MCAP."""
    path = Path(path)
    wanted = set(topics) if topics is not None else None
    check_mcap(path)
    found = Scan()
    channels: dict[int, str] = {}
    schema_names: dict[int, str] = {}
    schemas: dict[str, str] = {}  # topic → its schema's name
    messages: list[Message] = []
    metadata: dict[str, dict[str, str]] = {}
    try:
        with gc_paused():
            # a tally sees every message; without one, the others are skipped in the scan
            for record in scan(path, found, wanted if tally is None else None):
                if isinstance(record, RawMessage):
                    topic = channels.get(record.channel_id)
                    if topic is None:
                        continue
                    if tally is not None:
                        tally(topic, record.log_time, record.data)
                    if wanted is not None and topic not in wanted:
                        continue
                    try:
                        data = orjson.loads(record.data)
                    except orjson.JSONDecodeError:  # also NaN, which strict JSON has not
                        found.malformed += 1
                        continue
                    check = WELL_FORMED.get(topic)
                    if not isinstance(data, dict) or (check is not None and not check(data)):
                        found.malformed += 1
                        continue
                    messages.append(Message(topic, record.log_time, data))
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    schemas.setdefault(record.topic, schema_names.get(record.schema_id, ""))
                elif isinstance(record, Schema):
                    schema_names[record.id] = record.name
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
    except OSError as exc:
        raise BadInput(f"{path}: cannot read the recording: {exc.strerror}") from None
    for damage in found.damage:
        log.warning("%s: skipped %s", path, damage)
    if found.malformed:
        log.warning("%s: skipped %d malformed message(s)", path, found.malformed)
    messages.sort(key=lambda m: m.log_time)  # stable: the file's order within a time
    return Recording(path, messages, metadata,
                     complete=found.complete and not found.damage and not found.malformed,
                     damage=found.damage, malformed=found.malformed, schemas=schemas)
