"""Sessions of several simulated people, run side by side on the machine's cores.

Each simulated person is one seeded session on the simulated rig; the sessions share
nothing, so they run in separate processes and give the same results, in the same order,
whatever the number of processes.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hgtool.rig import Rig
from hgtool.session import RecordOptions, RecordResult, Session
from hgtool.trials import GuidanceMode


def _one(rig: Rig, opts: RecordOptions) -> RecordResult:
    return Session(rig, opts).run()


def _context() -> multiprocessing.context.BaseContext:
    """fork where it is safe (Linux, no other thread running here: a copy of this process,
    with nothing to import again, and no ``if __name__ == "__main__"`` asked of a caller's
    script); else spawn, a fresh interpreter per worker."""
    if sys.platform == "linux" and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def default_jobs(sessions: int) -> int:
    return max(1, min(sessions, os.cpu_count() or 1))


def run_people(rig: Rig, guidance: GuidanceMode, seeds: Sequence[int], *, trials: int = 20,
               places: int | None = None, outs: Sequence[Path] | None = None,
               command: str = "hgtool bench", jobs: int | None = None,
               done: Callable[[int], None] = lambda k: None) -> list[RecordResult]:
    """One session per seed, ``trials`` each, recorded to ``outs`` (one path per seed), or
    to a temporary folder that is removed. ``done(k)`` after the k-th session ends."""
    jobs = default_jobs(len(seeds)) if jobs is None else jobs
    with tempfile.TemporaryDirectory() as tmp:
        paths = list(outs) if outs is not None else [Path(tmp) / f"person-{k + 1}.mcap"
                                                       for k in range(len(seeds))]
        # side by side the sessions already keep the cores busy: no writer process each
        opts = [RecordOptions(out=path, trials=trials, places=places, guidance=guidance,
                              seed=seed, command=command, writer_process=jobs <= 1)
                for path, seed in zip(paths, seeds, strict=True)]
        if jobs <= 1:
            results = []
            for k, o in enumerate(opts):
                results.append(_one(rig, o))
                done(k + 1)
            return results
        with ProcessPoolExecutor(jobs, mp_context=_context()) as pool:
            futures = [pool.submit(_one, rig, o) for o in opts]
            results = []
            for k, f in enumerate(futures):
                results.append(f.result())
                done(k + 1)
            return results
