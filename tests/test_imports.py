"""Modules that import each other (hgtool.rig re-exports hgtool.rig_file's readers; the CLI
modules register on one app) must import in any order: each one first, in a fresh
interpreter."""

import subprocess
import sys

import pytest

FIRST = ["hgtool.rig_file", "hgtool.rig", "hgtool.rig_arm", "hgtool.rig_sim",
         "hgtool.learn.dataset", "hgtool.export.lerobot", "hgtool.cli_learn", "hgtool.cli_bench",
         "hgtool.cli_tools", "hgtool.session", "hgtool.devices", "hgtool.sim.teacher",
         "hgtool.grasp_trial", "hgtool.sim.grasp_task", "hgtool.guidance.grasp_mapping"]


@pytest.mark.parametrize("module", FIRST)
def test_imports_first(module):
    subprocess.run([sys.executable, "-c", f"import {module}"], check=True, timeout=60)


def test_modules_stay_small_and_the_real_rig_needs_no_simulation():
    """No module over 400 lines, no class over 200; learn/, drivers/, guidance/ and log/
    import nothing from hgtool.sim (a real rig never loads the simulation)."""
    import ast
    from pathlib import Path

    root = Path(__file__).parent.parent / "hgtool"
    for path in root.rglob("*.py"):
        text = path.read_text()
        assert len(text.splitlines()) <= 400, path
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                assert node.end_lineno - node.lineno + 1 <= 200, (path, node.name)
            if path.parent.name in ("learn", "drivers", "guidance", "log") and \
                    isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("hgtool.sim"), (path, node.module)


def test_running_a_model_and_training_on_workers_load_no_torch():
    """A policy steps in numpy, and a training whose fits all run on workers does none
    here: replaying, reading a model and train's own process never import torch (1.4 s to
    import, 0.5 s to unload)."""
    code = ("import sys, hgtool.replay, hgtool.learn.policy, hgtool.learn.train, "
            "hgtool.sim.teacher, hgtool.cli_learn; assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_the_writer_process_imports_only_what_writing_needs():
    """A session waits for its writer's interpreter to start (docs/loop.md): it loads the
    writer, not the devices, the simulation, the arm's model or torch."""
    code = ("import sys, hgtool.log.writer_process; "
            "extra = sorted(m for m in sys.modules if m.startswith(('hgtool.drivers', "
            "'hgtool.sim', 'hgtool.arm_model', 'hgtool.session', 'torch'))); "
            "assert not extra, extra")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_reading_a_recording_imports_no_numpy():
    """inspect and recover read the file alone: numpy's import (about 0.1 s) is no part of
    what they take, so the message builders they share with the writer stay without it."""
    code = ("import sys, hgtool.cli, hgtool.cli_tools, hgtool.log.inspection, "
            "hgtool.log.reader, hgtool.log.scan, hgtool.log.schemas; "
            "assert 'numpy' not in sys.modules, 'numpy'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
