"""What every command shares: the exit codes, the common options and the helpers behind them.

Plugin commands (entry-point group ``texmorph.commands``) use these too, so that their
``--data-dir``, ``--no-progress`` and id lists read like the built-in commands'.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable

from ..errors import TexmorphError

__all__ = [
    "EXIT_OK",
    "EXIT_PAIR_FAILED",
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "data_dir_arg",
    "no_progress_arg",
    "executor_args",
    "shows_progress",
    "progress_bar",
    "csv_ids",
    "overrides",
    "metric_specs",
    "ray_options",
    "load_split_shown",
    "warnings_as_lines",
]

EXIT_OK, EXIT_PAIR_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: texmorph itself failed (a bug): one line on stderr, the traceback in a crash log
EXIT_INTERNAL = 3
#: Ctrl-C: finished work is kept, the same command resumes
EXIT_INTERRUPTED = 130


def data_dir_arg(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--data-dir", help="where splits are built and cached (default: $TEXMORPH_HOME or ~/.cache/texmorph)"
    )


def no_progress_arg(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--no-progress", action="store_true", help="no progress bars")


def executor_args(sp: argparse.ArgumentParser, unit: str) -> None:
    g = sp.add_argument_group("where the work runs (docs/cluster.md)")
    g.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help=f"local: here, one after another (default); ray: one Ray task per {unit} (pip install 'texmorph[ray]')",
    )
    g.add_argument(
        "--address",
        help="with --executor ray: an existing Ray cluster ('auto', HOST:PORT, "
        "ray://HOST:10001); default: start a local Ray on this machine",
    )
    g.add_argument(
        "--workers",
        type=int,
        help="with --executor ray and no --address: CPU slots of the local Ray (default: this machine's cores)",
    )
    g.add_argument(
        "--node-wait",
        type=float,
        metavar="SECONDS",
        help="with --executor ray: how long tasks wait while no alive node can run them (a lost "
        "node) before they fail as TaskLost (default 300)",
    )
    if unit.startswith("object preparation"):
        g.add_argument(
            "--resources",
            metavar="cpus=N,gpus=N,memory_mb=N",
            help="with --executor ray: what each task asks for, instead of the method spec's",
        )


def shows_progress(args: argparse.Namespace) -> bool:
    """Progress bars unless ``--no-progress`` (commands without the flag always show them)."""
    return not getattr(args, "no_progress", False)


def progress_bar(desc: str, show: bool) -> Any:
    """A tqdm bar and the ``progress(done, total, msg)`` callback that drives it."""
    from tqdm.auto import tqdm

    bar = tqdm(desc=desc, unit="view", dynamic_ncols=True, disable=not show)

    def cb(done: float, total: float, msg: str) -> None:
        bar.total = int(total)
        bar.n = done
        bar.set_postfix_str(msg[:70])
        bar.refresh()

    return bar, cb


def csv_ids(s: str | None) -> list[str] | None:
    """The ids of a comma-separated option; None when the option is not given. A value that
    names nothing (``--metrics ,``) is refused: it would otherwise mean "all" or "none"."""
    if s is None:
        return None
    items = [x.strip() for x in s.split(",") if x.strip()]
    if not items:
        raise TexmorphError(
            f"{s!r} names no id: give comma-separated ids, e.g. --metrics mse_ssim,delta_e "
            "(`texmorph ls metrics`) or --pairs PAIR,PAIR"
        )
    return items


def overrides(items: list[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items as a dict (the values still strings)."""
    out = {}
    for it in items:
        if "=" not in it:
            raise TexmorphError(f"--set expects KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = v
    return out


def metric_specs(ids: list[str] | None) -> list[Any]:
    """The specs of ``ids`` (all registered when None); no registered metric at all is an error."""
    from ..registry import registry

    specs = registry.metric_specs(ids)
    if not specs:
        raise TexmorphError("no metrics are registered; is texmorph installed (pip install -e .)?")
    return specs


def ray_options(args: argparse.Namespace) -> Any:
    """The RayOptions of ``--executor ray`` (None for local); --address/--workers without it are refused."""
    from ..executor import RayOptions

    if args.executor != "ray":
        given = [
            f"--{k.replace('_', '-')}"
            for k in ("address", "workers", "resources", "node_wait")
            if getattr(args, k, None) is not None
        ]
        if given:
            raise TexmorphError(f"{' and '.join(given)} apply to --executor ray only (now --executor {args.executor})")
        return None
    from ..executor import parse_resources

    res = getattr(args, "resources", None)
    wait = {} if args.node_wait is None else {"node_wait_s": args.node_wait}
    return RayOptions(
        address=args.address, workers=args.workers, resources=parse_resources(res) if res else None, **wait
    )


def load_split_shown(name: str, data_dir: str | None, show: bool) -> Any:
    """``load_split`` with a message and a progress bar when a registered split is built first."""
    from ..splits import data_dir as ddir
    from ..splits import load_split, pending_build

    data = ddir(data_dir)
    spec = pending_build(name, data)
    if spec is None:
        return load_split(name, data)
    print(f"building split {spec.id!r} (first use) into {data}", file=sys.stderr)
    bar, cb = progress_bar(f"build {spec.id}", show)
    try:
        return load_split(name, data, progress=cb)
    finally:
        bar.close()


def warnings_as_lines(command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """The command's warnings (a refused bundle, rows that cannot be compared) as one
    ``texmorph CMD: warning: ...`` line each on stderr, not Python's file:line form."""
    import functools

    @functools.wraps(command)
    def run(args: argparse.Namespace) -> int:
        import warnings

        with warnings.catch_warnings():
            warnings.showwarning = lambda message, *_, **__: print(
                f"texmorph {args.command}: warning: {message}", file=sys.stderr
            )
            return command(args)

    return run
