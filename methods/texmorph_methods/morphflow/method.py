"""MorphFlow-like behind texmorph's Method interface.

``prepare``: the two Gaussian fits (cached per object, shared with every method that fits
through ``fit_cached``), then, per direction, a debiased Sinkhorn transport (geomloss)
between a mass-weighted support of each fit in a joint position + colour space, whose
displacement field every Gaussian of that side follows. ``render(camera, t)``: A's
Gaussians moved by t along the forward flow and B's by 1 - t along the backward flow,
rendered together with A's opacities fading out as B's fade in, so t = 0 is exactly the fit
of A and t = 1 exactly the fit of B.

The displacement of a support point x_i is the debiased barycentric map
``T_ab(x_i) - T_aa(x_i) = -grad_{x_i} S_eps(alpha, beta) / a_i`` for the cost |x - y|^2 / 2
(Feydy et al. 2019): the entropic map's shrinkage towards the mean (which T_aa measures)
is removed, so a small blur is not needed for the endpoints of the flow to land on B.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from texmorph import Camera, Capture, MethodInputs, MethodSpec, TexmorphError
from texmorph_gaussians.model import SH_C0, Gaussians

__all__ = ["MorphFlow", "Flow", "dual_flows", "support_pick", "masses"]


def _smoothstep(x: float) -> float:
    x = min(1.0, max(0.0, x))
    return x * x * (3.0 - 2.0 * x)


def masses(g: Gaussians, min_opacity: float) -> torch.Tensor:
    """``[N]`` float64: opacity times the Gaussian's size (the product of its three standard
    deviations to the power 2/3, an area), 0 below ``min_opacity``."""
    op = g.opacities.detach().double()
    size = torch.exp(g.log_scales.detach().double().sum(1) * (2.0 / 3.0))
    return torch.where(op >= min_opacity, op * size, torch.zeros_like(op))


def colours(g: Gaussians) -> torch.Tensor:
    """``[N, 3]`` float64: each Gaussian's view-independent colour (SH degree 0), clipped to [0, 1]."""
    return (g.sh[:, 0].detach().double() * SH_C0 + 0.5).clamp(0.0, 1.0)


def support_pick(mass: torch.Tensor, n: int, seed: int) -> torch.Tensor:
    """Indices ``[min(n, #massive)]`` of the support: every Gaussian with mass when there
    are at most ``n``, else ``n`` drawn without replacement with probability proportional
    to mass (seeded; sorted)."""
    have = torch.nonzero(mass > 0).squeeze(1)
    if len(have) == 0:
        raise TexmorphError("morphflow: a fit has no Gaussian above min_opacity; nothing to transport")
    if len(have) <= n:
        return have
    gen = torch.Generator().manual_seed(int(seed))
    pick = torch.multinomial(mass[have], n, replacement=False, generator=gen)
    return torch.sort(have[pick]).values


@dataclass(eq=False)
class Flow:
    """One direction of the transport: per Gaussian of the moving side, where it goes and
    which colour it takes, and its partner on the other side (nearest to where it lands)."""

    dx: torch.Tensor  # [N, 3] displacement at t = 1 (object units)
    dc: torch.Tensor  # [N, 3] colour change at t = 1 (RGB)
    partner: torch.Tensor  # [N] index of the other side's Gaussian nearest to x + dx
    support: int  # support points
    seconds: float
    mean_shift: float  # mass-weighted mean |dx| over the support


def _support(g: Gaussians, cfg: Any, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(indices ``[S]``, weights ``[S]`` summing to 1, points ``[S, 6]`` in the joint space) of one fit's support."""
    from scipy.spatial import cKDTree

    m, x = masses(g, cfg.min_opacity), g.means.detach().double()
    idx = support_pick(m, cfg.support, seed)
    # each support point carries the mass of the Gaussians nearest to it, so the support
    # stands for the whole fit, not only for the Gaussians drawn
    heavy = torch.nonzero(m > 0).squeeze(1)
    _, near = cKDTree(x[idx].numpy()).query(x[heavy].numpy(), k=1)
    w = torch.zeros(len(idx), dtype=torch.float64).index_add_(0, torch.as_tensor(near), m[heavy])
    z = torch.cat([x[idx], cfg.colour_weight * colours(g)[idx]], 1)
    return idx, (w / w.sum()).float(), z.float()


def _extend(src: Gaussians, dst: Gaussians, idx: torch.Tensor, disp: torch.Tensor, cfg: Any) -> Flow:
    """The support's displacements ``disp [S, 6]`` extended to every Gaussian of ``src``."""
    from scipy.spatial import cKDTree

    xs, xd = src.means.detach().double(), dst.means.detach().double()
    sup_dx = disp[:, :3]
    sup_dc = disp[:, 3:] / cfg.colour_weight if cfg.colour_weight > 0 else torch.zeros_like(sup_dx)
    k = min(cfg.neighbours, len(idx))
    dist, nn = cKDTree(xs[idx].numpy()).query(xs.numpy(), k=k)
    dist, nn = np.asarray(dist).reshape(len(xs), k), np.asarray(nn).reshape(len(xs), k)
    w = 1.0 / np.maximum(dist, 1e-9)
    w[dist < 1e-9] = 1e12  # a support point follows its own flow
    w = torch.as_tensor(w / w.sum(1, keepdims=True))
    nn = torch.as_tensor(nn)
    dx = (w[..., None] * sup_dx[nn]).sum(1)
    dc = (w[..., None] * sup_dc[nn]).sum(1)
    visible = torch.nonzero(dst.opacities.detach() >= cfg.min_opacity).squeeze(1)
    if len(visible) == 0:
        visible = torch.arange(dst.n)
    _, p = cKDTree(xd[visible].numpy()).query((xs + dx).numpy(), k=1)
    return Flow(dx.float(), dc.float(), visible[torch.as_tensor(p)], len(idx), 0.0, 0.0)


def dual_flows(a: Gaussians, b: Gaussians, cfg: Any) -> tuple[Flow, Flow]:
    """The flow that carries ``a`` onto ``b`` and the one that carries ``b`` onto ``a``, from
    one debiased Sinkhorn problem (see the module docstring): the gradient of S_eps with
    respect to A's support points gives A's displacements, with respect to B's B's."""
    from geomloss import SamplesLoss

    t0 = time.perf_counter()
    ia, wa, za = _support(a, cfg, cfg.seed)
    ib, wb, zb = _support(b, cfg, cfg.seed + 1)
    loss = SamplesLoss("sinkhorn", p=2, blur=cfg.blur, scaling=cfg.scaling, debias=True, backend="tensorized")
    za, zb = za.clone().requires_grad_(True), zb.clone().requires_grad_(True)
    ga, gb = torch.autograd.grad(loss(wa, za, wb, zb), [za, zb])
    disp_a, disp_b = (-ga / wa[:, None]).double(), (-gb / wb[:, None]).double()
    fwd, bwd = _extend(a, b, ia, disp_a, cfg), _extend(b, a, ib, disp_b, cfg)
    seconds = time.perf_counter() - t0
    for f, w, d in ((fwd, wa, disp_a), (bwd, wb, disp_b)):
        f.seconds, f.mean_shift = seconds, float((w.double() * d[:, :3].norm(dim=1)).sum())
    return fwd, bwd


def _along(g: Gaussians, flow: Flow, other: Gaussians, s: float, opacity_weight: float) -> Gaussians:
    """``g`` carried a fraction ``s`` along ``flow``, its shape and colour moved as far towards
    its partners in ``other``, its opacities scaled by ``opacity_weight``."""
    if s == 0.0:  # exactly the fit (only the opacity changes)
        means, quats, log_scales, sh = g.means, g.quats, g.log_scales, g.sh
    else:
        p = other.index(flow.partner)
        means = g.means + s * flow.dx
        qa = g.quats / g.quats.norm(dim=1, keepdim=True)
        qb = p.quats / p.quats.norm(dim=1, keepdim=True)
        qb = torch.where(((qa * qb).sum(1, keepdim=True) < 0), -qb, qb)  # the shorter way round
        quats = (1 - s) * qa + s * qb  # normalised where rendered
        quats = torch.where(quats.norm(dim=1, keepdim=True) < 1e-6, qa, quats)
        log_scales = (1 - s) * g.log_scales + s * p.log_scales
        sh = g.sh.clone()
        sh[:, 0] = g.sh[:, 0] + s * flow.dc / SH_C0
        if sh.shape[1] > 1 and p.sh.shape[1] == sh.shape[1]:
            sh[:, 1:] = (1 - s) * g.sh[:, 1:] + s * p.sh[:, 1:]
    if opacity_weight == 1.0:  # the fit's own opacities, bit for bit
        return Gaussians(means, quats, log_scales, g.logit_opacities, sh)
    op = g.opacities * opacity_weight
    out = Gaussians(means, quats, log_scales, torch.logit(op.clamp(1e-6, 1 - 1e-6)), sh)
    return out.index(op > 1e-4)


class MorphFlow:
    def __init__(self, spec: MethodSpec, config: Any):
        from texmorph_gaussians.fitting import PRESETS

        if config.fit_preset not in PRESETS:
            raise TexmorphError(f"morphflow: unknown fit_preset {config.fit_preset!r}. Available: {', '.join(PRESETS)}")
        self.spec, self.config = spec, config
        self.stage_seconds: dict[str, float] = {}
        self.device = "cpu"

    def prepare_object(self, capture: Capture, background: tuple[float, float, float], progress: Any) -> None:
        """One object's Gaussian fit, into the cache where :meth:`prepare` finds it."""
        from texmorph_gaussians.fitting import PRESETS, fit_cached

        from ..fits import default_cache_dir

        fit_cached(
            capture,
            dataclasses.replace(PRESETS[self.config.fit_preset], background=tuple(background)),
            default_cache_dir(),
            lambda d, n, m: progress(d, n, f"Gaussian fit: {m}"),
        )

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        from texmorph_gaussians.fitting import PRESETS, fit_endpoints
        from texmorph_gaussians.rendering import resolve_backend

        from ..fits import default_cache_dir

        cfg = self.config
        if inputs.source is None or inputs.target is None:
            raise TexmorphError(f"method {self.spec.id!r} needs the input views of both objects")
        self.stage_seconds = {}
        fcfg = dataclasses.replace(PRESETS[cfg.fit_preset], background=tuple(inputs.background))
        self.device = "cuda" if resolve_backend(fcfg.backend) == "gsplat" else "cpu"
        ends = fit_endpoints(inputs.source, inputs.target, fcfg, default_cache_dir(), progress)
        self.a, self.b = (g.detach() for g in ends.gaussians)
        self.stage_seconds.update(fit_a=ends.seconds[0], fit_b=ends.seconds[1])
        progress(0, 1, f"transport: debiased Sinkhorn between {cfg.support} + {cfg.support} support points")
        self.fwd, self.bwd = dual_flows(self.a, self.b, cfg)
        self.stage_seconds["transport"] = self.fwd.seconds
        self.stage_seconds["rendering"] = 0.0
        self._cache: dict[float, Gaussians] = {}

    def handover(self, t: float) -> float:
        """The weight of B's Gaussians at ``t`` (A's get 1 minus it)."""
        cfg = self.config
        return _smoothstep((t - cfg.handover_start) / (cfg.handover_end - cfg.handover_start))

    @torch.no_grad()
    def gaussians_at(self, t: float) -> Gaussians:
        """Both sets at ``t``: A's forward by t, B's backward by 1 - t, opacities handed over."""
        t = float(t)
        if t in self._cache:
            return self._cache[t]
        h = self.handover(t)
        parts = []
        if h < 1.0:
            parts.append(_along(self.a, self.fwd, self.b, t, 1.0 - h))
        if h > 0.0:
            parts.append(_along(self.b, self.bwd, self.a, 1.0 - t, h))
        out = parts[0] if len(parts) == 1 else Gaussians.cat(parts)
        if len(self._cache) >= 16:
            self._cache.pop(next(iter(self._cache)))
        self._cache[t] = out
        return out

    def render(self, camera: Camera, t: float) -> np.ndarray:
        from texmorph_gaussians.rendering import render_rgba

        t0 = time.perf_counter()
        out = render_rgba(self.gaussians_at(float(t)), camera, self.device)
        self.stage_seconds["rendering"] = self.stage_seconds.get("rendering", 0.0) + time.perf_counter() - t0
        return out

    #: Gaussians of each side a geometry file holds at most (evenly chosen; the same ones at every t).
    GEOMETRY_POINTS = 20_000

    def _geometry_pick(self, g: Gaussians) -> torch.Tensor:
        """Indices of the Gaussians of one fit that the geometry files hold: opacity at least 0.5 in the fit,
        at most :attr:`GEOMETRY_POINTS` of them, evenly spread over the fit's order."""
        keep = torch.nonzero(g.opacities.detach() >= 0.5).squeeze(1)
        if len(keep) > self.GEOMETRY_POINTS:
            keep = keep[torch.linspace(0, len(keep) - 1, self.GEOMETRY_POINTS).long()]
        return keep

    @torch.no_grad()
    def export_geometry(self, t: float, path: Path) -> None:
        """The centres of the morph's Gaussians at ``t`` as a PLY point cloud, in one order at every t:
        A's Gaussians of opacity at least 0.5 carried by t along the forward flow, then B's carried by 1 - t
        along the backward flow (at most 20 000 of each, the same ones at every t), so that point i is one
        Gaussian over t (docs/metrics.md, "Geometry over t"). Both sets are always there: at t = 0 B's
        Gaussians sit where the backward flow puts them on A, with no opacity in the frames."""
        import trimesh

        t = float(t)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        ia, ib = self._geometry_pick(self.a), self._geometry_pick(self.b)
        xa = self.a.means[ia].double() + t * self.fwd.dx[ia].double()
        xb = self.b.means[ib].double() + (1.0 - t) * self.bwd.dx[ib].double()
        trimesh.PointCloud(torch.cat([xa, xb]).numpy()).export(path)

    def export_gaussians(self, t: float, path: Path) -> None:
        """The Gaussians rendered at ``t`` (both sets, opacities handed over) as a 3DGS PLY, for viewers."""
        from texmorph_gaussians.ply import write_ply

        write_ply(Path(path), self.gaussians_at(float(t)), comments=[f"morphflow {self.spec.id} t={float(t):g}"])

    def summary(self) -> dict[str, Any]:
        """Per-pair facts: stage seconds, support sizes, the mean shift of each flow."""
        return {
            "stages": {k: round(v, 3) for k, v in self.stage_seconds.items()},
            "gaussians": [self.a.n, self.b.n],
            "support": [self.fwd.support, self.bwd.support],
            "mean_shift": [round(self.fwd.mean_shift, 4), round(self.bwd.mean_shift, 4)],
        }
