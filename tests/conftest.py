import time
from collections.abc import Callable

import numpy as np
import pytest

from hgtool.guidance.vision import Detector
from hgtool.rig import Rig
from hgtool.sim.world import SimWorld


@pytest.fixture
def rig() -> Rig:
    return Rig()


@pytest.fixture
def world(rig: Rig) -> SimWorld:
    return SimWorld(rig, seed=7, t0=0.0)


@pytest.fixture
def detector(rig: Rig) -> Detector:
    return Detector.for_rig(rig)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``hgtool ARGS`` in-process through the real entry point; (exit code, stdout, stderr)."""
    import sys

    from hgtool.cli import main

    old = sys.argv
    sys.argv = ["hgtool", *args]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = old
    out, err = capsys.readouterr()
    return code, out, err


def wait_for(predicate: Callable[[], bool], timeout: float = 2.0) -> bool:
    """Poll PREDICATE until true or TIMEOUT s pass: for what another thread (a simulated
    device on a pty) does in its own time, instead of a fixed sleep that races it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return bool(predicate())
