"""The MCAP file's records, written by foxglove-sdk's MCAP writer: the MCAP authors' own,
in Rust, about 0.6× the CPU of the pure-Python ``mcap`` writer for the same bytes
(``hgtool bench writer``). hgtool hands it a file it opened itself (created new, locked,
with its disk reserve: :class:`hgtool.log.guarded_file.GuardedFile`), so every guarantee of the
recording stays hgtool's; this module only turns records into bytes.

Chunks are zstd-compressed by one thread (``compression_threads=0``): the writer's own,
so that compression never takes the second core from the loop. Each message gets its
channel's next sequence number (from 1) and publish time = log time, as hgtool has always
recorded them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, BinaryIO, cast

import foxglove
from foxglove import mcap

CHUNK_SIZE = 1024 * 1024


class McapSink:
    """An MCAP file being written into ``file`` (anything with write, seek and flush)."""

    def __init__(self, file: BinaryIO | Any, profile: str = "") -> None:
        self._ctx = foxglove.Context()  # this file's own: no other sink sees its channels
        options = mcap.MCAPWriteOptions(compression=mcap.MCAPCompression.Zstd,
                                        chunk_size=CHUNK_SIZE, compression_threads=0,
                                        profile=profile)
        self._writer = foxglove.open_mcap(file, context=self._ctx, writer_options=options)
        self._schemas: dict[tuple[str, str, bytes], foxglove.Schema] = {}

    def channel(self, topic: str, message_encoding: str, schema_name: str = "",
                schema_encoding: str = "", schema_data: bytes = b"",
                metadata: dict[str, str] | None = None) -> foxglove.Channel:
        """A channel to :meth:`write` on (its records go into the file with its first message)."""
        key = (schema_name, schema_encoding, schema_data)
        schema = None
        if schema_name:
            schema = self._schemas.setdefault(key, foxglove.Schema(
                name=schema_name, encoding=schema_encoding, data=schema_data))
        return foxglove.Channel(topic, message_encoding=message_encoding, schema=schema,
                                context=self._ctx, metadata=metadata or None)

    def __enter__(self) -> McapSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def logger(channel: foxglove.Channel) -> Callable[[bytes, int], None]:
        """``(data, log_time) → None`` for ``channel``, as cheap as a call gets: its Rust
        binding straight (``Channel.log`` checks the encoding in Python first, half the cost
        of a message), where this foxglove-sdk has one."""
        base = getattr(channel, "base", None)
        if base is not None and callable(getattr(base, "log", None)):
            return cast(Callable[[bytes, int], None], base.log)
        return lambda data, log_time: channel.log(data, log_time=log_time)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self._writer.write_metadata(name, values)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the file: a crash loses no more."""
        self._writer.flush()

    def close(self) -> None:
        """The summary and footer: a complete, indexed file."""
        self._writer.close()
