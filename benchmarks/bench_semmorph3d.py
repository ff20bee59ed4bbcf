"""SemMorph3D's costs and the hybrid graph's effect, on the fitted objects of a split.

    .venv/bin/python benchmarks/bench_semmorph3d.py [--split mini] [--pair dog-cow] [--threads 2]

Prints, for the pair's two fitted objects (fits must be cached, e.g. by one `texmorph eval`):

* scaffold costs: each extractor's time and chamfer distance to the ground-truth mesh
  (object-radius units), watertightness and Euler characteristic, at 2000 vertices;
* the hybrid graph: k-NN edges added and rejected as shortcuts, and how much rejecting
  them changes the geodesic matrix (share of vertex pairs whose distance changes by more
  than 5 %), against mesh-only geodesics;
* one training step of the method's own loop (``train_pair``, forward and backward) and the
  forward of its parts as the loop computes them (features, Pi's fused products, the flow at
  every time of a step, ARAP path, geodesic term), measured against each other in the same process;
* rendering one frame of the morph.

Figures depend on the machine's load: compare the rows of one run, not runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch


def _timed(fn, repeat: int = 5) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def _scaffolds(pair, cfg, skip_extractors: bool) -> list:
    """Both objects' fits (through the fit cache), each mesh extractor's time and chamfer distance to the
    ground truth, and the scaffolds with their graph and geodesics' costs; returns the scaffolds."""
    from texmorph.surface import chamfer, sample_surface
    from texmorph_gaussians.fitting import PRESETS, fit_cached
    from texmorph_gaussians.geometry.extract import EXTRACTORS, extract_mesh
    from texmorph_gaussians.geometry.mesh import load_mesh
    from texmorph_methods.fits import default_cache_dir
    from texmorph_methods.semmorph3d.scaffold import build_scaffold

    scaffolds = []
    for role, cap, truth in (("A", pair.source, pair.source_truth), ("B", pair.target, pair.target_truth)):
        g = fit_cached(cap, PRESETS[cfg.fit_preset], default_cache_dir(), progress=False)
        gt = load_mesh(truth.mesh_path)
        radius = float(np.linalg.norm(gt.vertices, axis=1).max())
        gs, _ = sample_surface(gt.vertices, gt.faces, 20000, 0)
        for method in ("density",) if skip_extractors else EXTRACTORS:
            res = extract_mesh(g, method, cfg.mesh_vertices, cfg.mesh_resolution, list(cap.cameras))
            ps, _ = sample_surface(res.mesh.vertices, res.mesh.faces, 20000, 1)
            print(
                f"  {role} {truth.meta.get('object', '?'):12s} {method:8s} {res.seconds:6.2f} s  chamfer "
                f"{chamfer(ps, gs) / radius:.4f}  watertight {res.mesh.is_watertight()}  "
                f"euler {res.mesh.euler_number()}  ({res.full.n_vertices} -> {res.mesh.n_vertices} vertices)"
            )
        sc = build_scaffold(g, list(cap.cameras), cfg)
        _graph_costs(role, sc.vertices, sc.faces, cfg)
        scaffolds.append(sc)
    return scaffolds


def _graph_costs(role: str, v: np.ndarray, f: np.ndarray, cfg) -> None:
    """The hybrid graph's edges and cost, and what its shortcut rejection changes in the geodesics."""
    from texmorph_methods.semmorph3d.graph import geodesics, hybrid_graph, mesh_graph

    t0 = time.perf_counter()
    kept = hybrid_graph(v, f, k=cfg.knn)
    t_graph = time.perf_counter() - t0
    leaky = hybrid_graph(v, f, k=cfg.knn, reject_shortcuts=False)
    t0 = time.perf_counter()
    d_kept = geodesics(kept, np.float64)
    t_geo = time.perf_counter() - t0
    d_leaky = geodesics(leaky, np.float64)
    d_mesh = geodesics(mesh_graph(v, f), np.float64)
    off = ~np.eye(len(v), dtype=bool)
    changed = np.abs(d_leaky - d_kept)[off] > 0.05 * d_kept[off]
    print(
        f"  {role} hybrid graph: {kept.n_mesh_edges} mesh edges, {kept.n_knn_added} k-NN edges kept, "
        f"{kept.n_knn_rejected} rejected as shortcuts; graph {t_graph:.2f} s, all-pairs Dijkstra {t_geo:.2f} s"
    )
    print(
        f"  {role} without the rejection {100 * changed.mean():.2f} % of vertex pairs get >5 % shorter; "
        f"k-NN edges shorten mesh paths by {100 * np.median(1 - d_kept[off] / d_mesh[off]):.1f} % (median)"
    )


def _step_costs(scaffolds: list, cfg) -> None:
    """One training step of the method's own loop (``train_pair``, after the warm-up: ``time_samples``
    intermediate times, with the geodesic term), and the forward of its parts as the loop computes them
    (features, Pi's fused products, the flow at every time of a step, the ARAP path, L_geo)."""
    import dataclasses

    from texmorph_gaussians.fpstate import pinned_float_state
    from texmorph_methods.semmorph3d.losses import arap_path, geodesic_distortion
    from texmorph_methods.semmorph3d.networks import row_softmax_products
    from texmorph_methods.semmorph3d.train import MorphNets, Side, grad_checkpoints, train_pair

    steps = 40
    traj = train_pair(
        scaffolds[0], scaffolds[1], dataclasses.replace(cfg, iterations=steps, warmup=0.0, flow_refine_iterations=0)
    )
    secs = np.diff([0.0] + [h["seconds"] for h in traj.history])
    # the steps that also measure each term's gradient norm (one more backward per term) are left out,
    # and the first two (the allocator's warm-up)
    plain = [i for i in range(2, steps) if i not in grad_checkpoints(steps)]
    secs = secs[plain]
    a, b = Side.of(scaffolds[0]), Side.of(scaffolds[1])
    nets = MorphNets(cfg.hidden, cfg.layers)
    n = a.v.shape[0]
    rows = torch.randperm(n)[: min(cfg.geo_rows, n)]
    times = [0.0, 0.3, 0.6, 0.85, 1.0][: cfg.time_samples + 2]
    times[-1] = 1.0

    def features():
        return nets.features(a.v, a.nrm, a.adj, a.desc), nets.features(b.v, b.nrm, b.adj, b.desc)

    with torch.no_grad(), pinned_float_state(flush_denormal=True):  # as train_pair runs
        fa, fb = features()
        z = (cfg.sigma * fa) @ fb.T
        target, pi_rows = row_softmax_products(z, b.v, rows)
        states = [a.v, *nets.flow.states(a.v, target - a.v, times[1:], a.adj).unbind(0)]
        t_feat = _timed(features)
        t_pi = _timed(lambda: row_softmax_products((cfg.sigma * fa) @ fb.T, b.v, rows))
        t_flow = _timed(lambda: nets.flow.states(a.v, target - a.v, times[1:], a.adj))
        t_arap = _timed(lambda: arap_path(states, times, a.arap_edges))
        d_rows = a.geo[rows][:, rows]
        t_geo = _timed(lambda: geodesic_distortion(pi_rows, d_rows, b.geo, None, b.geo_symmetric, cfg.geo_topk))
    print(
        f"  one training step of train_pair ({cfg.time_samples} intermediate times, {n}x{b.v.shape[0]} Pi, "
        f"median of {len(secs)}): {np.median(secs) * 1000:.0f} ms forward + backward; forward parts: "
        f"features {t_feat * 1000:.0f} ms, Pi's products {t_pi * 1000:.0f} ms, flow at {len(times) - 1} times "
        f"{t_flow * 1000:.0f} ms, ARAP path {t_arap * 1000:.0f} ms, geodesic term ({len(rows)} rows, top "
        f"{cfg.geo_topk or 'all'}) "
        f"{t_geo * 1000:.0f} ms"
    )


def _render_costs(split, pair, cfg) -> None:
    """The cost of the Gaussians at t = 0.5 and of a frame, after a short prepare of the pair."""
    import tempfile
    from pathlib import Path

    from texmorph.method import MethodInputs
    from texmorph.registry import registry

    spec = registry.method("semmorph3d")
    impl = spec.build(dataclasses.replace(cfg, iterations=20, colour_iterations=20))
    with tempfile.TemporaryDirectory() as work:
        impl.prepare(
            MethodInputs.for_pair(spec, pair, split.resolution, split.background, stage=Path(work) / "inputs"),
            Path(work),
            lambda *x: None,
        )
    cam = next(iter(pair.cameras.values()))
    t_build = _timed(lambda: (impl._cache.clear(), impl.gaussians_at(0.5)))
    t_frame = _timed(lambda: impl.render(cam, 0.5))
    print(
        f"  render at t = 0.5 ({impl.gaussians_at(0.5).n} Gaussians, {cam.width}x{cam.height}): Gaussians at t "
        f"{t_build * 1000:.0f} ms, a frame {t_frame * 1000:.0f} ms (cached state)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", default="mini")
    ap.add_argument("--pair", default="dog-cow")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--skip-extractors", action="store_true", help="only the default (density) extractor")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from texmorph.splits import load_split
    from texmorph_methods.semmorph3d.spec import SemMorphConfig

    split = load_split(args.split)
    pair = split.pair(args.pair)
    cfg = SemMorphConfig()
    print(f"pair {pair.id} of {split.id}, {torch.get_num_threads()} threads")
    scaffolds = _scaffolds(pair, cfg, args.skip_extractors)
    _step_costs(scaffolds, cfg)
    _render_costs(split, pair, cfg)


if __name__ == "__main__":
    main()
