"""Training the correspondence and the morphing flow of one pair (paper Sec. 3.3).

``train_pair(src, tgt, config)`` optimises both GCNs with Adam on
``lambda_geo L_geo + lambda_arap L_arap + lambda_align L_align`` (Eqs. 5, 6, 8; L_smooth,
Eq. 7, acts on the colours and is optimised in :mod:`.appearance`), and returns a
:class:`Trajectory`: the vertices at any t, Pi, and the networks to save.

Schedule (NeuroMorph's): for the first ``warmup`` fraction of the steps the path is the
single step 0 -> 1; afterwards each step draws ``time_samples`` stratified intermediate
times. Every random choice comes from one generator seeded by ``config.seed``, so a
CPU run is repeatable for the same torch version and thread count.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from texmorph.errors import TexmorphError

from ..gaussians.fpstate import pinned_float_state
from .losses import alignment, arap_path, geodesic_distortion
from .networks import FeatureNet, FlowNet, soft_correspondence
from .scaffold import Scaffold

__all__ = ["MorphNets", "Trajectory", "train_pair", "save_networks", "load_networks", "NETWORKS_FORMAT",
           "TRAIN_FIELDS", "TRAIN_VERSION"]

NETWORKS_FORMAT = "texmorph-semmorph3d-networks-1"
#: Bumped when a change here changes what training produces (part of the cache key).
TRAIN_VERSION = "1"
#: The config fields training depends on; variants that differ only elsewhere (colours,
#: handover, Gaussian rotations) share one trained pair.
TRAIN_FIELDS = ("mesh_extractor", "mesh_resolution", "mesh_vertices", "anchor", "graph", "knn", "reject_shortcuts",
                "hidden", "layers", "sigma", "iterations", "lr", "time_samples", "warmup", "geo_rows", "lambda_geo",
                "lambda_arap", "lambda_align", "align_reverse", "geo_schedule", "seed", "init_from",
                "finetune_iterations")


class MorphNets(nn.Module):
    def __init__(self, hidden: int = 128, layers: int = 5):
        super().__init__()
        self.features = FeatureNet(hidden, layers)
        self.flow = FlowNet(hidden, layers)


@dataclass
class _Side:
    """A scaffold as tensors."""

    v: torch.Tensor  # [V, 3]
    nrm: torch.Tensor  # [V, 3]
    adj: torch.Tensor  # sparse [V, V]
    arap_edges: torch.Tensor  # [2E, 2] directed
    geo: torch.Tensor  # [V, V] normalised by its mean

    @classmethod
    def of(cls, sc: Scaffold) -> "_Side":
        dir_edges = np.concatenate([sc.edges, sc.edges[:, ::-1]])
        geo = torch.as_tensor(sc.geodesic, dtype=torch.float32)
        return cls(torch.as_tensor(sc.vertices, dtype=torch.float32), torch.as_tensor(sc.normals, dtype=torch.float32),
                   sc.adjacency(), torch.as_tensor(np.ascontiguousarray(dir_edges), dtype=torch.int64),
                   geo / geo.mean().clamp_min(1e-12))


@dataclass(eq=False)
class Trajectory:
    """The trained morph of the source scaffold: ``vertices(t)`` for any t in [0, 1]."""

    nets: MorphNets
    v_src: torch.Tensor  # [n, 3]
    v_tgt: torch.Tensor  # [m, 3]
    pi: torch.Tensor  # [n, m] rows sum to 1
    pi_reverse: torch.Tensor  # [m, n] rows sum to 1 (column softmax of the same similarities)
    adj: torch.Tensor
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def displacement(self) -> torch.Tensor:
        return self.pi @ self.v_tgt - self.v_src

    @torch.no_grad()
    def vertices(self, t: float) -> torch.Tensor:
        """``V_S(t)`` ``[n, 3]`` (Eq. 3); exactly ``V_S`` at t = 0."""
        t = float(t)
        if not 0.0 <= t <= 1.0:
            raise TexmorphError(f"t must lie in [0, 1], got {t}")
        return self.nets.flow(self.v_src, self.displacement, t, self.adj)


def _pis(nets: MorphNets, a: _Side, b: _Side, sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    fa = nets.features(a.v, a.nrm, a.adj)
    fb = nets.features(b.v, b.nrm, b.adj)
    return soft_correspondence(fa, fb, sigma), soft_correspondence(fb, fa, sigma)


def _times(k: int, gen: torch.Generator) -> list[float]:
    """0, ``k`` stratified uniform times in (0, 1), 1."""
    if k <= 0:
        return [0.0, 1.0]
    u = torch.rand(k, generator=gen).tolist()
    return [0.0] + [(i + 0.05 + 0.9 * ui) / k for i, ui in enumerate(u)] + [1.0]


@pinned_float_state(flush_denormal=True)  # in every thread torch uses, and back as it was after (gaussians.fpstate)
def train_pair(src: Scaffold, tgt: Scaffold, config: Any, progress: Callable[[int, int, str], None] | None = None,
               init: dict[str, Any] | None = None) -> Trajectory:
    """Optimise the networks for ``src -> tgt`` (module docstring). ``init``: networks from
    :func:`load_networks` to start from (then ``config.finetune_iterations`` steps)."""
    torch.set_flush_denormal(True)  # softmax(100 cos) underflows to denormals: 8x slower without
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    a, b = _Side.of(src), _Side.of(tgt)
    nets = MorphNets(config.hidden, config.layers)
    iterations = config.iterations
    if init is not None:
        nets.load_state_dict(init["state"])
        iterations = config.finetune_iterations
    if config.geo_schedule not in ("always", "warmup"):
        raise TexmorphError(f"semmorph3d: geo_schedule must be 'always' or 'warmup', got {config.geo_schedule!r}")
    opt = torch.optim.Adam(nets.parameters(), lr=config.lr)
    n = a.v.shape[0]
    n_rows = min(config.geo_rows, n)
    warm_steps = int(round(config.warmup * iterations))
    history: list[dict[str, float]] = []
    t0 = time.perf_counter()
    for it in range(iterations):
        warm = it < warm_steps
        pi, pi_rev = _pis(nets, a, b, config.sigma)
        disp = pi @ b.v - a.v
        times = _times(0 if warm else config.time_samples, gen)
        states = [a.v] + [nets.flow(a.v, disp, t, a.adj) for t in times[1:]]
        terms: dict[str, torch.Tensor] = {"align": alignment(states[-1], pi, b.v)}
        loss = config.lambda_align * terms["align"]
        if config.align_reverse > 0:
            terms["align_reverse"] = ((b.v - pi_rev @ states[-1]) ** 2).sum(-1).mean()
            loss = loss + config.lambda_align * config.align_reverse * terms["align_reverse"]
        if config.lambda_arap > 0:
            terms["arap"] = arap_path(states, times, a.arap_edges)
            loss = loss + config.lambda_arap * terms["arap"]
        if config.lambda_geo > 0 and (config.geo_schedule == "always" or warm):
            rows = torch.randperm(n, generator=gen)[:n_rows]
            terms["geo"] = geodesic_distortion(pi, a.geo, b.geo, rows)
            loss = loss + config.lambda_geo * terms["geo"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        rec = {"it": it, "loss": float(loss.detach()), **{k: float(v.detach()) for k, v in terms.items()},
               "seconds": time.perf_counter() - t0}
        history.append(rec)
        if progress is not None and (it % 10 == 0 or it == iterations - 1):
            progress(it + 1, iterations, f"train {it + 1}/{iterations} loss {rec['loss']:.4g}")
    with torch.no_grad():
        pi, pi_rev = _pis(nets, a, b, config.sigma)
    nets.eval()
    return Trajectory(nets, a.v, b.v, pi, pi_rev, a.adj, history, time.perf_counter() - t0)


def save_networks(path: Path, traj: Trajectory, config: Any, key: str) -> None:
    import dataclasses

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": NETWORKS_FORMAT, "key": key, "config": dataclasses.asdict(config),
                "state": traj.nets.state_dict(), "history": traj.history, "seconds": traj.seconds}, tmp)
    tmp.replace(path)


def load_networks(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise TexmorphError(f"init_from: {p} does not exist (expected the networks.pt of an earlier semmorph3d run, "
                            "in its work/<pair>/ folder)")
    d = torch.load(p, weights_only=False)
    if not isinstance(d, dict) or d.get("format") != NETWORKS_FORMAT:
        raise TexmorphError(f"init_from: {p} is not a semmorph3d networks file (format "
                            f"{d.get('format') if isinstance(d, dict) else type(d).__name__!r}, expected {NETWORKS_FORMAT})")
    return d
