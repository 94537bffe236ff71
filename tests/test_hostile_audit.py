"""The whole hostile-input audit (tests/audit_hostile.py, 741 runs through the CLI's entry
point), in the test run: every input answered in one line with the expected exit code."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from audit_hostile import audit


def test_every_hostile_input_gets_one_line_and_the_expected_exit():
    table, bad = audit()
    assert sum(sum(c.values()) for c in table.values()) >= 700  # as broad as the 443
    assert bad == []
    assert all(set(c) == {"one line"} for c in table.values())
