"""One pass over an MCAP file's data section that survives damage.

A recording may be cut short (the process died), or have a chunk whose bytes were
flipped, whose length is wrong, or that claims to unpack to a terabyte. :func:`scan`
reads the file once, in file order, and yields its schemas, channels, messages and
metadata: a chunk is unpacked only up to the size it declares (and only if that size is
sane), checked against its CRC, and parsed in full before any of its records is given
out, so a damaged chunk is skipped whole, with a :class:`Damage` naming its offset; after
a record whose length cannot be right, the scan looks for the next chunk that checks out
and goes on from there. The mcap library parses the records; this module only decides
what to trust.
"""

from __future__ import annotations

import mmap
import struct
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import NamedTuple

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata, Schema

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK = 256 * 1024 * 1024  # hgtool writes 1 MiB chunks; nothing sane is near this
_HEAD = struct.Struct("<BQ")  # opcode, record length
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_MESSAGE = struct.Struct("<HIQQ")  # channel, sequence, log time, publish time
_COMPRESSIONS = ("zstd", "lz4", "")


class RawMessage(NamedTuple):  # a tuple: made a third as fast as a frozen dataclass
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True)
class Damage:
    offset: int
    reason: str

    def __str__(self) -> str:
        return f"offset {self.offset}: {self.reason}"


@dataclass
class Scan:
    """What a scan found besides the records: how the file ended, and what it skipped."""

    complete: bool = False  # the data section ended properly (its DataEnd record was read)
    damage: list[Damage] = field(default_factory=list)
    malformed: int = 0  # messages skipped by the caller (undecodable payloads)


Record = Schema | Channel | RawMessage | Metadata


class _Bad(Exception):
    pass


def _unpack(mm: mmap.mmap, pos: int, length: int) -> bytes:
    """The records of the chunk whose body is mm[pos:pos+length], unpacked and checked."""
    if length < _CHUNK.size + 12:
        raise _Bad("a chunk too short to be one")
    _start, _end, size, crc = _CHUNK.unpack_from(mm, pos)
    p = pos + _CHUNK.size
    (clen,) = struct.unpack_from("<I", mm, p)
    if clen > 8:
        raise _Bad("a chunk with an unknown compression")
    compression = bytes(mm[p + 4 : p + 4 + clen]).decode("ascii", "replace")
    p += 4 + clen
    (dlen,) = struct.unpack_from("<Q", mm, p)
    p += 8
    if compression not in _COMPRESSIONS:
        raise _Bad(f"a chunk with an unknown compression {compression!r}")
    if p + dlen != pos + length:
        raise _Bad("a chunk whose sizes do not add up")
    if size > MAX_CHUNK:
        raise _Bad(f"a chunk that claims {size} bytes unpacked (at most {MAX_CHUNK})")
    packed = mm[p : p + dlen]
    try:
        if compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(packed, max_output_size=size)
        elif compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(packed)
        else:
            data = packed
    except Exception as exc:  # zstd and lz4 raise their own error types
        raise _Bad(f"a chunk that does not unpack ({exc})") from None
    if len(data) != size:
        raise _Bad(f"a chunk that unpacks to {len(data)} bytes, not the {size} it declares")
    if crc and zlib.crc32(data) != crc:
        raise _Bad("a chunk whose CRC does not match")
    return data


class _Topics:
    """Which channels' messages a scan gives out: those of ``topics``, by the channel ids
    learnt from the Channel records on the way (each comes before its messages); ``ids``
    None: every channel's."""

    def __init__(self, topics: Collection[str] | None) -> None:
        self.topics = frozenset(topics or ())
        self.ids: set[int] | None = None if topics is None else set()

    def learn(self, record: Record) -> None:
        if self.ids is not None and isinstance(record, Channel) and record.topic in self.topics:
            self.ids.add(record.id)


def _chunk_records(data: bytes, wanted: _Topics) -> list[Record]:
    """Every record of an unpacked chunk (of its messages, only the ``wanted`` ones), or
    _Bad if any of them is damaged."""
    out: list[Record] = []
    pos, end = 0, len(data)
    ids = wanted.ids
    try:
        while pos < end:
            opcode, length = _HEAD.unpack_from(data, pos)
            body = pos + _HEAD.size
            if body + length > end:
                raise _Bad("a record inside a chunk runs past its end")
            if opcode == Opcode.MESSAGE:
                channel, seq, log_time, publish_time = _MESSAGE.unpack_from(data, body)
                if ids is None or channel in ids:  # the others are not even sliced out
                    out.append(RawMessage(channel, seq, log_time, publish_time,
                                          data[body + _MESSAGE.size : body + length]))
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                stream = ReadDataStream(BytesIO(data[body : body + length]))
                record = Schema.read(stream) if opcode == Opcode.SCHEMA else Channel.read(stream)
                wanted.learn(record)
                out.append(record)
            pos = body + length
    except (struct.error, ValueError, UnicodeDecodeError, McapError) as exc:
        raise _Bad(f"a damaged record inside a chunk ({exc or type(exc).__name__})") from None
    return out


def _resync(mm: mmap.mmap, pos: int) -> int | None:
    """The offset of the next chunk after ``pos`` that unpacks and checks out."""
    size = len(mm)
    while True:
        pos = mm.find(bytes([Opcode.CHUNK]), pos + 1)
        if pos < 0 or pos + _HEAD.size > size:
            return None
        _, length = _HEAD.unpack_from(mm, pos)
        if pos + _HEAD.size + length <= size:
            try:
                _unpack(mm, pos + _HEAD.size, length)
                return pos
            except (_Bad, struct.error):
                pass


def scan(path: Path, found: Scan, topics: Collection[str] | None = None) -> Iterator[Record]:
    """The data section's schemas, channels, messages (only those of ``topics``, or all
    for None) and metadata, in file order; what ended the scan, and any damage skipped on
    the way, go into ``found``."""
    with path.open("rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            return
        try:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # an empty mapping: the file is only the magic
            return
    with mm:
        yield from _walk(mm, found, _Topics(topics))


def _walk(mm: mmap.mmap, found: Scan, wanted: _Topics) -> Iterator[Record]:
    pos, size = len(MAGIC), len(mm)
    while pos + _HEAD.size <= size:
        opcode, length = _HEAD.unpack_from(mm, pos)
        body, nxt = pos + _HEAD.size, pos + _HEAD.size + length
        if nxt > size:  # a record that runs past the end: cut short, or a bad length
            again = _resync(mm, pos)
            if again is None:
                return  # the usual case: the process died while writing this record
            found.damage.append(Damage(pos, f"a record (opcode 0x{opcode:02x}) whose length "
                                            "runs past the end of the file"))
            pos = again
            continue
        try:
            if opcode == Opcode.CHUNK:
                records = _chunk_records(_unpack(mm, body, length), wanted)
                yield from records
            elif opcode == Opcode.METADATA:
                yield Metadata.read(ReadDataStream(BytesIO(mm[body:nxt])))
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                stream = ReadDataStream(BytesIO(mm[body:nxt]))
                record = Schema.read(stream) if opcode == Opcode.SCHEMA else Channel.read(stream)
                wanted.learn(record)
                yield record
            elif opcode == Opcode.MESSAGE:
                channel, seq, log_time, publish_time = _MESSAGE.unpack_from(mm, body)
                if wanted.ids is None or channel in wanted.ids:
                    yield RawMessage(channel, seq, log_time, publish_time,
                                     mm[body + _MESSAGE.size : nxt])
            elif opcode == Opcode.DATA_END:
                found.complete = True
                return
            elif opcode == 0 or Opcode.DATA_END < opcode < 0x80:  # 0x80+: private records
                raise _Bad(f"an unknown record type 0x{opcode:02x}")
        except (_Bad, struct.error, ValueError, UnicodeDecodeError, McapError) as exc:
            found.damage.append(Damage(pos, str(exc) if isinstance(exc, _Bad)
                                       else f"a damaged record ({exc or type(exc).__name__})"))
            if opcode != Opcode.CHUNK or not _plausible(mm, nxt):  # its length is suspect
                again = _resync(mm, pos)
                if again is None:
                    return
                pos = again
                continue
        pos = nxt


def _plausible(mm: mmap.mmap, pos: int) -> bool:
    """Whether a record could start at ``pos`` (or the file end there)."""
    if pos + _HEAD.size > len(mm):
        return pos <= len(mm)
    opcode, length = _HEAD.unpack_from(mm, pos)
    return 0 < opcode <= Opcode.DATA_END and pos + _HEAD.size + length <= len(mm)
