"""The recording's file: created new and locked, with disk space kept in reserve beside it,
and the MCAP writer's many small writes gathered before they go to the OS."""

from __future__ import annotations

import errno
import os
import resource
from pathlib import Path
from typing import Any

from hgtool.log import files

RESERVE_BYTES = 4 * 1024 * 1024
BUFFER_BYTES = 64 * 1024  # writes gathered before they go to the OS (a few hundred a chunk)


class GuardedFile:
    """The recording's file, with disk space kept in reserve so that it can still be
    finished when the disk fills up.

    On "no space left", the reserve is released and the same write completes, so the MCAP
    writer never sees a half-written record; ``full`` then tells the session to stop, and
    the summary and footer go into the freed space. ``disk`` stands in for the filesystem
    in tests (see ``hgtool.sim.faults.SimDisk``).

    The MCAP writer writes a chunk's records one by one (most under 500 bytes) and asks
    where it is between them; those writes are gathered here, up to ``BUFFER_BYTES``, and
    handed to the OS together, before any seek and at every :meth:`flush` (the MCAP writer
    flushes when it closes a chunk, so a crash still loses no more than the open chunk).
    """

    def __init__(self, path: Path, disk: Any = None, reserve_bytes: int = RESERVE_BYTES) -> None:
        self.path, self.disk, self.reserve_bytes = path, disk, reserve_bytes
        # never over a file, never through a link; locked while this writer lives
        self.file = os.fdopen(files.create_new(path), "wb", buffering=0)
        if not files.lock(self.file.fileno()):
            self.file.close()
            raise OSError(errno.EAGAIN, "another process holds it")
        self.reserve: Path | None = None
        self.full: OSError | None = None
        self._pending = bytearray()  # written, not yet handed to the OS
        # a file-size limit (ulimit -f) is a full disk that comes at a known size: stop
        # while the summary still fits under it
        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        self.size_limit = None if soft == resource.RLIM_INFINITY else soft - reserve_bytes
        try:
            fd, self.reserve = files.reserve_for(path)
            with os.fdopen(fd, "wb") as r:
                r.write(bytes(reserve_bytes))
        except OSError:  # no room even for the reserve: carry on without one
            self.release()

    def _take(self, size: int) -> None:
        if self.disk is not None:
            self.disk.take(size)

    def write(self, data: bytes) -> int:
        if (self.size_limit is not None and self.full is None
                and self.tell() + len(data) > self.size_limit):
            self.full = OSError(errno.EFBIG, "the file-size limit (ulimit -f) is near")
        self._pending += data
        if len(self._pending) >= BUFFER_BYTES:
            self._write_pending()
        return len(data)

    def _write_pending(self) -> None:
        view = memoryview(self._pending)
        try:
            while view:
                try:
                    self._take(len(view))
                    n = self.file.write(view)
                except OSError as exc:
                    if exc.errno != errno.ENOSPC or self.reserve is None:
                        raise
                    self.full = exc
                    self.release()
                    continue
                view = view[n:]
        finally:
            view.release()
        self._pending.clear()

    def release(self) -> None:
        if self.reserve is not None:
            self.reserve.unlink(missing_ok=True)
            self.reserve = None
            if self.disk is not None:
                self.disk.free(self.reserve_bytes)

    def tell(self) -> int:
        return self.file.tell() + len(self._pending)

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        if offset == 0 and whence == os.SEEK_CUR:  # "where am I": asked after every record
            return self.tell()
        self._write_pending()
        return self.file.seek(offset, whence)

    def flush(self) -> None:
        """Everything written so far, to the OS (the file itself is unbuffered)."""
        self._write_pending()

    def close(self) -> None:
        try:
            self._write_pending()
        finally:
            self.file.close()
            self.release()
