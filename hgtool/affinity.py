"""A simulated run's two busy parts on cores of their own (Linux).

In virtual time the loop's thread and the writer process are each busy for the whole run.
Left to the scheduler they move between the cores and wake on each other's, and each move
leaves a core's caches to the other's data: on the 2-core machine the loop's thread took
less CPU a tick with the two kept apart in each of five alternated pairs (up to 14 %
less), and the runs were faster (docs/loop.md). :class:`cores_apart` keeps the loop's
thread on the core it is on and the writer on the others, for a run, and gives the thread
its cores back after. Two runs side by side still share out: each thread keeps the core
the scheduler had put it on.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def cpu_now() -> int | None:
    """The core the calling thread is on (Linux: ``/proc/thread-self/stat``), or None."""
    try:
        stat = Path("/proc/thread-self/stat").read_text()
    except OSError:
        return None
    fields = stat.rpartition(")")[2].split()  # the name before it may hold spaces
    return int(fields[36]) if len(fields) > 36 else None  # field 39, "processor"


class cores_apart:
    """For a ``with`` block: the calling thread on the core it is on, process ``pid`` (the
    writer, and the threads it starts after) on the other cores this process may use;
    the thread's own cores as before after. Nothing where affinity cannot be set (not
    Linux) or where only one core is allowed."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self._allowed: set[int] | None = None

    def __enter__(self) -> cores_apart:
        if not hasattr(os, "sched_setaffinity"):
            return self
        allowed = os.sched_getaffinity(0)
        here = cpu_now()
        if here is None or here not in allowed or len(allowed) < 2:
            return self
        try:
            os.sched_setaffinity(self.pid, allowed - {here})
            os.sched_setaffinity(0, {here})
        except OSError as exc:  # the writer gone already, or a policy that refuses
            log.debug("the loop and the writer share the cores (%s)", exc)
            return self
        self._allowed = allowed
        return self

    def __exit__(self, *exc: object) -> None:
        if self._allowed is not None:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(0, self._allowed)
            self._allowed = None
