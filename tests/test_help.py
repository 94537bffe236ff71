"""Every command's --help: it prints, its line in the command list is a short summary, its
paragraphs wrap to the terminal (typer's rich mode keeps a docstring's line breaks), and
rich markup drops no bracketed text ([arm], hgtool[foxglove])."""

from __future__ import annotations

import re
from typing import Any

import pytest
import typer.core
import typer.main
from typer.testing import CliRunner

from hgtool.cli import app

ROOT = typer.main.get_command(app)


def _commands(group: Any, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    found = []
    for name, sub in getattr(group, "commands", {}).items():
        found.append((*path, name))
        found += _commands(sub, (*path, name))
    return found


COMMANDS = _commands(ROOT)


def _command(path: tuple[str, ...]) -> Any:
    cmd = ROOT
    for name in path:
        cmd = cmd.commands[name]
    return cmd


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_a_command_is_listed_by_a_short_summary(path):
    """The command list shows the help's first paragraph: one sentence that fits a line."""
    summary = (_command(path).help or "").split("\n\n")[0]
    assert summary, f"hgtool {' '.join(path)} has no help"
    assert len(summary) <= 90, f"hgtool {' '.join(path)}: a summary of {len(summary)} characters"


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_every_help_prints(path):
    result = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "Usage: hgtool" in result.output


def _shown(text: str) -> str:
    """Help output as words: the panels' borders and the wrapping gone."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_rich_markup_eats_no_bracketed_text(path):
    """A rig file's table ([arm]) or a pip extra (hgtool[foxglove]) is shown as written
    (escaped as \\[ in the help text), not taken for a markup tag and dropped."""
    cmd = _command(path)
    texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
    wanted = [m.group(1) for t in texts for m in re.finditer(r"\\?(\[[^\[\]]*\])", t)]
    shown = _shown(CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "250"}).output)
    for text in wanted:
        assert " ".join(text.split()) in shown, f"hgtool {' '.join(path)} --help drops {text}"


def test_a_help_paragraph_wraps_to_the_terminal():
    """typer's rich mode keeps a docstring's line breaks; the CLI joins each paragraph."""
    out = CliRunner().invoke(app, ["export", "lerobot", "--help"], env={"COLUMNS": "80"}).output
    assert "guidance force and the target" in " ".join(out.split())
    lines = [line.strip() for line in out.splitlines() if line.strip()]
    # the paragraph's lines before its last are full, not stubs left by the source's breaks
    first = next(i for i, x in enumerate(lines) if x.startswith("The wrist"))
    last = next(i for i, x in enumerate(lines) if "hgtool[lerobot]" in x)
    assert last > first and all(len(x) > 60 for x in lines[first:last]), lines[first:last + 1]


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_a_flag_shows_no_type_as_if_it_took_a_value(path):
    """typer 0.29 would print ``--json <bool>``; a flag shows no type, an option that
    takes a value keeps its own."""
    out = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "200"}).output
    assert "<bool>" not in out, f"hgtool {' '.join(path)} --help"


def test_options_that_take_a_value_still_show_their_type():
    if not hasattr(typer.core.TyperOption, "display_type_rich"):
        pytest.skip("this typer shows no types in its help")
    out = CliRunner().invoke(app, ["record", "--help"], env={"COLUMNS": "200"}).output
    assert "<int range>" in out and "<file>" in out
    assert "--json " in out and "--help " in out
    top = " ".join(CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"}).output.split())
    assert "-v More diagnostics" in top  # a counted option (-vv) takes no value either
