"""SemMorph3D's "solely point-based morphing" ablation (paper Sec. 4.3, Table 3 "w/o Mesh-Guided").

No mesh, no graph, no networks, no ARAP: the correspondence is a transport between the two
Gaussian fits in a joint position + colour space, computed as the ``morphflow`` baseline
computes it (:func:`texmorph_methods.morphflow.method.dual_flows`, its forward flow only), and
each of A's Gaussians is interpolated on its own from where it is to where the transport sends
it: ``mu(t) = mu + t dx``, colour ``c + t dc`` (the transport's colour change), opacity, scales
(matched by rank, as SemMorph3D matches them) and the higher SH linear to those of its partner,
the B Gaussian nearest to ``mu + dx``. Only A's Gaussians are drawn, at every t, as in
``semmorph3d``: what differs from it is the mesh guidance alone (the anchor, the graph and the
losses on it), not a handover between two fits as ``morphflow`` has.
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

from ..morphflow.method import Flow, dual_flows
from .appearance import axis_matched

__all__ = ["PointMorph", "PointPath", "GEOMETRY_POINTS"]

#: A's Gaussians a geometry file holds at most (opacity at least 0.5, evenly chosen; the same at every t).
GEOMETRY_POINTS = 20_000


@dataclass(eq=False)
class PointPath:
    """A's Gaussians each on its own way along ``flow`` to B (module docstring)."""

    a: Gaussians
    flow: Flow  # A -> B: displacement, colour change and partner of each of A's Gaussians
    partner: Gaussians  # [N] B's Gaussian nearest to where each of A's lands
    scales_end: torch.Tensor  # [N, 3] the partner's scales on A's axes (by rank)

    @classmethod
    def of(cls, a: Gaussians, b: Gaussians, flow: Flow) -> "PointPath":
        p = b.index(flow.partner)
        return cls(a, flow, p, torch.exp(axis_matched(a.log_scales, p.log_scales)))

    @torch.no_grad()
    def at(self, t: float) -> Gaussians:
        """The Gaussians at ``t``: the fit of A itself at t = 0."""
        ga, gp = self.a, self.partner
        if t == 0.0:
            return ga
        sh = ga.sh.clone()
        sh[:, 0] = ga.sh[:, 0] + t * self.flow.dc / SH_C0
        if sh.shape[1] > 1 and gp.sh.shape[1] == sh.shape[1]:
            sh[:, 1:] = (1 - t) * ga.sh[:, 1:] + t * gp.sh[:, 1:]
        scales = (1 - t) * ga.scales + t * self.scales_end
        op = (1 - t) * ga.opacities + t * gp.opacities
        return Gaussians(
            ga.means + t * self.flow.dx, ga.quats, torch.log(scales), torch.logit(op.clamp(1e-6, 1 - 1e-6)), sh
        )


class PointMorph:
    def __init__(self, spec: MethodSpec, config: Any):
        from texmorph_gaussians.fitting import PRESETS

        if config.fit_preset not in PRESETS:
            raise TexmorphError(f"{spec.id}: unknown fit_preset {config.fit_preset!r}. Available: {', '.join(PRESETS)}")
        self.spec, self.config = spec, config
        self.stage_seconds: dict[str, float] = {}
        self.device = "cpu"
        self._cache: dict[float, Gaussians] = {}

    def prepare_object(self, capture: Capture, background: tuple[float, float, float], progress: Any) -> None:
        """One object's Gaussian fit, into the cache where :meth:`prepare` finds it (shared with semmorph3d's)."""
        from texmorph_gaussians.fitting import PRESETS, fit_cached

        from ..fits import default_cache_dir

        fcfg = dataclasses.replace(PRESETS[self.config.fit_preset], background=tuple(background))
        fit_cached(capture, fcfg, default_cache_dir(), progress=lambda d, n, m: progress(d, n, f"Gaussian fit: {m}"))

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        from texmorph_gaussians.fitting import PRESETS, fit_endpoints
        from texmorph_gaussians.rendering import resolve_backend

        from ..fits import default_cache_dir

        cfg = self.config
        if inputs.source is None or inputs.target is None:
            raise TexmorphError(f"method {self.spec.id!r} needs the input views of both objects")
        self._cache = {}
        self.stage_seconds = {}
        fcfg = dataclasses.replace(PRESETS[cfg.fit_preset], background=tuple(inputs.background))
        self.device = "cuda" if resolve_backend(fcfg.backend) == "gsplat" else "cpu"
        ends = fit_endpoints(inputs.source, inputs.target, fcfg, default_cache_dir(), progress)
        self.a, self.b = (g.detach() for g in ends.gaussians)
        self.stage_seconds.update(fit_a=ends.seconds[0], fit_b=ends.seconds[1])
        progress(0, 1, f"transport: debiased Sinkhorn between {cfg.support} + {cfg.support} support points")
        self.flow: Flow = dual_flows(self.a, self.b, cfg)[0]
        self.stage_seconds["transport"] = self.flow.seconds
        self.stage_seconds["rendering"] = 0.0
        self.path = PointPath.of(self.a, self.b, self.flow)
        self._geometry = self._geometry_pick()

    @torch.no_grad()
    def gaussians_at(self, t: float) -> Gaussians:
        """A's Gaussians at ``t``, each on its own way to where the transport sends it; the fit itself at t = 0."""
        t = float(t)
        if t in self._cache:
            return self._cache[t]
        out = self.path.at(t)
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

    def _geometry_pick(self) -> torch.Tensor:
        """The A Gaussians the geometry files hold: opacity at least 0.5 in the fit, at most
        :data:`GEOMETRY_POINTS`, evenly spread over the fit's order (all of them if none is that opaque)."""
        keep = torch.nonzero(self.a.opacities.detach() >= 0.5).squeeze(1)
        if len(keep) == 0:
            keep = torch.arange(self.a.n)
        if len(keep) > GEOMETRY_POINTS:
            keep = keep[torch.linspace(0, len(keep) - 1, GEOMETRY_POINTS).long()]
        return keep

    @torch.no_grad()
    def export_geometry(self, t: float, path: Path) -> None:
        """The centres of the morph's Gaussians at ``t`` as a PLY point cloud with their colours, the same
        Gaussians in the same order at every t (point i is one Gaussian over t: docs/metrics.md, "Geometry
        over t")."""
        import trimesh

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        g = self.gaussians_at(float(t))
        keep = self._geometry
        cols = (g.sh[keep, 0] * SH_C0 + 0.5).clamp(0, 1).numpy()
        c = np.concatenate([np.round(cols * 255), np.full((len(cols), 1), 255)], 1).astype(np.uint8)
        trimesh.PointCloud(g.means[keep].double().numpy(), colors=c).export(path)

    def export_gaussians(self, t: float, path: Path) -> None:
        """The morph's Gaussians at ``t`` as a 3DGS PLY."""
        from texmorph_gaussians.ply import write_ply

        write_ply(
            Path(path),
            self.gaussians_at(float(t)),
            comments=["rasterize_mode antialiased", f"semmorph3d {self.spec.id} t={float(t):g}"],
        )

    def correspondence(self) -> dict[str, np.ndarray]:
        """Where the geometry's Gaussians of A go: ``source_points [n, 3]`` (their centres at t = 0),
        ``target_points [n, 3]`` (the centre of each one's partner on B) and ``target_points_soft``
        (where the transport sends it, ``mu + dx``)."""
        keep = self._geometry
        mu = self.a.means.detach()[keep]
        return {
            "source_points": mu.double().numpy(),
            "target_points": self.path.partner.means.detach()[keep].double().numpy(),
            "target_points_soft": (mu + self.flow.dx[keep]).double().numpy(),
        }

    def summary(self) -> dict[str, Any]:
        """Per-pair facts: stage seconds, the Gaussians, the support and the transport's mean shift."""
        return {
            "stages": {k: round(v, 3) for k, v in self.stage_seconds.items()},
            "gaussians": [self.a.n, self.b.n],
            "support": self.flow.support,
            "mean_shift": round(self.flow.mean_shift, 4),
            "partners_distinct": round(float(len(torch.unique(self.flow.partner))) / max(1, self.b.n), 4),
        }
