"""Commands that packages contribute (entry-point group ``texmorph.commands``), found like
third-party methods: from entry-point metadata, the code imported only when the command runs.

An entry point resolves to a :class:`CommandSpec` (a cheap record, in a module that imports
little), or, the older form, to a function ``command(argv: list[str]) -> int`` that parses
its own arguments (its help line is then ``provided by module:function``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any, Callable

from ..errors import TexmorphError

__all__ = ["CommandSpec", "PLUGIN_COMMANDS_GROUP", "plugin_command_names", "load_command"]

PLUGIN_COMMANDS_GROUP = "texmorph.commands"


@dataclass(frozen=True)
class CommandSpec:
    """A ``texmorph`` subcommand: its help line, its options and the function that runs it.

    ``arguments(parser)`` adds the options to the command's own ``argparse`` subparser; the
    command then runs as ``run(args: argparse.Namespace) -> int`` inside the CLI's error
    handling (the exit codes of :mod:`texmorph.cli`). With ``arguments=None`` it gets the raw
    ``run(argv: list[str]) -> int`` and parses its own arguments."""

    help: str
    run: str  # "module:function", imported when the command runs
    arguments: Callable[[argparse.ArgumentParser], None] | None = None

    def __post_init__(self) -> None:
        if ":" not in self.run:
            raise TexmorphError(f"command: run must be 'module:function', got {self.run!r}")

    def function(self) -> Callable[[Any], int]:
        from ..loading import import_object

        return import_object(self.run, what="command")


def plugin_command_names() -> dict[str, str]:
    """``{name: "module:attr"}`` of the plugin commands, from entry-point metadata only (nothing is imported)."""
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=PLUGIN_COMMANDS_GROUP)}


def load_command(name: str) -> CommandSpec:
    """The plugin command ``name`` as a :class:`CommandSpec` (a bare function is wrapped)."""
    from importlib.metadata import entry_points

    eps = {ep.name: ep for ep in entry_points(group=PLUGIN_COMMANDS_GROUP)}
    try:
        obj = eps[name].load()
    except Exception as e:
        raise TexmorphError(f"command {name!r} ({eps[name].value}) cannot be loaded: {e}") from e
    if isinstance(obj, CommandSpec):
        return obj
    if callable(obj):
        return CommandSpec(help=f"provided by {eps[name].value}", run=eps[name].value)
    raise TexmorphError(
        f"command {name!r} ({eps[name].value}) resolves to {type(obj).__name__}, expected a CommandSpec or a function"
    )
