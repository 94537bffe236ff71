"""How fast recordings are read: ``inspect`` and ``recover`` against a plain streaming read
of the same file with mcap's own ``NonSeekingReader`` (every message, no decoding), in
one process, alternated, so that the machine's drift shows in both."""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader

from hgtool.log.inspection import inspect, recover


def plain_read(path: Path) -> int:
    """Every message of ``path`` through mcap's streaming reader (cut short: up to the cut)."""
    n = 0
    with path.open("rb") as f:
        try:
            for _ in NonSeekingReader(f).iter_messages(log_time_order=False):
                n += 1
        except Exception:
            pass
    return n


def bench_read(path: Path, repeats: int = 5, cut_at: float = 0.6) -> dict[str, Any]:
    """Median seconds of each reader over ``repeats`` alternated rounds, and the ratios."""
    with tempfile.TemporaryDirectory() as tmp:
        cut = Path(tmp) / "cut.mcap"
        data = path.read_bytes()
        cut.write_bytes(data[: int(len(data) * cut_at)])
        runs: dict[str, Callable[[int], object]] = {
            "plain read": lambda i: plain_read(path),
            "inspect": lambda i: inspect(path),
            "plain read, cut file": lambda i: plain_read(cut),
            "recover, cut file": lambda i: recover(cut, Path(tmp) / f"fixed-{i}.mcap"),
        }
        times: dict[str, list[float]] = {name: [] for name in runs}
        for i in range(repeats):
            for name, run in runs.items():
                t0 = time.perf_counter()
                run(i)
                times[name].append(time.perf_counter() - t0)
    med = {name: statistics.median(t) for name, t in times.items()}
    return {"file": str(path), "bytes": len(data), "repeats": repeats, "median_s": med,
            "inspect_over_read": med["inspect"] / med["plain read"],
            "recover_over_read": med["recover, cut file"] / med["plain read, cut file"]}
