"""Benchmark the Gaussian rasterizers: forward + backward time, pairs per second, peak memory.

    .venv/bin/python benchmarks/bench_rasterizer.py [--threads 2] [--repeats 7] [--sizes 64,128,256]
        [--counts 1000,10000,50000] [--reference-limit 42000000] [--mode antialiased|classic] [--json out.json]
        [--baseline CHECKOUT]

``--baseline`` times the ``cpu`` back end of another checkout too (e.g. ``git worktree add
/tmp/base HEAD~3``), in the same run, each configuration right before the current code's,
and prints the ratio: the way to compare a change on a machine whose load moves.

Scene: ``Gaussians.random(n)`` (uniform in a ball of radius 0.8, scales log-uniform in
[0.005, 0.03], random rotations and opacities, SH degree 0), one camera at distance 2.8
with a 45 degree field of view. Each configuration runs in a fresh subprocess so that its
peak memory (``ru_maxrss`` minus the resident size just before the first render) is its
own. Times are medians over ``--repeats`` runs after one warm-up. Back ends: ``cpu`` (the
fast rasterizer), ``reference`` (the dense twin, only where H * W * N <= the limit) and
``gsplat`` (CUDA, when available; peak = ``torch.cuda.max_memory_allocated``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def _scene(n: int, res: int):
    import torch

    from texmorph.types import Camera

    Gaussians = _engine().Gaussians
    g = Gaussians.random(n, sh_degree=0, seed=1, radius=0.8, scale_range=(0.005, 0.03), dtype=torch.float32)
    cam = Camera.look_at([2.6, 0.0, 0.9], width=res, height=res, fov_x_deg=45)
    return g, cam


def _engine():
    """The Gaussian engine of the checkout this runs in: ``texmorph_gaussians``, or
    ``texmorph_methods.gaussians`` in a ``--baseline`` checkout from before it was its own package."""
    try:
        import texmorph_gaussians

        return texmorph_gaussians
    except ImportError:
        from texmorph_methods import gaussians

        return gaussians


def _rss_kib() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)


def child(backend: str, n: int, res: int, repeats: int, threads: int, mode: str) -> dict:
    import resource

    import torch

    render = _engine().render
    torch.set_num_threads(threads)
    g, cam = _scene(n, res)
    cuda = backend == "gsplat"
    if cuda:
        g = g.to("cuda")

    def once() -> tuple[float, int]:
        gg = g.detach().requires_grad_()
        if cuda:
            torch.cuda.synchronize()
        t = time.perf_counter()
        out = render(gg, cam, backend=backend, rasterize_mode=mode)
        (out.rgb.sum() + out.alpha.sum()).backward()
        if cuda:
            torch.cuda.synchronize()
        return time.perf_counter() - t, out.n_pairs

    rss0 = _rss_kib()
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    once()
    times, pairs = [], 0
    for _ in range(repeats):
        t, pairs = once()
        times.append(t)
    if cuda:
        peak_mib = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak_mib = max(0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    med = statistics.median(times)
    return {
        "backend": backend,
        "n": n,
        "res": res,
        "ms": 1000 * med,
        "ms_min": 1000 * min(times),
        "pairs": pairs,
        "pairs_per_s": pairs / med if med > 0 else 0.0,
        "peak_mib": peak_mib,
        "threads": threads,
        "repeats": repeats,
        "mode": mode,
    }


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--sizes", default="64,128,256")
    p.add_argument("--counts", default="1000,10000,50000")
    p.add_argument("--reference-limit", type=float, default=42e6, help="max H*W*N for the dense twin")
    p.add_argument("--backends", default="cpu,reference,gsplat")
    p.add_argument("--mode", default="antialiased", choices=("antialiased", "classic"), help="rasterize_mode")
    p.add_argument("--json", default=None, help="also write the rows as JSON")
    p.add_argument(
        "--baseline",
        default=None,
        help="a checkout of another revision: its cpu back end is timed too, as backend 'baseline'",
    )
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    return p


def _timed(a: argparse.Namespace, be: str, n: int, res: int) -> dict:
    """One row: back end ``be`` timed on N Gaussians at res² in a child process that imports the
    packages of the checkout timed (the baseline's, or this file's)."""
    from _checkout import HERE, checkout_env

    if be == "reference" and res * res * n > a.reference_limit:
        return {"backend": be, "n": n, "res": res, "skipped": f"H*W*N = {res * res * n:.3g} > {a.reference_limit:.3g}"}
    env = checkout_env(a.baseline if be == "baseline" else HERE)
    cmd = [
        sys.executable,
        __file__,
        "--child",
        f"{'cpu' if be == 'baseline' else be}:{n}:{res}",
        "--repeats",
        str(a.repeats if be != "reference" else max(3, a.repeats // 2)),
        "--threads",
        str(a.threads),
        "--mode",
        a.mode,
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        return {"backend": be, "n": n, "res": res, "skipped": r.stderr.strip().splitlines()[-1]}
    return dict(json.loads(r.stdout.strip().splitlines()[-1]), backend=be)


def _print_tables(a: argparse.Namespace, rows: list[dict]) -> None:
    """The rows as a Markdown table, and the cpu back end against the baseline's."""
    import torch

    print()
    print(
        f"torch {torch.__version__}, rasterize_mode {a.mode}, {a.threads} threads, "
        f"load average {os.getloadavg()[0]:.2f} (noisy if others share the CPU)"
    )
    print("| backend | N | res | fwd+bwd ms (median) | min ms | pairs drawn | Mpairs/s | peak MiB |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "skipped" in r:
            print(f"| {r['backend']} | {r['n']} | {r['res']}² | skipped: {r['skipped']} | | | | |")
        else:
            print(
                f"| {r['backend']} | {r['n']} | {r['res']}² | {r['ms']:.1f} | {r['ms_min']:.1f} | {r['pairs']} | "
                f"{r['pairs_per_s'] / 1e6:.2f} | {r['peak_mib']:.0f} |"
            )
    base = {(r["n"], r["res"]): r["ms"] for r in rows if r["backend"] == "baseline" and "ms" in r}
    if base:
        print()
        print(f"cpu against the baseline ({a.baseline}), same run:")
        print("| N | res | baseline ms | cpu ms | speed-up |")
        print("|---|---|---|---|---|")
        for r in rows:
            if r["backend"] == "cpu" and "ms" in r and (r["n"], r["res"]) in base:
                b = base[(r["n"], r["res"])]
                print(f"| {r['n']} | {r['res']}² | {b:.1f} | {r['ms']:.1f} | {b / r['ms']:.2f}x |")


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    if a.child:
        be, n, res = a.child.split(":")
        print(json.dumps(child(be, int(n), int(res), a.repeats, a.threads, a.mode)))
        return 0
    import torch

    backends = a.backends.split(",")
    if "gsplat" in backends and not torch.cuda.is_available():
        backends.remove("gsplat")
        print("gsplat: skipped (no CUDA device here)")
    rows = []
    for res in map(int, a.sizes.split(",")):
        for n in map(int, a.counts.split(",")):
            for be in (["baseline"] if a.baseline else []) + backends:
                rows.append(_timed(a, be, n, res))
                _print_row(rows[-1])
    _print_tables(a, rows)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


def _print_row(r: dict) -> None:
    if "skipped" in r:
        print(f"{r['backend']:>9} N={r['n']:>6} {r['res']:>4}^2  skipped ({r['skipped']})", flush=True)
    else:
        print(
            f"{r['backend']:>9} N={r['n']:>6} {r['res']:>4}^2  {r['ms']:8.1f} ms  {r['pairs']:>9} pairs  "
            f"{r['pairs_per_s'] / 1e6:6.2f} Mpairs/s  peak {r['peak_mib']:7.0f} MiB",
            flush=True,
        )


if __name__ == "__main__":
    sys.exit(main())
