"""Sessions of several simulated people, run side by side on the machine's cores.

Each simulated person is one seeded session on the simulated rig; the sessions share
nothing, so they run in separate processes and give the same results, in the same order,
whatever the number of processes. A session whose recording nobody will read (a study
that asks only for the trials' times) writes none: encoding it was near half the work.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hgtool.geometry import rig_geometry
from hgtool.guidance.law import LawMaker
from hgtool.log.memory import MemoryLog
from hgtool.rig import Rig
from hgtool.session import Hooks, RecordOptions, RecordResult, Session
from hgtool.trials import GuidanceMode, warn_of_rig


def _one(rig: Rig, opts: RecordOptions, recorded: bool) -> RecordResult:
    """One person's session; ``recorded``: to its file, else to a log that keeps nothing."""
    return Session(rig, opts, hooks=Hooks() if recorded else
                   Hooks(log=MemoryLog(()).opened)).run()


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
               done: Callable[[int], None] = lambda k: None,
               guidance_law: LawMaker | None = None) -> list[RecordResult]:
    """One session per seed, ``trials`` each, recorded to ``outs`` (one path per seed), or,
    without ``outs``, not recorded at all. ``done(k)`` after the k-th session ends.
    ``guidance_law``: another law than the rig's (it must pickle: a :class:`LawFile`, or a
    class or function defined at a module's top level)."""
    jobs = default_jobs(len(seeds)) if jobs is None else jobs
    recorded = outs is not None
    paths = list(outs) if outs is not None else [Path(f"person-{k + 1}.mcap")  # names only
                                                   for k in range(len(seeds))]
    # side by side the sessions already keep the cores busy: no writer process each
    opts = [RecordOptions(out=path, trials=trials, places=places, guidance=guidance,
                          seed=seed, command=command, writer_process=jobs <= 1,
                          guidance_law=guidance_law)
            for path, seed in zip(paths, seeds, strict=True)]
    if jobs <= 1:
        results = []
        for k, o in enumerate(opts):
            results.append(_one(rig, o, recorded))
            done(k + 1)
        return results
    # said here, once, rather than in every session's process
    warn_of_rig(rig, places, *rig_geometry(rig))
    with ProcessPoolExecutor(jobs, mp_context=_context()) as pool:
        futures = [pool.submit(_one, rig, o, recorded) for o in opts]
        results = []
        for k, f in enumerate(futures):
            results.append(f.result())
            done(k + 1)
        return results
