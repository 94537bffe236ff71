"""The machine's other cores for training: fits that do not wait for one another, and the
held-out trials' dry runs.

With teacher forcing, level n of the hierarchy learns from the recorded angles of the
levels below it, so with the person as teacher (no rollouts) its nets and the hold net are
independent fits; the held-out trials' closed-loop runs are independent simulations.
:class:`Workers` runs such jobs in spawned processes, started before the recordings are
read, so that importing torch and the simulation there is done while the disk works
(once, in the fork server they are forked from, where the system has one). With
no workers a job runs in the caller. Every job is seeded and single-threaded: the model
and its figures are the same bytes whichever way they ran.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import multiprocessing.forkserver
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from typing import Any, Literal, TypeVar

T = TypeVar("T")

# what is worth a second process: below this many recorded bytes (about 60 trials of the
# simulated rig) a worker's start (about 2 s of imports) costs more than it saves
MIN_BYTES = 16 * 1024 * 1024

# what every job needs, imported once in the fork server the workers are forked from:
# torch, the torch._dynamo its first optimizer imports, and the simulation the held-out
# runs drive. Spawned, each worker imported them itself, 3.9 s of CPU a worker in the
# seconds the recordings are read on the same two cores.
PRELOAD = ["hgtool.learn.model", "torch._dynamo", "hgtool.replay"]


def _context() -> multiprocessing.context.BaseContext:
    """A fork server where there is one (a single-threaded process, started fresh, that
    forks the workers: this process may run threads, a progress display's, that fork
    would not copy safely); else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)  # no effect once this process's server runs
    return ctx


def _start() -> None:
    """A worker's start: Ctrl-C is the parent's to handle (it stops the workers), and the
    imports every job needs are done now, not in the first job."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import hgtool.learn.model as model
    import hgtool.replay  # noqa: F401  (the held-out trials' dry runs)

    model.warm_up()


def _ready() -> None:
    pass


def _end_fork_server(owner: int) -> None:
    """At this process's exit, end the fork server at once. Left to see the exit on its own,
    it finalizes an interpreter that holds torch (0.8 s of CPU) with this process's stdout
    and stderr still open: a pipe's reader (``hgtool train … | tee``) waited for it. It
    holds nothing to save, and no job runs by then (leaving ``with`` waits for them)."""
    pid = getattr(multiprocessing.forkserver._forkserver, "_forkserver_pid", None)
    if pid is None or os.getpid() != owner:  # none, or this is a child forked from its owner
        return
    try:
        if os.waitpid(pid, os.WNOHANG) == (0, 0):  # still this process's running child
            os.kill(pid, signal.SIGKILL)
    except OSError:  # gone already (and reaped): its number may be another process's now
        pass


def worker_count(asked: int | Literal["auto"], paths: Sequence[Path | str]) -> int:
    """How many worker processes ``--workers`` (``asked``) starts for these recordings
    (auto: :func:`auto_count` of their size)."""
    if asked != "auto":
        return asked
    from hgtool.log.reader import find_recordings

    return auto_count(sum(p.stat().st_size for p in find_recordings(paths)))


@contextlib.contextmanager
def _ctrl_c_kept_from_children() -> Iterator[None]:
    """SIGINT blocked in this thread while it starts processes, which inherit the mask: a
    terminal's Ctrl-C goes to the whole foreground group, and would otherwise end the fork
    server (or a spawned worker) in the middle of its imports with a traceback, before it
    ignores SIGINT itself. Here a Ctrl-C meanwhile waits, and arrives as the block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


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
            ctx = _context()
            self._pool = ProcessPoolExecutor(count, mp_context=ctx, initializer=_start)
            with _ctrl_c_kept_from_children():
                if ctx.get_start_method() == "forkserver":
                    # the server's imports run beside the reading; the workers are forked
                    # from it as the first jobs come (asking now would wait for its imports)
                    multiprocessing.forkserver.ensure_running()
                    atexit.unregister(_end_fork_server)  # once, however many pools came
                    atexit.register(_end_fork_server, os.getpid())
                else:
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
