"""How the commands' ``--help`` reads: two mends to typer's rich help."""

from __future__ import annotations

from inspect import cleandoc
from typing import Any

import typer


def reflow_help(group: typer.Typer) -> None:
    """Each command's help from its docstring, with each paragraph on one line: typer's
    rich mode keeps a docstring's line breaks, which leaves ragged lines in a terminal
    narrower than the source (a paragraph marked ``\\b`` keeps its lines, as in click)."""
    for info in group.registered_commands:
        doc = info.callback.__doc__ if info.callback is not None else None
        if info.help is None and doc:
            info.help = "\n\n".join(p if p.startswith("\b") else " ".join(p.split())
                                    for p in cleandoc(doc).split("\n\n"))
    for sub in group.registered_groups:
        if sub.typer_instance is not None:
            reflow_help(sub.typer_instance)


def untyped_flags() -> None:
    """Show a flag, or a counted option (``-vv``), with no type beside it. typer 0.29
    prints every option's type in the help, and a flag's as ``<bool>`` (``--json
    <bool>``, ``--help <bool>``; ``--verbose <int>``), which reads as if it took a value;
    click, and typer before 0.29, show nothing there. Options that take a value keep
    theirs (``--trials <int>``). Applied to typer's option class, so
    that typer's own flags (``--help``) read the same; a typer without the column is left
    as it is."""
    from typer.core import TyperOption

    shown = getattr(TyperOption, "display_type_rich", None)
    if shown is None or getattr(shown, "untyped_flags", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        return None if self.is_flag or self.count else shown(self, ctx)

    display_type_rich.untyped_flags = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]
