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


def one_line_exit_2(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``hgtool ARGS``, which must fail as bad input does: exit code 2 and one line on
    stderr, hgtool's, without a traceback. The line."""
    code, _, err = run_cli(args, capsys)
    assert code == 2, (args, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hgtool") and "Traceback" not in err, \
        (args, err)
    return lines[0]


def wait_for(predicate: Callable[[], bool], timeout: float = 2.0) -> bool:
    """Poll PREDICATE until true or TIMEOUT s pass: for what another thread (a simulated
    device on a pty) does in its own time, instead of a fixed sleep that races it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return bool(predicate())


def view_from_above(rng: np.random.Generator, over: tuple[float, float] = (0.30, 0.02),
                    spread_m: float = 0.06, heights_m: tuple[float, float] = (0.03, 0.6),
                    fingers: float = 0.5) -> tuple[np.ndarray, list[np.ndarray]]:
    """A random camera pose looking down near ``over`` (base frame; any yaw, a height in
    ``heights_m``), and, with probability ``fingers``, two fingers in front of its lens (8
    corners each, base frame): views far, near, cut by the border and empty."""
    import math

    yaw = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = (over[0] + rng.normal(0, spread_m), over[1] + rng.normal(0, spread_m),
                   rng.uniform(*heights_m))
    # in the camera's frame, then in the base frame
    boxes = [np.array([[x, y, z] for x in (fx, fx + 0.01) for y in (0.02, 0.035)
                       for z in (0.02, 0.05)]) @ pose[:3, :3].T + pose[:3, 3]
             for fx in (-0.03, 0.02)] if rng.random() < fingers else []
    return pose, boxes
