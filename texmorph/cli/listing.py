"""``texmorph ls``: the registered methods, metrics and splits, and the broken plugins."""

from __future__ import annotations

import argparse
import json
from typing import Any

from .common import EXIT_OK, data_dir_arg

__all__ = ["add_ls", "cmd_ls"]


def add_ls(sub: Any) -> None:
    ls = sub.add_parser("ls", help="list methods, metrics or splits (and broken plugins)")
    ls.add_argument("what", choices=["methods", "metrics", "splits"])
    ls.add_argument("--json", action="store_true", help="machine-readable output")
    data_dir_arg(ls)


def _config_fields(spec: Any) -> list[dict[str, Any]] | str:
    """A method's config fields (name, type, default), what `--set KEY=VALUE` accepts."""
    import dataclasses

    try:
        cfg = spec.make_config()
    except Exception as e:  # a broken plugin is listed, not fatal
        return f"unavailable: {type(e).__name__}: {e}"
    if not dataclasses.is_dataclass(cfg):
        return []
    out = []
    for f in dataclasses.fields(cfg):
        typ = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        default = getattr(cfg, f.name)
        out.append(
            {
                "name": f.name,
                "type": typ,
                "default": default
                if isinstance(default, (bool, int, float, str, type(None)))
                else (list(default) if isinstance(default, (list, tuple)) else repr(default)),
            }
        )
    return out


def cmd_ls(args: argparse.Namespace) -> int:
    from ..registry import registry

    group: Any = {"methods": registry.methods, "metrics": registry.metrics, "splits": registry.splits}[args.what]
    specs = group.all()
    rows: list[dict[str, Any]] = []
    for sid, spec in specs.items():
        row: dict[str, Any] = {
            "id": sid,
            "status": "ok",
            "description": spec.description,
            "version": spec.version,
            "origin": group.origin(sid),
        }
        if args.what == "methods":
            row["track"] = spec.track
            row["config"] = _config_fields(spec)
            try:  # the implementation module must at least be findable
                import importlib.util

                mod = spec.implementation.split(":")[0]
                if importlib.util.find_spec(mod) is None:
                    row["status"] = f"broken: implementation module {mod!r} not found"
            except (ImportError, ValueError) as e:
                row["status"] = f"broken: {e}"
        elif args.what == "metrics":
            row["direction"] = (
                "none (pair)" if spec.higher_is_better is None else "higher" if spec.higher_is_better else "lower"
            )
            row["scope"] = spec.scope
        else:
            row["pairs"] = spec.pairs
            row["resolution"] = "x".join(map(str, spec.resolution))
            row["K"] = spec.K
            row["groups"] = len(spec.groups)
            row["categories"] = len(spec.categories)
        rows.append(row)
    if args.what == "splits":
        from ..splits import custom_splits, data_dir

        built = custom_splits(data_dir(getattr(args, "data_dir", None)))
        rows += [{**r, "status": "ok (custom, built)"} for r in built]
    for br in group.broken:
        rows.append(
            {
                "id": br.id,
                "status": f"broken: {br.reason}",
                "description": "",
                "origin": f"{br.entry_point} ({br.distribution})",
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return EXIT_OK
    cols = {
        "methods": ["id", "track", "version", "status", "description"],
        "metrics": ["id", "direction", "version", "status", "description"],
        "splits": ["id", "pairs", "groups", "categories", "resolution", "K", "version", "status", "description"],
    }[args.what]
    table = [[str(r.get(c, "")) for c in cols] for r in rows]
    widths = [max([len(c)] + [len(t[i]) for t in table]) for i, c in enumerate(cols[:-1])]
    print("  ".join(c.upper().ljust(w) for c, w in zip(cols[:-1], widths)) + "  " + cols[-1].upper())
    for t in table:
        print("  ".join(v.ljust(w) for v, w in zip(t[:-1], widths)) + "  " + t[-1])
    return EXIT_OK
