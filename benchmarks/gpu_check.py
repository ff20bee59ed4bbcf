"""The GPU path of the Gaussian engine, checked in one short run on one CUDA GPU (issue #17).

Run by hand (or through benchmarks/gpu_check.sh) on a machine with a GPU, from the checkout:

    .venv/bin/python benchmarks/gpu_check.py [--capture CAPTURE_DIR] [--quality-iterations N]

1. the environment: torch and its CUDA build, the GPU, gsplat (installed into the venv with
   pip when missing and a package index is reachable);
2. our CPU rasterizer against gsplat's CUDA rasterizer on the same scenes (random
   Gaussians, SH degrees 0 and 3, both rasterize modes, two cameras): images, alpha and
   the gradients of a fixed random loss with respect to every parameter, as the largest
   absolute difference and the relative L2 error; a row fails past its tolerance;
3. one capture (default: the `mini` split's dog, built if needed) fitted with the
   `default` and `quality` presets on the GPU: seconds, held-out PSNR and SSIM, and the
   number of Gaussians, beside the same `default` fit's figures from the CPU table in
   docs/gaussians.md.

Prints a Markdown report and exits 1 if a comparison fails. On a CPU-only machine it says
so and exits 2 after step 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _say(msg: str) -> None:
    print(msg, flush=True)


def environment() -> bool:
    import torch

    _say("## Environment\n")
    _say(f"- python {sys.version.split()[0]}, torch {torch.__version__} (CUDA build: {torch.version.cuda})")
    if not torch.cuda.is_available():
        _say(
            "- **no CUDA device visible to torch**: the GPU path cannot be checked here. A CPU build of torch "
            "(scripts/setup.sh installs one) needs a CUDA build first, e.g. "
            "`.venv/bin/python -m pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cu126`"
        )
        return False
    p = torch.cuda.get_device_properties(0)
    _say(f"- GPU: {p.name}, {p.total_memory / 2**30:.0f} GiB, compute capability {p.major}.{p.minor}")
    try:
        import gsplat
    except ImportError:
        _say("- gsplat missing: installing it (`pip install 'gsplat>=1.4'`)")
        r = subprocess.run(
            [sys.executable, "-m", "pip", "install", "-q", "gsplat>=1.4"], capture_output=True, text=True
        )
        if r.returncode:
            _say(f"- **could not install gsplat** (no package index reachable?):\n\n```\n{r.stderr[-1500:]}\n```")
            return False
        import gsplat
    _say(f"- gsplat {gsplat.__version__}")
    return True


def compare() -> bool:
    """Our CPU rasterizer against gsplat's CUDA kernels, value and gradient."""
    import torch

    from texmorph.types import Camera
    from texmorph_gaussians.model import Gaussians
    from texmorph_gaussians.rendering import render

    _say("\n## CPU rasterizer vs gsplat (CUDA)\n")
    _say("| scene | mode | SH | camera | rgb max abs | alpha max abs | grad | rel L2 | ok |")
    _say("|---|---|---|---|---|---|---|---|---|")
    cams = [
        Camera.look_at([2.7, 0.3, 0.4], width=96, height=72, fov_x_deg=45, id="front"),
        Camera.look_at([-0.6, -2.4, 1.2], width=80, height=80, fov_x_deg=50, id="oblique"),
    ]
    ok_all = True
    for n, seed in ((300, 0), (3000, 1)):
        for deg in (0, 3):
            for mode in ("antialiased", "classic"):
                for cam in cams:
                    base = Gaussians.random(n, sh_degree=deg, seed=seed)
                    outs = {}
                    for be, dev in (("cpu", "cpu"), ("gsplat", "cuda")):
                        g = base.to(dev).detach().requires_grad_(True)
                        out = render(g, cam, background=(0.2, 0.3, 0.4), backend=be, rasterize_mode=mode)
                        w = torch.Generator().manual_seed(7)
                        weights = torch.rand(tuple(out.rgb.shape), generator=w).to(dev)
                        loss = (out.rgb * weights).sum() + 0.5 * out.alpha.sum()
                        grads = torch.autograd.grad(loss, list(g.tensors()), allow_unused=True)
                        outs[be] = (
                            out.rgb.detach().cpu(),
                            out.alpha.detach().cpu(),
                            {k: (gr.detach().cpu() if gr is not None else None) for k, gr in zip(g.FIELDS, grads)},
                        )
                    (rc, ac, gc), (rg, ag, gg) = outs["cpu"], outs["gsplat"]
                    d_rgb, d_a = float((rc - rg).abs().max()), float((ac - ag).abs().max())
                    for k in gc:
                        if gc[k] is None or gg[k] is None:
                            continue
                        rel = float((gc[k] - gg[k]).norm() / gc[k].norm().clamp_min(1e-12))
                        ok = d_rgb < 2e-3 and d_a < 2e-3 and rel < 2e-2
                        ok_all &= ok
                        _say(
                            f"| {n} Gaussians, seed {seed} | {mode} | {deg} | {cam.id} | {d_rgb:.2e} | {d_a:.2e} "
                            f"| {k} | {rel:.2e} | {'yes' if ok else '**no**'} |"
                        )
    return ok_all


def fits(capture_dir: str | None, quality_iterations: int | None) -> None:
    from texmorph.types import Capture
    from texmorph_gaussians.fitting import PRESETS, fit_and_evaluate

    if capture_dir is None:
        from texmorph.splits import load_split

        split = load_split("mini")  # built on first use (Mitsuba)
        caps = [c for p in split.pairs for c in (p.source, p.target) if c.meta.get("category") == "dog"]
        if not caps:
            raise SystemExit(f"no dog in the mini split ({[p.id for p in split.pairs]}); give --capture")
        cap = caps[0]
    else:
        cap = Capture.load(capture_dir)
    _say(f"\n## Fits of {cap.root} ({len(cap)} views) on the GPU\n")
    _say("| preset | iterations | seconds | held-out PSNR (dB) | SSIM | Gaussians |")
    _say("|---|---|---|---|---|---|")
    for name in ("default", "quality"):
        cfg = dataclasses.replace(PRESETS[name], backend="gsplat", checkpoint_every=0)
        if name == "quality" and quality_iterations:
            cfg = dataclasses.replace(cfg, iterations=int(quality_iterations))
        t = time.perf_counter()
        rep = fit_and_evaluate(cap, cfg, progress=False)
        secs = time.perf_counter() - t
        ev = rep.eval
        _say(f"| {name} | {cfg.iterations} | {secs:.1f} | {ev.psnr:.2f} | {ev.ssim:.4f} | {rep.gaussians.n} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capture", help="capture folder to fit (default: the mini split's dog)")
    p.add_argument("--quality-iterations", type=int, help="steps of the quality fit (default: the preset's 30000)")
    p.add_argument("--skip-fits", action="store_true")
    args = p.parse_args()
    t0 = time.perf_counter()
    if not environment():
        return 2
    ok = compare()
    if not args.skip_fits:
        fits(args.capture, args.quality_iterations)
    _say(
        f"\n{'all comparisons within tolerance' if ok else '**some comparisons failed**'}; "
        f"{time.perf_counter() - t0:.0f} s in all"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
