"""The runs a replay at new places is compared with, beside it on the other core.

``replay --dry-run --places K`` judges the model at K new places, then the simulated person
and the hand-written visual servo at the same places: three simulations that do not wait
for one another, the last two kept in memory on one core each. :class:`Peers` runs those
two in a fresh interpreter (``python -m hgtool.replay_peers``, as the recording's writer
process is started: multiprocessing's spawn would run a caller's unguarded script again)
while the caller runs the model, and hands back their judgements. Every run is seeded, so
the figures are the ones the same runs give one after the other (tested).
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING, Any

from hgtool.errors import RunFault, portable
from hgtool.rig import PlaceCfg, Rig

if TYPE_CHECKING:
    from hgtool.replay import Outcomes


@dataclass(frozen=True)
class PeerRuns:
    """What to run: the person (and, with ``baseline``, the visual servo) at ``spots``,
    ``steps`` frames each, from ``seed``; ``command`` names them in their faults."""

    rig: Rig
    spots: list[PlaceCfg]
    steps: int
    seed: int
    baseline: bool
    command: str

    def run(self) -> tuple[Outcomes, Outcomes | None]:
        """The person's judged runs, and the visual servo's (None without ``baseline``)."""
        from hgtool.replay import judged_at, visual_servo

        person = judged_at(self.rig, self.spots, self.steps, self.seed, None, self.command)
        servo = judged_at(self.rig, self.spots, self.steps, self.seed, visual_servo(self.rig),
                          self.command) if self.baseline else None
        return person, servo


class Peers:
    """``runs`` in a process of their own, started now; :meth:`result` waits for them.
    Leaving ``with`` (or :meth:`close`) ends the process if it still runs."""

    def __init__(self, runs: PeerRuns) -> None:
        # a session of its own: a terminal's Ctrl-C is the caller's, which then ends this
        self._proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, start_new_session=True)
        stdin: IO[bytes] | None = self._proc.stdin
        assert stdin is not None
        try:
            stdin.write(pickle.dumps(runs, protocol=pickle.HIGHEST_PROTOCOL))
            stdin.close()
        except OSError:  # it ended at once: result() says so
            pass

    def __enter__(self) -> Peers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def result(self) -> tuple[Outcomes, Outcomes | None]:
        assert self._proc.stdout is not None
        data = self._proc.stdout.read()
        code = self._proc.wait()
        try:
            ok, value = pickle.loads(data)
        except Exception:
            raise RunFault(f"the simulated person's and the visual servo's runs ended with no "
                           f"result (exit code {code})") from None
        if not ok:
            raise value
        return value  # type: ignore[no-any-return]

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        if self._proc.stdout is not None:
            self._proc.stdout.close()


def main() -> None:
    runs: PeerRuns = pickle.load(sys.stdin.buffer)
    answer: tuple[bool, Any]
    try:
        answer = (True, runs.run())
    except Exception as exc:  # the caller raises it, as if it had run the runs itself
        answer = (False, portable(exc))
    sys.stdout.buffer.write(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))


if __name__ == "__main__":
    main()
