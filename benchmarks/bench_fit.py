"""Fitting quality and time: the mini split's objects and the real scans in ../shared/assets.

    .venv/bin/python benchmarks/bench_fit.py --home /tmp/texmorph_home [--preset default]
        [--steps N] [--override KEY=VALUE ...] [--set mini,scans] [--objects plate-s0,spot]
        [--threads 2] [--json out.json] [--pictures DIR] [--baseline CHECKOUT]

``--steps N`` fits with the preset's schedule scaled to N steps (``fitting.scaled``: the
densification window, opacity resets, SH increases and coarse steps in proportion) and
``--override`` sets any ``FitConfig`` field, dotted into its parts (``iterations=1200``,
``densify.densify_until=900``, ``init.stereo_planes=64``; the value is read as JSON), after
``--steps``: a schedule tried without editing the presets. The row's ``config`` records what
changed. With ``--baseline`` both apply to this checkout's fits only.

``--baseline`` fits every object with another checkout's code too (e.g. ``git worktree add
/tmp/base HEAD~3``), in the same run, each object first with the baseline and then with
this checkout, each fit in its own process, and prints the PSNR change and the speed-up
per object: wall seconds, CPU seconds of the process (``getrusage``: all its threads; what
to compare on a machine whose load moves) and the work (steps, the sum over steps of the
Gaussians and of the (pixel, Gaussian) pairs drawn, counted through ``fit``'s callback).

* ``mini``: the built-in ``mini`` split (built under ``--home`` if missing); each object is
  fitted on its 24 input views and scored on the pair's 8 evaluation cameras (ring, never
  among the input views) against ``eval/<role>/<camera>.png``.
* ``scans``: GSO horse / bull / plate / bowl, spot and bob, normalised (bounding-box centre
  at the origin, farthest vertex at 0.95, +Z up) and rendered by the dataset pipeline
  (``texmorph_datasets.render.ObjectRenderer``) with the mini recipe's cameras and render
  settings; written as captures under ``--home/bench_scans/`` (rendered once).

PSNR / SSIM: RGB over the split's white background, at the preset's resolution.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

SCANS = {  # name -> (folder, mesh file, up axis)
    "gso_horse": ("gso_horse", "model.obj", "z"),
    "gso_bull": ("gso_bull", "model.obj", "z"),
    "gso_plate": ("gso_plate", "model.obj", "z"),
    "gso_bowl": ("gso_bowl", "model.obj", "z"),
    "spot": ("spot", "spot.obj", "y"),
    "bob": ("bob", "bob_tri.obj", "y"),
}


def mini_objects(home: Path):
    """[(object id, capture, eval cameras, eval images)] of the mini split (built if missing)."""
    from texmorph.imageio import read_rgba
    from texmorph.registry import registry
    from texmorph.splits import build_split
    from texmorph.types import Split

    split = Split.load(build_split(registry.split("mini"), home))
    doc = json.loads((split.root / "split.json").read_text())
    objs = {}
    for pd, pair in zip(doc["pairs"], split.pairs):
        for role, cap, gts in (("source", pair.source, pair.gt_source), ("target", pair.target, pair.gt_target)):
            oid = pd[f"{role}_object"]
            if oid in objs:
                continue
            cams = [pair.cameras[c] for c in pair.cameras]
            objs[oid] = (oid, "synthetic", cap, cams, np.stack([read_rgba(gts[c]) for c in pair.cameras]))
    return list(objs.values())


def render_scan(name: str, assets: Path, out: Path):
    """Render one real scan as a capture + eval views with the mini recipe's settings."""
    import trimesh

    from texmorph.imageio import read_rgba, write_rgba
    from texmorph.types import Capture
    from texmorph_datasets.builder import render_settings_for
    from texmorph_datasets.cameras import input_and_eval_cameras
    from texmorph_datasets.capture_io import write_capture
    from texmorph_datasets.recipes import MINI_RECIPE as R
    from texmorph_datasets.render import ObjectRenderer
    from texmorph_datasets.shapes.geometry import normalise

    folder, mesh_file, up = SCANS[name]
    root = out / name
    inputs, evals = input_and_eval_cameras(
        R.n_input, R.n_eval, R.resolution, R.radius, R.fov_x_deg, R.eval_elevation_deg
    )
    if not (root / "capture" / "transforms_train.json").is_file():
        mesh = trimesh.load(assets / folder / mesh_file, force="mesh", process=False)
        v = np.asarray(mesh.vertices, dtype=np.float64)
        if up == "y":  # y-up -> z-up: rotate +90 degrees about X
            v = v @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
        mesh.vertices = normalise(v, 0.95)
        renderer = ObjectRenderer(mesh, render_settings_for(R))
        res = [renderer.render(c, index=k) for k, c in enumerate(inputs + evals)]
        write_capture(
            root / "capture",
            inputs,
            [r.rgba for r in res[: len(inputs)]],
            {"object": name, "kind": "scan", "source": str(assets / folder)},
        )
        for cam, r in zip(evals, res[len(inputs) :]):
            write_rgba(root / "eval" / f"{cam.id}.png", r.rgba)
    cap = Capture.load(root / "capture")
    imgs = np.stack([read_rgba(root / "eval" / f"{c.id}.png") for c in evals])
    return name, "scan", cap, list(evals), imgs


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--home", required=True, help="TEXMORPH_HOME for the mini split and the rendered scans")
    p.add_argument("--assets", default=str(Path(__file__).resolve().parents[2] / "shared" / "assets"))
    p.add_argument("--preset", default="default")
    p.add_argument("--steps", type=int, default=0, help="the preset's schedule scaled to this many steps (0: as is)")
    p.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a FitConfig field (dotted: densify.densify_until=900; the value read as JSON), repeatable",
    )
    p.add_argument("--set", default="mini,scans")
    p.add_argument("--objects", default="", help="comma-separated object ids to run (default: all)")
    p.add_argument(
        "--threads",
        type=int,
        default=0,
        help="torch threads (default 0: torch's own default, the cores, as texmorph eval runs; "
        "1 is fastest when other jobs share the CPU)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="append rows to this JSON-lines file")
    p.add_argument(
        "--pictures", default=None, help="write <object>.png here: ground truth | render for 4 evaluation views"
    )
    p.add_argument("--baseline", default=None, help="a checkout of another revision, fitted side by side")
    p.add_argument(
        "--cache",
        default=None,
        help="a fit cache folder (e.g. $TEXMORPH_HOME/gaussians): fits found there are scored "
        "without refitting (seconds 0), the others are fitted and cached",
    )
    return p


def _engine():
    """(``fit_and_evaluate``, ``preset``, the module whose ``fit`` the cache and the evaluation call) of the
    checkout this runs in: ``texmorph_gaussians``, or ``texmorph_methods.gaussians`` in a ``--baseline``
    checkout from before the engine was its own package."""
    try:
        from texmorph_gaussians.fitting import fit_and_evaluate, preset, train

        return fit_and_evaluate, preset, train
    except ImportError:
        from texmorph_methods.gaussians import fitting

        return fitting.fit_and_evaluate, fitting.preset, fitting


def _config(a: argparse.Namespace):
    """The preset, scaled to ``--steps`` and with the ``--override`` fields set, and the seed."""
    cfg = dataclasses.replace(_engine()[1](a.preset), seed=a.seed)
    if a.steps:
        from texmorph_gaussians.fitting import scaled

        cfg = scaled(cfg, a.steps)
    for item in a.override:
        key, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"--override {item!r}: expected KEY=VALUE (e.g. densify.densify_until=900)")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        cfg = _replace_field(cfg, key.split("."), value)
    return cfg


def _replace_field(cfg, path: list[str], value):
    """``cfg`` with the (nested) field ``path`` set to ``value``, a clear error for an unknown one."""
    names = [f.name for f in dataclasses.fields(cfg)]
    if path[0] not in names:
        raise SystemExit(f"--override: {type(cfg).__name__} has no field {path[0]!r}; it has {', '.join(names)}")
    if len(path) > 1:
        value = _replace_field(getattr(cfg, path[0]), path[1:], value)
    elif isinstance(getattr(cfg, path[0]), tuple):
        value = tuple(value)
    return dataclasses.replace(cfg, **{path[0]: value})


def _changes(cfg, base, prefix: str = "") -> dict:
    """The fields of ``cfg`` that differ from ``base`` (dotted names), what a row records."""
    out = {}
    for f in dataclasses.fields(cfg):
        v, b = getattr(cfg, f.name), getattr(base, f.name)
        if dataclasses.is_dataclass(v):
            out.update(_changes(v, b, f"{prefix}{f.name}."))
        elif v != b:
            out[prefix + f.name] = v
    return out


def _objects(a: argparse.Namespace) -> list:
    """(id, kind, capture, evaluation cameras, evaluation images) of the objects asked for."""
    home = Path(a.home)
    wanted = {o for o in a.objects.split(",") if o}
    objects = []
    sets = a.set.split(",")
    if "mini" in sets:
        objects += [o for o in mini_objects(home) if not wanted or o[0] in wanted]
    if "scans" in sets:
        assets = Path(a.assets)
        if not assets.is_dir():
            print(f"scans: skipped ({assets} not found)")
        else:
            for name in SCANS:
                if not wanted or name in wanted:
                    objects.append(render_scan(name, assets, home / "bench_scans"))
    return objects


def _fit_row(a: argparse.Namespace, cfg, oid: str, kind: str, cap, cams, imgs) -> dict:
    """Fit one object, score it on its evaluation views; its row (and its picture with ``--pictures``)."""
    import torch

    fit_and_evaluate = _engine()[0]
    t0, c0 = time.perf_counter(), _cpu_seconds()
    with _counting_work() as work:
        rep = fit_and_evaluate(cap, cfg, eval_views=(cams, imgs), progress=sys.stderr.isatty(), cache_dir=a.cache)
    row = {
        "object": oid,
        "kind": kind,
        "preset": cfg.name,
        "psnr": round(rep.eval.psnr, 3),
        "ssim": round(rep.eval.ssim, 4),
        "seconds": round(rep.seconds, 1),
        "n_gaussians": rep.gaussians.n,
        "n_train": rep.n_train,
        "n_eval": rep.n_eval,
        "threads": torch.get_num_threads(),
        "load_avg": round(os.getloadavg()[0], 2),
        "wall": round(time.perf_counter() - t0, 1),
        "cpu_seconds": round(_cpu_seconds() - c0, 1),
        **work,
        "stage_seconds": {k: round(v, 2) for k, v in rep.stage_seconds.items()},
        "config": _changes(cfg, _engine()[1](cfg.name)),
    }
    if a.pictures:
        from texmorph.imageio import write_rgba

        Path(a.pictures).mkdir(parents=True, exist_ok=True)
        write_rgba(Path(a.pictures) / f"{oid}.png", _side_by_side(rep.eval.truth, rep.eval.renders, max_views=4))
    return row


def _side_by_side(truth, renders, max_views: int):
    try:
        from texmorph_gaussians.cli import side_by_side
    except ImportError:  # a --baseline checkout from before the engine was its own package
        from texmorph_methods.gaussians.cli import side_by_side
    return side_by_side(truth, renders, max_views=max_views)


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    if a.baseline:
        return side_by_side_run(a)

    import torch

    if a.threads > 0:
        torch.set_num_threads(a.threads)
    cfg = _config(a)
    rows = []
    for oid, kind, cap, cams, imgs in _objects(a):
        row = _fit_row(a, cfg, oid, kind, cap, cams, imgs)
        rows.append(row)
        print(json.dumps(row), flush=True)
        if a.json:
            with open(a.json, "a") as f:
                f.write(json.dumps(row) + "\n")
    print("\n| object | kind | PSNR dB | SSIM | seconds | #Gaussians |\n|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['object']} | {r['kind']} | {r['psnr']:.2f} | {r['ssim']:.4f} | {r['seconds']:.0f} | "
            f"{r['n_gaussians']} |"
        )
    return 0


def _cpu_seconds() -> float:
    """CPU seconds of this process, all its threads (a load-independent measure of the work
    done, unlike the wall clock on a shared machine; spinning OpenMP workers count too)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


@contextlib.contextmanager
def _counting_work():
    """The work of the fits inside the block: steps, the sum over steps of the Gaussians and
    of the (pixel, Gaussian) pairs drawn (from ``fit``'s per-step callback, which every
    FIT_VERSION has, so a baseline checkout is counted the same way)."""
    fitting = _engine()[2]
    work = {"steps": 0, "gaussian_steps": 0, "pairs": 0}
    orig = fitting.fit

    def counted(*args, callback=None, **kw):
        def cb(step, stats):
            work["steps"] += 1
            work["gaussian_steps"] += int(stats["n"])
            work["pairs"] += max(0, int(stats.get("pairs", 0)))
            if callback is not None:
                callback(step, stats)

        return orig(*args, callback=cb, **kw)

    fitting.fit = counted
    try:
        yield work
    finally:
        fitting.fit = orig


def side_by_side_run(a) -> int:
    """Each object fitted by the baseline checkout, then by this one, in child processes."""
    import subprocess
    import tempfile

    home = Path(a.home)
    ids = []
    if "mini" in a.set.split(","):
        ids += [("mini", o[0]) for o in mini_objects(home)]
    if "scans" in a.set.split(","):
        ids += [("scans", name) for name in SCANS]
    wanted = {o for o in a.objects.split(",") if o}
    ids = [(s, o) for s, o in ids if not wanted or o in wanted]
    from _checkout import HERE, checkout_env

    root = os.path.abspath(a.baseline)
    base_env = checkout_env(root)
    here_env = checkout_env(HERE)  # this file's checkout, wherever it is
    changes = [f"--steps={a.steps}"] * bool(a.steps) + [f"--override={o}" for o in a.override]
    pairs = []
    for which, oid in ids:
        row = {}
        for label, env, extra in (("baseline", base_env, []), ("current", here_env, changes)):
            with tempfile.NamedTemporaryFile("r", suffix=".jsonl") as out:
                cmd = [
                    sys.executable,
                    __file__,
                    "--home",
                    a.home,
                    "--assets",
                    a.assets,
                    "--preset",
                    a.preset,
                    "--set",
                    which,
                    "--objects",
                    oid,
                    "--threads",
                    str(a.threads),
                    "--seed",
                    str(a.seed),
                    "--json",
                    out.name,
                    *extra,
                ]
                res = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL)
                lines = out.read().splitlines()
            if res.returncode != 0 or not lines:
                print(f"{oid} ({label}): failed with exit code {res.returncode}", flush=True)
                break
            row[label] = json.loads(lines[-1])
            print(json.dumps(dict(row[label], code=label)), flush=True)
            if a.json:
                with open(a.json, "a") as f:
                    f.write(json.dumps(dict(row[label], code=label)) + "\n")
        if len(row) == 2:
            pairs.append((oid, row["baseline"], row["current"]))
    print(
        f"\nbaseline: {root}; {a.preset}{' (current: ' + ' '.join(changes) + ')' if changes else ''}, "
        f"{a.threads or 'default'} threads; each object's two fits back to back"
    )
    print(
        "| object | baseline PSNR | current PSNR | change dB | baseline s | current s | wall ratio | "
        "CPU s (baseline / current) | CPU ratio | steps | Gaussian-steps ratio | pairs ratio |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for oid, b, c in pairs:
        print(
            f"| {oid} | {b['psnr']:.2f} | {c['psnr']:.2f} | {c['psnr'] - b['psnr']:+.2f} | {b['seconds']:.0f} | "
            f"{c['seconds']:.0f} | {b['seconds'] / c['seconds']:.2f}x | {b['cpu_seconds']:.0f} / "
            f"{c['cpu_seconds']:.0f} | {b['cpu_seconds'] / c['cpu_seconds']:.2f}x | {b['steps']} / {c['steps']} | "
            f"{b['gaussian_steps'] / max(1, c['gaussian_steps']):.2f}x | {b['pairs'] / max(1, c['pairs']):.2f}x |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
