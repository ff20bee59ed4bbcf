"""The `texmorph` command line: one module per command family, the plugin commands found by
entry point (group ``texmorph.commands``: ``fit``, ``leaderboard``, ``site``, ``study``,
``study-score`` come from the plugin packages this way, as a third party's would).

Exit codes:

* 0 success;
* 1 the run finished but some pair failed (recorded in the results), or ``verify`` found
  damaged pairs;
* 2 bad input (unknown id, invalid submission, refused overwrite, a path that cannot be
  written, a plugin command that cannot be loaded), and argparse's usage errors;
* 3 an internal error of texmorph or of a plugin (a bug), or of the machine (a full disk, an
  unexpected I/O error): one line on stderr, for a bug the traceback in a crash log
  (``$TEXMORPH_HOME/logs/crash-*.txt``);
* 130 interrupted (Ctrl-C): finished work is kept, the same command resumes.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, Callable, Sequence, cast

from .. import __version__
from ..errors import TexmorphError
from . import building, evaluation, listing, methods, morphing, submissions
from .common import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK, EXIT_PAIR_FAILED
from .plugins import PLUGIN_COMMANDS_GROUP, CommandSpec, load_command, plugin_command_names

__all__ = [
    "main",
    "COMMANDS",
    "CommandSpec",
    "PLUGIN_COMMANDS_GROUP",
    "EXIT_OK",
    "EXIT_PAIR_FAILED",
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
]

#: the built-in commands, in the order ``texmorph --help`` lists them: (name, add its parser, run it)
_BUILTIN: tuple[tuple[str, Callable[[Any], None], Callable[[argparse.Namespace], int]], ...] = (
    ("ls", listing.add_ls, listing.cmd_ls),
    ("build", building.add_build, building.cmd_build),
    ("show", building.add_show, building.cmd_show),
    ("eval", evaluation.add_eval, evaluation.cmd_eval),
    ("morph", morphing.add_morph, morphing.cmd_morph),
    ("export", building.add_export, building.cmd_export),
    ("score", submissions.add_score, submissions.cmd_score),
    ("validate", submissions.add_validate, submissions.cmd_validate),
    ("pack", submissions.add_pack, submissions.cmd_pack),
    ("verify", building.add_verify, building.cmd_verify),
    ("test-method", methods.add_test_method, methods.cmd_test_method),
    ("install-method", methods.add_install_method, methods.cmd_install_method),
    ("new-method", methods.add_new_method, methods.cmd_new_method),
    ("view", morphing.add_view, morphing.cmd_view),
)
#: what runs each built-in command (tests replace entries to provoke failures)
COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {name: run for name, _, run in _BUILTIN}


def _plugins_for(argv: Sequence[str]) -> dict[str, CommandSpec | TexmorphError | None]:
    """The plugin commands this call needs loaded: the one it runs, or all for the help listing
    (None: only the name is needed; a TexmorphError: it cannot be loaded)."""
    first = argv[0] if argv else ""
    names = [n for n in plugin_command_names() if n not in COMMANDS]  # a built-in name wins
    every = first not in COMMANDS and first not in names and first != "--version"
    out: dict[str, CommandSpec | TexmorphError | None] = {}
    for name in names:
        if every or name == first:
            try:
                out[name] = load_command(name)
            except TexmorphError as e:
                out[name] = e
        else:
            out[name] = None
    return out


def _parser(plugins: dict[str, CommandSpec | TexmorphError | None]) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="texmorph",
        description="texmorph: the open benchmark for textured 3D morphing. Build splits, run methods, "
        "score predictions, print paper tables.",
        epilog="Data (built splits, caches) lives in $TEXMORPH_HOME (default ~/.cache/texmorph) or --data-dir.",
    )
    p.add_argument("--version", action="version", version=f"texmorph {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for _, add, _ in _BUILTIN:
        add(sub)
    for name, spec in plugins.items():
        if isinstance(spec, CommandSpec) and spec.arguments is not None:
            spec.arguments(sub.add_parser(name, help=spec.help))
            continue
        help_text = spec.help if isinstance(spec, CommandSpec) else (f"broken: {spec}" if spec else None)
        pc = sub.add_parser(name, help=help_text, add_help=False)  # it parses its own arguments
        pc.add_argument("args", nargs=argparse.REMAINDER)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    plugins = _plugins_for(argv)
    first = argv[0] if argv else ""
    if first in plugins:
        spec = plugins[first]
        if isinstance(spec, TexmorphError):
            print(f"texmorph {first}: error: {spec}", file=sys.stderr)
            return EXIT_BAD_INPUT
        if spec is not None and spec.arguments is None:  # it parses its own arguments (REMAINDER drops a --flag)
            own = spec
            return _guarded(first, lambda: int(own.function()(argv[1:])), argv, None)
    parser = _parser(plugins)
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_BAD_INPUT
    if args.command in COMMANDS:
        run = COMMANDS[args.command]
        return _guarded(args.command, lambda: int(run(args)), argv, getattr(args, "data_dir", None))
    command = cast(CommandSpec, plugins[args.command])  # loaded by _plugins_for: it is the command of this call
    return _guarded(args.command, lambda: int(command.function()(args)), argv, getattr(args, "data_dir", None))


def _guarded(command: str, call: Callable[[], int], argv: Sequence[str], data_dir: str | None) -> int:
    """Run a command, its failures mapped to the exit codes of this module's docstring."""
    try:
        return call()
    except TexmorphError as e:
        print(f"texmorph {command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as e:
        import errno

        if e.errno in (errno.ENOTDIR, errno.EEXIST, errno.EISDIR, errno.ENAMETOOLONG):
            # e.g. --out below a regular file: the path given cannot be a folder
            where = e.filename or "a path"
            print(
                f"texmorph {command}: error: cannot write {where}: {e.strerror} (a part of the path is a file "
                "where a folder is needed, or the reverse); choose another --out",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
        if e.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)):
            where = e.filename or "a file"
            print(
                f"texmorph {command}: error: cannot write {where}: {e.strerror}. Free some space, or choose a "
                f"data folder (--data-dir or TEXMORPH_HOME, now {data_dir or 'the default'}) and an --out on "
                "another disk; finished work is kept, the same command resumes",
                file=sys.stderr,
            )
            return EXIT_INTERNAL
        if e.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
            return _internal_error(command, e, argv, data_dir)  # not the user's input: a bug or the machine's
        where = e.filename or "a file"
        print(
            f"texmorph {command}: error: cannot write {where}: {e.strerror}. Choose a writable data folder "
            f"with --data-dir or TEXMORPH_HOME (now {data_dir or 'the default'}), and a "
            "writable --out",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(
            f"\ntexmorph {command}: interrupted; finished work is kept, re-run the same command to resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except Exception as e:  # a bug of texmorph (or of a plugin): not a failed pair, not bad input
        return _internal_error(command, e, argv, data_dir)


def _internal_error(command: str, e: BaseException, argv: Sequence[str], data_dir: str | None) -> int:
    log = _crash_log(argv, data_dir)
    print(
        f"texmorph {command}: internal error: {type(e).__name__}: {e}\n"
        f"  the traceback is in {log}; please report it with that file",
        file=sys.stderr,
    )
    return EXIT_INTERNAL


def _crash_log(argv: Sequence[str], data_dir: str | None) -> str:
    """Write the current exception's traceback to a crash log; returns its path."""
    import tempfile
    import time
    import traceback

    text = (
        f"texmorph {__version__}, {time.strftime('%Y-%m-%d %H:%M:%S')}\n$ texmorph {' '.join(argv)}\n\n"
        + traceback.format_exc()
    )
    for folder in (
        Path(data_dir or os.environ.get("TEXMORPH_HOME", "~/.cache/texmorph")).expanduser() / "logs",
        Path(tempfile.gettempdir()),
    ):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"crash-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
            path.write_text(text)
            return str(path)
        except OSError:
            continue
    sys.stderr.write(text)
    return "(could not be written; printed above)"


if __name__ == "__main__":
    sys.exit(main())
