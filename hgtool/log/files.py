"""Writing files safely: never through a link, never over another file, never two writers.

Every file hgtool writes is either created new with ``O_EXCL | O_NOFOLLOW`` (a recording,
its disk reserve) or written to a private temporary file beside its destination and then
put in place in one step (``recover``'s output, figures): a link planted at the name is
never followed, and an existing file is replaced only when the user said ``--force``.
A recording being written holds an exclusive ``flock`` for as long as its writer lives,
so that ``recover`` can tell a live recording from a dead writer's.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from hgtool.errors import BadInput

RESERVE_SUFFIX = ".hgtool-reserve"


def timestamped(prefix: str) -> Path:
    """A default recording name: PREFIX-<date>-<time>.mcap in the current folder, or
    PREFIX-<date>-<time>-2.mcap (-3, ...) if a run begun in the same second has that name
    (a script starting runs one after another would otherwise stop at "already exists").
    The exclusive open still guards the name against a run that takes it meanwhile."""
    import datetime

    stem = datetime.datetime.now().strftime(f"{prefix}-%Y%m%d-%H%M%S")
    path, k = Path(f"{stem}.mcap"), 1
    while os.path.lexists(path):  # a link counts too: the recording is never written there
        k += 1
        path = Path(f"{stem}-{k}.mcap")
    return path


def create_new(path: Path, mode: int = 0o644) -> int:
    """A file descriptor of a new file at ``path``, opened for writing; FileExistsError if
    anything (a file, a link, a dangling link) is already there."""
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                   mode)


def lock(fd: int) -> bool:
    """Take the writer's exclusive lock on an open file (False if another process has it)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def being_written(path: Path) -> bool:
    """Whether a live hgtool writer holds ``path``'s lock."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def reserve_for(recording: Path) -> tuple[int, Path]:
    """A new, private reserve file beside a recording (its name is unguessable: nothing
    planted beforehand can be written through)."""
    fd, name = tempfile.mkstemp(prefix=f".{recording.name}.", suffix=RESERVE_SUFFIX,
                                dir=recording.parent)
    return fd, Path(name)


def reserves_of(recording: Path) -> list[Path]:
    """The reserve files a writer of ``recording`` may have left behind (regular files only)."""
    return [p for p in recording.parent.glob(f".{recording.name}.*{RESERVE_SUFFIX}")
            if p.is_file() and not p.is_symlink()]


def check_new(path: Path, force: bool = False, what: str = "--out",
              forceable: bool = True) -> None:
    """Refuse, before any work, an output path that cannot be written or would replace a
    file (unless ``force``); one line naming the path. ``forceable``: the command has a
    ``--force`` (a recording never has: it is never replaced)."""
    if path.is_dir():
        raise BadInput(f"{path}: is a folder; {what} expected a file name")
    if (path.exists() or path.is_symlink()) and not force:
        hint = "--force to replace it; " if forceable else f"choose another {what}; "
        raise BadInput(f"{path}: already exists ({hint}nothing was overwritten)")
    if path.is_symlink():
        raise BadInput(f"{path}: is a link; hgtool does not write through links")
    folder = path.parent
    if not folder.is_dir():
        raise BadInput(f"{path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BadInput(f"{path}: folder {folder} is not writable")


@contextlib.contextmanager
def replacing(path: Path, force: bool = False) -> Iterator[IO[bytes]]:
    """A private temporary file beside ``path``; when the block ends without an error it
    becomes ``path`` in one step (over an existing file only with ``force``, never through
    a link); on an error it is removed and ``path`` is untouched."""
    check_new(path, force)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    tmp = Path(name)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        if force:
            os.replace(tmp, path)  # atomic; a link at path is replaced, not followed
        else:
            try:
                os.link(tmp, path)  # atomic, and fails if anything appeared there meanwhile
                tmp.unlink()
            except FileExistsError:
                raise BadInput(f"{path}: appeared while it was being written; "
                               "nothing was replaced") from None
            except OSError:  # a filesystem without hard links
                check_new(path)
                os.rename(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_new(path: Path, text: str, force: bool = False) -> None:
    """A text file written through :func:`replacing`."""
    with replacing(path, force) as f:
        f.write(text.encode())

