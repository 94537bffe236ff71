"""How much CPU the recording's writer costs: the same ticks' messages, already encoded,
written through :class:`hgtool.log.writer.McapLog` and through foxglove-sdk's own MCAP
writer (the MCAP authors', in Rust), alternated in one process. CPU time of the whole
process (every thread: the writer's, and foxglove's compression threads), so that work
moved off the calling thread still counts."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader

from hgtool.log.schemas import SCHEMAS, TOPICS
from hgtool.log.sink import CHUNK_SIZE
from hgtool.log.writer import McapLog

Message = tuple[str, int, bytes]


def first_ticks(path: Path, ticks: int) -> list[list[Message]]:
    """The recording's messages (topic, log time, bytes) grouped by tick, a tick beginning
    at each ``/camera/image``, for its first ``ticks`` frames."""
    out: list[list[Message]] = []
    with path.open("rb") as f:
        for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
            if channel.topic not in TOPICS:
                continue
            if channel.topic == "/camera/image":
                if len(out) == ticks:
                    break
                out.append([])
            if out:
                out[-1].append((channel.topic, message.log_time, message.data))
    return out


def through_mcaplog(ticks: list[list[Message]], out: Path) -> None:
    with McapLog(out, {"bench": "writer"}, blocking=True) as log:
        for tick in ticks:
            log.put(tick)


def through_foxglove(ticks: list[list[Message]], out: Path) -> None:
    import foxglove
    from foxglove import mcap

    ctx = foxglove.Context()
    options = mcap.MCAPWriteOptions(compression=mcap.MCAPCompression.Zstd, chunk_size=CHUNK_SIZE)
    writer = foxglove.open_mcap(out, context=ctx, writer_options=options)
    channels = {topic: foxglove.Channel(topic, message_encoding="json",
                                        schema=foxglove.Schema(name=schema, encoding="jsonschema",
                                                               data=_schema_bytes(schema)),
                                        context=ctx)
                for topic, schema in TOPICS.items()}
    writer.write_metadata("hgtool", {"bench": "writer"})
    flushed = ticks[0][0][1] if ticks and ticks[0] else 0
    for tick in ticks:
        for topic, t_ns, data in tick:
            channels[topic].log(data, log_time=t_ns)
        if tick and tick[0][1] - flushed >= 1_000_000_000:  # a chunk a second, as McapLog
            writer.flush()
            flushed = tick[0][1]
    writer.close()


def _schema_bytes(name: str) -> bytes:
    import json

    return json.dumps(SCHEMAS[name]).encode()


def bench_writer(recording: Path, ticks: int = 3000, repeats: int = 11) -> dict[str, Any]:
    """Median process CPU seconds of each writer over ``repeats`` alternated rounds."""
    data = first_ticks(recording, ticks)
    messages = sum(len(t) for t in data)
    runs = {"McapLog": through_mcaplog, "foxglove-sdk": through_foxglove}
    cpu: dict[str, list[float]] = {name: [] for name in runs}
    sizes: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            for name, run in runs.items():
                out = Path(tmp) / f"{name}-{i}.mcap"
                c0 = time.process_time()
                run(data, out)
                cpu[name].append(time.process_time() - c0)
                sizes[name] = out.stat().st_size
                out.unlink()
    med = {name: statistics.median(c) for name, c in cpu.items()}
    return {"recording": str(recording), "ticks": len(data), "messages": messages,
            "payload_bytes": sum(len(m[2]) for t in data for m in t), "repeats": repeats,
            "cpu_s": med, "file_bytes": sizes,
            "mcaplog_over_foxglove": med["McapLog"] / med["foxglove-sdk"]}
