"""Modules that import each other (hgtool.rig re-exports hgtool.rig_file's readers; the CLI
modules register on one app) must import in any order: each one first, in a fresh
interpreter."""

import subprocess
import sys

import pytest

FIRST = ["hgtool.rig_file", "hgtool.rig", "hgtool.learn.dataset", "hgtool.export.lerobot",
         "hgtool.cli_learn", "hgtool.cli_bench", "hgtool.cli_tools", "hgtool.session",
         "hgtool.devices", "hgtool.sim.teacher"]


@pytest.mark.parametrize("module", FIRST)
def test_imports_first(module):
    subprocess.run([sys.executable, "-c", f"import {module}"], check=True, timeout=60)
