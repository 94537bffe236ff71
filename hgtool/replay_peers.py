"""The runs a replay at new places is compared with, beside it on the other core.

``replay --dry-run --places K`` (and ``--task grasp``) runs the model at K new places, then
the simulated person and the hand-written baseline at the same places: three simulations
that do not wait for one another, the last two kept in memory on one core each.
:class:`Peers` runs those two (:class:`hgtool.replay.PeerRuns`,
:class:`hgtool.replay_grasp.PeerPicks`) in a fresh interpreter (``python -m
hgtool.replay_peers``, as the recording's writer process is started: multiprocessing's
spawn would run a caller's unguarded script again) while the caller runs the model, and
hands back what they return. Every run is seeded, so the figures are the ones the same
runs give one after the other (tested). The process keeps the caller's end of its stdin
open while it works: when that closes (the caller ended, even by SIGKILL), so does it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import subprocess
import sys
import threading
from typing import IO, Any, Generic, Protocol, TypeVar

from hgtool.errors import portable

log = logging.getLogger(__name__)
T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)


class Runs(Protocol[T_co]):
    """Runs to be made in the peers' process: a picklable object of a module's top level."""

    def run(self) -> T_co: ...


class Peers(Generic[T]):
    """``runs.run()`` in a process of its own, started now; :meth:`result` waits for what
    it returns. Leaving ``with`` (or :meth:`close`) ends the process if it still runs."""

    def __init__(self, runs: Runs[T]) -> None:
        self._runs = runs
        # a session of its own: a terminal's Ctrl-C is the caller's, which then ends this
        self._proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, start_new_session=True)
        stdin: IO[bytes] | None = self._proc.stdin
        assert stdin is not None
        try:  # stdin stays open: while it is, the process knows its caller is there
            stdin.write(pickle.dumps(runs, protocol=pickle.HIGHEST_PROTOCOL))
            stdin.flush()
        except OSError:  # it ended at once: result() makes the runs here
            pass

    def __enter__(self) -> Peers[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def result(self) -> T:
        """What the runs returned; raised, what they raised. A process that ended with no
        answer (it could not import hgtool, say, or was killed) leaves the runs to be made
        here, as a writer process that does not start leaves the file to a thread."""
        assert self._proc.stdout is not None
        data = self._proc.stdout.read()
        code = self._proc.wait()
        try:
            ok, value = pickle.loads(data)
        except Exception:
            log.warning("the replay's peers ended with no result (exit code %s): their runs "
                        "are made here", code)
            return self._runs.run()
        if not ok:
            raise value
        return value  # type: ignore[no-any-return]

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        for pipe in (self._proc.stdin, self._proc.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):  # a broken pipe: it had ended
                    pipe.close()


def _end_with_caller() -> None:
    """Wait for the caller's end of stdin to close, then end at once: a caller that is
    gone (killed, even by SIGKILL, which it cannot pass on) waits for no result."""
    sys.stdin.buffer.read()
    os._exit(1)


def main(watch_caller: bool = False) -> None:
    runs: Runs[Any] = pickle.load(sys.stdin.buffer)
    if watch_caller:
        threading.Thread(target=_end_with_caller, daemon=True).start()
    stdout, sys.stdout = sys.stdout, sys.stderr  # what the runs print cannot mix in
    answer: tuple[bool, Any]
    try:
        answer = (True, runs.run())
    except Exception as exc:  # the caller raises it, as if it had run the runs itself
        answer = (False, portable(exc))
    finally:
        sys.stdout = stdout
    stdout.buffer.write(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))


if __name__ == "__main__":
    main(watch_caller=True)
    # the watcher still holds stdin's lock inside its read (the caller keeps its end open
    # until it has the answer): the interpreter's shutdown would wait for that lock and
    # abort ("could not acquire lock for <stdin> at interpreter shutdown"); with the
    # answer written there is nothing left to finalize
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
