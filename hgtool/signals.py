"""Ctrl-C and SIGTERM: both end a run the same safe way, and neither cuts the ending short.

A service manager, ``kill`` or a closing terminal send SIGTERM; a person presses Ctrl-C
(SIGINT). Both become :class:`KeyboardInterrupt` in the main thread, so every command's
safe ending (force to zero, arm held and parked, the recording closed) runs for either.
While that ending runs, further signals are only noted and raised after it
(:func:`deferred`): a second Ctrl-C must not leave a half-written file. An exchange with
another process is :func:`held` whole: a message cut in half would garble all that
follows it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType

HANDLED = (signal.SIGINT, signal.SIGTERM)
last_signal: str | None = None  # the name of the signal that interrupted the run, if any
_ours = 0  # how many of this module's handlers are in place, nested (main thread)
_noted: list[int] | None = None  # while a held block runs under one of them: its signals


def _interrupt(signum: int, frame: FrameType | None) -> None:
    global last_signal
    last_signal = signal.Signals(signum).name
    raise KeyboardInterrupt


@contextmanager
def _handling(handler: Callable[[int, FrameType | None], None]) -> Iterator[None]:
    """``handler`` for SIGINT and SIGTERM while the block runs (main thread only: signals
    reach no other), the handlers before restored after it."""
    global _ours
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if _noted is not None:  # a held block runs: it raises the signal again after it
            _noted.append(signum)
        else:
            handler(signum, frame)

    before = {sig: signal.signal(sig, on_signal) for sig in HANDLED}
    _ours += 1
    try:
        yield
    finally:
        _ours -= 1
        for sig, old in before.items():
            signal.signal(sig, old)


@contextmanager
def installed() -> Iterator[None]:
    """While the block runs, SIGTERM (and SIGINT) raise KeyboardInterrupt, remembering
    which it was."""
    global last_signal
    last_signal = None
    if threading.current_thread() is threading.main_thread() and hasattr(signal, "SIGXFSZ"):
        # past a file-size limit a write fails (EFBIG) instead of killing the process
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    with _handling(_interrupt):
        yield


def reason() -> str:
    """How the run was interrupted, for its one-line fault."""
    return "interrupted (SIGTERM)" if last_signal == "SIGTERM" else "interrupted (Ctrl-C)"


@contextmanager
def deferred(say: Callable[[str], None] | None = None) -> Iterator[None]:
    """Run the block to its end whatever signals arrive; if any did, raise
    KeyboardInterrupt after it."""
    got: list[int] = []

    def note(signum: int, frame: FrameType | None) -> None:
        global last_signal
        if not got and say is not None:
            say("finishing the safe ending first (the force is off, the arm is held)")
        got.append(signum)
        last_signal = last_signal or signal.Signals(signum).name

    with _handling(note):
        yield
    if got:
        raise KeyboardInterrupt


@contextmanager
def held() -> Iterator[None]:
    """Let the block finish before SIGINT or SIGTERM act: one that arrives meanwhile is
    raised again after it, to the handler that was there before (so inside
    :func:`deferred` it is only noted, outside it ends the run as usual)."""
    global _noted
    if threading.current_thread() is not threading.main_thread() or _noted is not None:
        yield  # signals reach only the main thread; an outer held block raises them after
        return
    if _ours:
        # this module's handler is in place: it notes the signal instead of swapping the
        # handlers (four calls of signal.signal, 35 us: a writer's hand-over holds each send)
        _noted = []
        try:
            yield
        finally:
            noted, _noted = _noted, None
            for signum in dict.fromkeys(noted):
                signal.raise_signal(signum)
        return
    got: list[int] = []

    def note(signum: int, frame: FrameType | None) -> None:
        got.append(signum)

    try:
        with _handling(note):
            yield
    finally:
        for signum in dict.fromkeys(got):
            signal.raise_signal(signum)
