"""The machine's other cores for training: fits that do not wait for one another, and the
held-out trials' dry runs.

With teacher forcing, level n of the hierarchy learns from the recorded angles of the
levels below it, so with the person as teacher (no rollouts) its nets and the hold net are
independent fits; the held-out trials' closed-loop runs are independent simulations.
:class:`Workers` runs such jobs in spawned processes, started before the recordings are
read, so that importing torch and the simulation there is done while the disk works. With
no workers a job runs in the caller. Every job is seeded and single-threaded: the model
and its figures are the same bytes whichever way they ran.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")

# what is worth a second process: below this many recorded bytes (about 60 trials of the
# simulated rig) a worker's start (about 2 s of imports) costs more than it saves
MIN_BYTES = 16 * 1024 * 1024


def _start() -> None:
    """A worker's start: Ctrl-C is the parent's to handle (it stops the workers), and the
    imports every job needs are done now, not in the first job."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import hgtool.learn.model as model
    import hgtool.replay  # noqa: F401  (the held-out trials' dry runs)

    model.warm_up()


def _ready() -> None:
    pass


def auto_count(recorded_bytes: int) -> int:
    """How many workers ``--workers auto`` starts for recordings of that size: one per core,
    two at most (the jobs come in pairs), none for small ones or on one core."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return min(2, cores or 1) if recorded_bytes >= MIN_BYTES and (cores or 1) > 1 else 0


class Workers:
    """``count`` spawned worker processes (0: jobs run in the caller, as they are
    submitted). Leaving ``with`` stops them, waiting for the jobs already running."""

    def __init__(self, count: int = 0) -> None:
        self._pool: ProcessPoolExecutor | None = None
        if count > 0:
            self._pool = ProcessPoolExecutor(count, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_start)
            for _ in range(count):  # start them all now: their imports overlap the reading
                self._pool.submit(_ready)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def submit(self, fn: Callable[..., T], *args: Any) -> Future[T]:
        """Run ``fn(*args)`` (a module-level function, its arguments picklable) in a worker,
        or here and now without workers."""
        if self._pool is not None:
            return self._pool.submit(fn, *args)
        done: Future[T] = Future()
        try:
            done.set_result(fn(*args))
        except Exception as exc:  # as a worker would: raised by result()
            done.set_exception(exc)
        return done

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
