"""The two kinds of failure a command reports, and their exit codes."""

from __future__ import annotations


class HgtoolError(Exception):
    """A failure that the CLI reports as one line, without a traceback."""

    exit_code = 1


class BadInput(HgtoolError):
    """Bad usage or bad input (a rig file, a recording, an option): exit 2."""

    exit_code = 2


class RunFault(HgtoolError):
    """A run-time failure (a device, the disk, an interrupted run): exit 1."""

    exit_code = 1
