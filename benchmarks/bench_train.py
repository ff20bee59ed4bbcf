"""SemMorph3D's training (``train_pair``) timed side by side with another checkout's, on the
scaffolds of a split's pairs.

    .venv/bin/python benchmarks/bench_train.py [--split mini] [--pairs plate-bowl,dog-cow]
        [--threads 2] [--repeat 1] [--set KEY=VALUE ...] [--baseline CHECKOUT] [--json out.jsonl]

Each pair is trained ``--repeat`` times by each checkout, alternately (baseline, current,
baseline, ...), each training in its own process, with the same config (``semmorph3d``'s,
with ``--set`` overrides as ``texmorph eval --set`` takes them) and the same scaffolds: the
fits and scaffolds come from the caches under ``$TEXMORPH_HOME`` (one ``texmorph eval`` of
the pair fills them; missing ones are built first, in this process, before any timing). A
row reports the training's wall and CPU seconds (``getrusage`` of the child: all its
threads), the seconds per step, the final loss and its terms, and Pi's entropy (nats, mean
over rows) and coverage (the share of target vertices that are some source vertex's
argmax), so that a faster training can be checked to train the same thing. Without
``--baseline`` only this checkout is timed.

The figure to read is the ratio of the two columns of one run: the machine's load moves
seconds from one run to the next.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def _config(sets: list[str]):
    """``semmorph3d``'s config with the ``--set`` overrides, parsed as ``texmorph eval --set`` parses them."""
    from texmorph.cli.common import overrides
    from texmorph.registry import registry

    return registry.method("semmorph3d").make_config(overrides(sets))


def _scaffolds(split_id: str, pair_id: str, cfg) -> list:
    """Both scaffolds of the pair, through the fit and scaffold caches the method uses."""
    from texmorph.splits import load_split
    from texmorph_gaussians.fitting import PRESETS, fit_endpoints
    from texmorph_methods.fits import default_cache_dir
    from texmorph_methods.semmorph3d.method import cache_dir
    from texmorph_methods.semmorph3d.scaffold import build_scaffold

    split = load_split(split_id)
    pair = split.pair(pair_id)
    fcfg = dataclasses.replace(PRESETS[cfg.fit_preset], background=tuple(split.background))
    ends = fit_endpoints(pair.source, pair.target, fcfg, default_cache_dir(), lambda *_: None)
    sc_dir = cache_dir("scaffolds")
    return [
        build_scaffold(g, list(cap.cameras), cfg, sc_dir, fid)
        for g, cap, fid in zip(ends.gaussians, (pair.source, pair.target), ends.ids)
    ]


def child(args: argparse.Namespace) -> int:
    """One training in this process; its row as one JSON line to ``--json``."""
    import numpy as np
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    from texmorph_methods.semmorph3d.train import train_pair

    cfg = _config(args.set)
    src, tgt = _scaffolds(args.split, args.pairs, cfg)
    before = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    traj = train_pair(src, tgt, cfg)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    pi = traj.pi.double()
    entropy = float(-(pi * torch.log(pi.clamp_min(1e-30))).sum(1).mean())
    coverage = float(np.unique(pi.argmax(1).numpy()).size / pi.shape[1])
    last = traj.history[-1]
    row = {
        "pair": args.pairs,
        "threads": torch.get_num_threads(),
        "steps": len(traj.history),
        "seconds": wall,
        "cpu_seconds": cpu,
        "ms_per_step": 1000 * wall / max(1, len(traj.history)),
        "loss": last["loss"],
        **{k: last[k] for k in ("align", "align_reverse", "arap", "geo") if k in last},
        "pi_entropy": entropy,
        "pi_coverage": coverage,
    }
    with open(args.json, "a") as f:
        f.write(json.dumps(row) + "\n")
    return 0


def _run(env: dict, args: argparse.Namespace, pair: str) -> dict | None:
    with tempfile.NamedTemporaryFile("r", suffix=".jsonl") as out:
        cmd = [sys.executable, __file__, "--child", "--split", args.split, "--pairs", pair, "--json", out.name]
        cmd += ["--threads", str(args.threads)] + [x for kv in args.set for x in ("--set", kv)]
        res = subprocess.run(cmd, env=env)
        lines = out.read().splitlines()
    return json.loads(lines[-1]) if res.returncode == 0 and lines else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="mini")
    ap.add_argument("--pairs", default="plate-bowl")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], help="a SemMorphConfig override KEY=VALUE (repeatable)")
    ap.add_argument("--baseline", default=None, help="another checkout, trained alternately with this one")
    ap.add_argument("--json", default=None, help="append the rows to this JSON-lines file")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args)

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _checkout import HERE, checkout_env

    cfg = _config(args.set)
    pairs = [p for p in args.pairs.split(",") if p]
    for pair in pairs:  # fill the caches before any timing
        _scaffolds(args.split, pair, cfg)
    codes = [("current", checkout_env(HERE))]
    if args.baseline:
        codes.insert(0, ("baseline", checkout_env(args.baseline)))
    rows: dict[tuple[str, str], list[dict]] = {}
    for pair in pairs:
        for rep in range(args.repeat):
            for label, env in codes:
                row = _run(env, args, pair)
                if row is None:
                    print(f"{pair} ({label}, run {rep + 1}): the training failed", flush=True)
                    continue
                row.update(code=label, load=os.getloadavg()[0])
                rows.setdefault((pair, label), []).append(row)
                print(json.dumps(row), flush=True)
                if args.json:
                    with open(args.json, "a") as f:
                        f.write(json.dumps(row) + "\n")
    _table(pairs, rows, args)
    return 0


def _table(pairs: list[str], rows: dict, args: argparse.Namespace) -> None:
    def med(rs: list[dict], key: str) -> float:
        return statistics.median(r[key] for r in rs)

    print(
        f"\n{args.split}, {args.threads} threads, {args.repeat} run(s) per checkout (medians); --set {args.set or '-'}"
    )
    head = "| pair | code | steps | s | CPU s | ms/step | loss | Pi entropy | Pi coverage |"
    if args.baseline:
        head += " wall ratio | CPU ratio |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for pair in pairs:
        base = rows.get((pair, "baseline"))
        for label in ("baseline", "current"):
            rs = rows.get((pair, label))
            if not rs:
                continue
            line = (
                f"| {pair} | {label} | {rs[0]['steps']} | {med(rs, 'seconds'):.1f} | {med(rs, 'cpu_seconds'):.1f} | "
                f"{med(rs, 'ms_per_step'):.0f} | {med(rs, 'loss'):.4g} | {med(rs, 'pi_entropy'):.3f} | "
                f"{med(rs, 'pi_coverage'):.3f} |"
            )
            if args.baseline:
                if label == "current" and base:
                    wall = med(base, "seconds") / med(rs, "seconds")
                    cpu = med(base, "cpu_seconds") / med(rs, "cpu_seconds")
                    line += f" {wall:.2f}x | {cpu:.2f}x |"
                else:
                    line += " | |"
            print(line)


if __name__ == "__main__":
    raise SystemExit(main())
