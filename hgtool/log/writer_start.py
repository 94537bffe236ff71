"""Starting the recording's writer process, ahead of the recording it will write.

Kept apart from :mod:`hgtool.log.writer_process` and light to import (the standard
library only), so that ``hgtool record`` can start the writer's interpreter before it
imports the session's own modules: the two import side by side, on the two cores.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
from collections.abc import Iterator
from multiprocessing.connection import Connection


class WriterDidNotStart(RuntimeError):
    """The writer process ended before it opened the file (an interpreter that cannot
    import hgtool, say): nothing was created, and a writer thread can take its place."""


class WriterProcess:
    """A writer process started ahead of its recording: a fresh interpreter (``python -m``,
    not multiprocessing's spawn: that would run a caller's unguarded script again), in a
    session of its own (a terminal's Ctrl-C is the loop's to handle, and the loop then
    closes the file). It takes 0.2–0.3 s to import what it needs, so it is started before
    the world is built (by a session) or before the session's modules are imported (by
    ``hgtool record``), and the file is opened through it after
    (:class:`~hgtool.log.writer_process.ProcessLog`). Closed unused, it ends as its socket
    does; closing it again does nothing.

    Raises: WriterDidNotStart when no interpreter could be started."""

    def __init__(self) -> None:
        ours, theirs = socket.socketpair()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "hgtool.log.writer_process", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as exc:
            ours.close()
            raise WriterDidNotStart(f"the recording's writer process could not be started "
                                    f"({exc.strerror or exc})") from None
        finally:
            theirs.close()
        self.conn = Connection(ours.detach())

    def __enter__(self) -> WriterProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.conn.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@contextlib.contextmanager
def started_ahead(wanted: bool) -> Iterator[WriterProcess | None]:
    """A writer process started now if ``wanted`` (None if not, or if none can start; the
    session then starts or falls back as it would), closed on leaving."""
    writer = None
    if wanted:
        with contextlib.suppress(WriterDidNotStart):
            writer = WriterProcess()
    try:
        yield writer
    finally:
        if writer is not None:
            writer.close()
