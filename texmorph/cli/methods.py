"""``texmorph test-method``, ``install-method`` and ``new-method``: a method checked, its environment
made, its skeleton written."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import TexmorphError
from .common import EXIT_BAD_INPUT, EXIT_OK, data_dir_arg, load_split_shown, no_progress_arg, overrides, shows_progress

__all__ = [
    "add_test_method",
    "cmd_test_method",
    "add_install_method",
    "cmd_install_method",
    "add_new_method",
    "cmd_new_method",
]


def add_test_method(sub: Any) -> None:
    tm = sub.add_parser("test-method", help="conformance checklist for a method (built-in or plugin)")
    tm.add_argument("method", help="method id, or the path of an external method's .toml file")
    tm.add_argument("--split", default="test", help="split to try it on (default: test)")
    tm.add_argument("--pair", help="pair id (default: the split's first)")
    tm.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of the method's config (repeatable)",
    )
    tm.add_argument(
        "--no-order-check",
        action="store_true",
        help="skip the check that a pair's frames do not depend on the pair prepared before it "
        "(it prepares the method twice more)",
    )
    data_dir_arg(tm)
    no_progress_arg(tm)


def add_install_method(sub: Any) -> None:
    im = sub.add_parser(
        "install-method",
        help="create (once) the virtualenv that an external method's TOML file "
        "declares in [env], in $TEXMORPH_HOME/envs/ (eval: on first use)",
    )
    im.add_argument("method", help="an external method: its .toml file, or its id when $TEXMORPH_METHOD_FILES lists it")
    im.add_argument("--force", action="store_true", help="create the environment again")


def add_new_method(sub: Any) -> None:
    nm = sub.add_parser(
        "new-method",
        help="write the skeleton of a new method (spec, implementation, test; or a "
        "TOML file and a program) that passes test-method as written",
    )
    nm.add_argument("name", help="the method's id ([a-z0-9][a-z0-9_-]*)")
    nm.add_argument(
        "--external",
        action="store_true",
        help="an external method: NAME.toml and a program, morph.py, "
        "run in its own virtualenv (default: a plugin package)",
    )
    nm.add_argument(
        "--track",
        choices=["multiview", "image-pair"],
        default="multiview",
        help="multiview: sees the input views (default); image-pair: the endpoint images",
    )
    nm.add_argument("--out", help="the folder to write (default: ./NAME)")


def cmd_test_method(args: argparse.Namespace) -> int:
    from ..conformance import check_method
    from ..registry import registry

    spec = registry.method(args.method)
    split = load_split_shown(args.split, args.data_dir, shows_progress(args))
    print(f"texmorph test-method {spec.id} ({spec.track}, v{spec.version}) on {split.id}")
    marks = {"pass": "PASS", "warn": "WARN", "fail": "FAIL"}
    checks = check_method(
        spec,
        split,
        args.pair,
        overrides=overrides(args.set),
        order_check=not args.no_order_check,
        report=lambda c: print(f"  {marks[c.status]}  {c.name}" + (f": {c.detail}" if c.detail else "")),
    )
    failed = [c for c in checks if c.status == "fail"]
    print(
        f"{len(checks) - len(failed)}/{len(checks)} checks passed without failure"
        + (f"; {len(failed)} failed" if failed else "")
    )
    return EXIT_BAD_INPUT if failed else EXIT_OK


def cmd_install_method(args: argparse.Namespace) -> int:
    from ..external import ExternalSpec, environment_dir, install_environment
    from ..registry import registry

    spec = registry.method(args.method)
    if not isinstance(spec, ExternalSpec) or spec.program is None:
        raise TexmorphError(
            f"method {spec.id!r} is not an external method (a .toml file): it comes with its "
            "package, which pip installs"
        )
    if spec.program.environment is None:
        print(
            f"method {spec.id!r} declares no [env] table: it runs with {spec.program.python or 'its command'} "
            "as it is; nothing to install"
        )
        return EXIT_OK
    had = (environment_dir(spec.program.environment) / "texmorph-env.json").is_file()
    python = install_environment(spec, force=args.force)
    print(
        f"method {spec.id!r}: {'environment already there' if had and not args.force else 'environment ready'}: "
        f"{python.parent.parent} ({{python}} = {python})"
    )
    return EXIT_OK


def cmd_new_method(args: argparse.Namespace) -> int:
    from ..skeleton import write_skeleton

    out = Path(args.out or args.name)
    files = write_skeleton(args.name, out, track=args.track, external=args.external)
    kind = "an external method" if args.external else "a plugin package"
    print(f"wrote {kind} for {args.name!r} ({args.track}) into {out}/:")
    for f in files:
        print(f"  {f.relative_to(out)}")
    if args.external:
        print(f"next: texmorph test-method {out / (args.name + '.toml')}   (creates its virtualenv on first use)")
    else:
        print(f"next: pip install -e {out} && texmorph test-method {args.name}")
    return EXIT_OK
