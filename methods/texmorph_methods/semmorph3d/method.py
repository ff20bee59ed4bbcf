"""SemMorph3D behind texmorph's Method interface (and all its variants: one class, config
switches).

``prepare`` runs, per pair: the two Gaussian fits (cached per object), the two scaffolds
(base mesh, graph, geodesics; cached per fit), the binding of each object's Gaussians to
its scaffold, the training of the correspondence and the flow, and the colour paths.
``render(camera, t)`` builds the Gaussians at t and renders them through the engine;
``export_geometry(t, path)`` writes the morphed mesh with vertex colours,
``export_gaussians(t, path)`` a 3DGS PLY, ``correspondence()`` where each source vertex goes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from texmorph import Camera, Capture, MethodInputs, MethodSpec, TexmorphError
from texmorph.imageio import atomic_write_bytes
from texmorph_gaussians.geometry.mesh import Mesh, closest_points
from texmorph_gaussians.model import SH_C0, Gaussians, rgb_to_sh

from .anchored import Anchored
from .appearance import (
    ColourPath,
    DetailPath,
    axis_matched,
    canonical_colours,
    local_correlation,
    smooth_vertices,
    smoothstep,
)
from .binding import bind
from .scaffold import Scaffold, build_scaffold, scaffold_key
from .train import (
    COLOUR_FIELDS,
    TRAIN_VERSION,
    Trajectory,
    load_networks,
    save_networks,
    train_pair,
    training_code_digest,
    training_fields,
)

__all__ = ["SemMorph3D", "check_config", "cache_dir", "train_key", "networks_cache_key"]


def cache_dir(kind: str) -> Path:
    """Where SemMorph3D keeps what it caches beside the fits: ``kind`` is ``scaffolds`` (meshes, graphs,
    geodesics), ``bound`` (refined mesh-bound models) or ``networks`` (trained pairs); under ``$TEXMORPH_HOME``."""
    from ..fits import default_cache_dir

    return default_cache_dir().parent / "semmorph3d" / kind


def train_key(cfg: Any, fit_ids: list[str]) -> str:
    """The key of a trained pair (``networks.pt``'s ``key``): the fits' cache ids and the fields training
    depends on, so that a resumed run, or a probe re-rendering saved networks, finds the same training."""
    train_doc = {"fits": fit_ids, "version": TRAIN_VERSION, **training_fields(cfg)}
    if cfg.anchor == "vertex":  # the same scaffolds and losses as 'mesh': the same training
        train_doc["anchor"] = "mesh"
    if cfg.smooth_in_training:
        train_doc.update({k: getattr(cfg, k) for k in COLOUR_FIELDS})
    if cfg.init_from:
        train_doc["init_from_sha256"] = (
            hashlib.sha256(Path(cfg.init_from).read_bytes()).hexdigest() if Path(cfg.init_from).is_file() else "missing"
        )
    return hashlib.sha256(json.dumps(train_doc, sort_keys=True).encode()).hexdigest()


def networks_cache_key(cfg: Any, key: str, fit_ids: list[str]) -> str:
    """The name of a trained pair in the shared cache (``cache_dir("networks")``): its :func:`train_key`,
    both scaffolds' keys, and the digest of the code that trains (``training_code_digest``: the
    training's modules and the torch and numba versions), so that a trained pair is reused only by a
    training that would compute the same bits (TRAIN_VERSION 3 and later: the same bits in any process)."""
    doc = {
        "train_key": key,
        "scaffolds": [scaffold_key(f, cfg) for f in fit_ids],
        "code": training_code_digest(bool(cfg.smooth_in_training)),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]


def _face_areas(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Areas ``[F]`` of the triangles ``faces [F, 3]`` (vertex indices) at ``vertices [V, 3]``."""
    p = vertices[faces]
    return torch.linalg.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], dim=-1).norm(dim=-1) / 2


def check_config(cfg: Any) -> None:
    """What the config record cannot check without importing the engine: the fit preset."""
    from texmorph_gaussians.fitting import PRESETS

    if cfg.fit_preset not in PRESETS:
        raise TexmorphError(f"semmorph3d: unknown fit_preset {cfg.fit_preset!r}. Available: {', '.join(PRESETS)}")


def _saved_networks(path: Path, key: str) -> dict[str, Any] | None:
    """The networks saved at ``path`` if they are a training of ``key`` (None if absent, unreadable or another key)."""
    if not path.is_file():
        return None
    try:
        d = load_networks(path)
    except (TexmorphError, OSError, RuntimeError, EOFError, pickle.UnpicklingError):  # torn or foreign: train again
        return None
    return d if d.get("key") == key else None


class SemMorph3D:
    def __init__(self, spec: MethodSpec, config: Any):
        check_config(config)
        self.spec, self.config = spec, config
        self.stage_seconds: dict[str, float] = {}
        self.device = "cpu"
        self._cache: dict[float, Gaussians] = {}  # the Gaussians at the last few t (runners go camera by camera)

    # --- prepare ---------------------------------------------------------------------
    def prepare_object(self, capture: Capture, background: tuple[float, float, float], progress: Any) -> None:
        """One object's Gaussian fit and scaffold (mesh, graph, geodesics), into the caches where
        :meth:`prepare` finds them; a cluster executor runs it once per object of a split."""
        from texmorph_gaussians.fitting import PRESETS, cache_path, fit_cached

        from ..fits import default_cache_dir

        fcfg = dataclasses.replace(PRESETS[self.config.fit_preset], background=tuple(background))
        progress(0, 2, f"Gaussian fit ({self.config.fit_preset})")
        g = fit_cached(capture, fcfg, default_cache_dir(), lambda d, n, m: progress(d, n, f"Gaussian fit: {m}"))
        progress(1, 2, f"scaffold ({self.config.anchor})")
        build_scaffold(
            g,
            list(capture.cameras),
            self.config,
            cache_dir("scaffolds"),
            cache_path(capture, fcfg, default_cache_dir()).stem,
        )

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        """Fits, scaffolds, binding, training and colour paths of one pair (module docstring), each stage timed."""
        from texmorph_gaussians.fitting import PRESETS
        from texmorph_gaussians.rendering import resolve_backend

        cfg = self.config
        if inputs.source is None or inputs.target is None:
            raise TexmorphError(f"method {self.spec.id!r} needs the input views of both objects")
        self._cache = {}
        self.stage_seconds = {}
        self.background = tuple(inputs.background)
        fcfg = dataclasses.replace(PRESETS[cfg.fit_preset], background=tuple(inputs.background))
        self.device = "cuda" if resolve_backend(fcfg.backend) == "gsplat" else "cpu"
        captures = (inputs.source, inputs.target)
        fits, fit_ids = self._fits(captures, fcfg, progress)
        scs = self._scaffolds(fits, captures, fit_ids, progress)
        t0 = time.perf_counter()
        self._bind(fits, captures, scs, fcfg, fit_ids, progress)
        self.stage_seconds["binding"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.traj: Trajectory = self._trained(scs, fit_ids, Path(workdir), progress)
        self.stage_seconds["training"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._setup_paths()
        self.stage_seconds["colours"] = time.perf_counter() - t0
        self.stage_seconds["rendering"] = 0.0

    def _fits(self, captures: tuple[Capture, Capture], fcfg: Any, progress: Any) -> tuple[list[Gaussians], list[str]]:
        """The Gaussian fits of A and B (cached per object, through the engine's one prologue) and their cache ids."""
        from texmorph_gaussians.fitting import fit_endpoints

        from ..fits import default_cache_dir

        ends = fit_endpoints(captures[0], captures[1], fcfg, default_cache_dir(), progress)
        self.stage_seconds.update(fit_a=ends.seconds[0], fit_b=ends.seconds[1])
        return list(ends.gaussians), list(ends.ids)

    def _scaffolds(
        self, fits: list[Gaussians], captures: tuple[Capture, Capture], fit_ids: list[str], progress: Any
    ) -> list[Scaffold]:
        """Both scaffolds (cached per fit), with what building them cost now (0 for a cached one; its stats
        keep the build time)."""
        cfg = self.config
        sc_dir = cache_dir("scaffolds")
        scs = []
        t0 = time.perf_counter()
        for g, cap, fid in zip(fits, captures, fit_ids):
            progress(0, 1, f"scaffold: {cfg.anchor} ({cfg.mesh_extractor}, {cfg.mesh_vertices} vertices), geodesics")
            scs.append(
                build_scaffold(g, list(cap.cameras), cfg, sc_dir, fid, lambda m: progress(0, 1, f"scaffold: {m}"))
            )
        self.stage_seconds["scaffolds"] = time.perf_counter() - t0
        self.stage_seconds["mesh"] = sum(
            float(s.stats.get("mesh_seconds", 0)) for s in scs if not s.stats.get("cached")
        )
        self.stage_seconds["geodesics"] = sum(
            float(s.stats.get("geodesic_seconds", 0)) for s in scs if not s.stats.get("cached")
        )
        self.scaffold_stats = [s.stats for s in scs]
        return scs

    def _bind(
        self,
        fits: list[Gaussians],
        captures: tuple[Capture, Capture],
        scs: list[Scaffold],
        fcfg: Any,
        fit_ids: list[str],
        progress: Any,
    ) -> None:
        """``self.a``, ``self.b``: each fit bound to its scaffold, or its refined bound model (``refine_steps``)."""
        cfg = self.config
        self.refine_stats: list[dict[str, Any]] = []
        if cfg.refine_steps > 0:
            anchored = []
            for g, cap, sc, fid in zip(fits, captures, scs, fit_ids):
                model, st = self._refined(g, cap, sc, fcfg, fid, progress)
                self.refine_stats.append(st)
                v0 = torch.as_tensor(sc.vertices, dtype=torch.float32)
                with torch.no_grad():
                    anchored.append(Anchored.of(model.gaussians(v0), sc, model.binding))
            self.a, self.b = anchored
            self.stage_seconds["refine"] = sum(
                float(st.get("seconds", 0)) for st in self.refine_stats if not st.get("cached")
            )
        else:
            nearest = cfg.anchor == "vertex"
            self.a = Anchored.of(fits[0], scs[0], nearest_vertex=nearest, mode=cfg.binding)
            self.b = Anchored.of(fits[1], scs[1], nearest_vertex=nearest, mode=cfg.binding)

    def _trained(self, scs: list[Scaffold], fit_ids: list[str], workdir: Path, progress: Any) -> Trajectory:
        """The trained pair: the networks of ``workdir/networks.pt`` when a resumed run left them with this
        key, else those of the shared cache (an earlier run, or another variant with the same training),
        else a training (from ``init_from`` if set); saved in both. One process trains a key at a time
        (a lock beside the entry): another that needs it waits and reads it."""
        from texmorph.filelock import exclusive

        cfg = self.config
        colours = None
        if cfg.smooth_in_training:
            colours = (
                self.a.vertex_colours(canonical_colours(self.a.g)),
                self.b.vertex_colours(canonical_colours(self.b.g)),
            )
        key = train_key(cfg, fit_ids)
        net_path = workdir / "networks.pt"
        shared = cache_dir("networks") / f"{networks_cache_key(cfg, key, fit_ids)}.pt"
        self.networks_source = "run folder"
        saved = _saved_networks(net_path, key)  # a resumed run: this pair was trained, its frames were not all written
        if saved is None:
            with exclusive(
                shared.with_suffix(".lock"), lambda: progress(0, 1, "waiting for another process training this pair")
            ):
                saved = _saved_networks(shared, key)
                if saved is None:
                    init = load_networks(cfg.init_from) if cfg.init_from else None
                    traj = train_pair(
                        scs[0], scs[1], cfg, lambda i, n, msg: progress(i, n, msg), init=init, colours=colours
                    )
                    save_networks(shared, traj, cfg, key)
                self.networks_source = "cache" if saved is not None else "trained"
                # kept with the run too: init_from=<run>/work/<pair>/networks.pt
                atomic_write_bytes(net_path, shared.read_bytes())
                if saved is None:
                    return traj
        progress(
            0,
            1,
            f"trained networks from the {self.networks_source} (trained in {float(saved.get('seconds', 0)):.0f} s)",
        )
        traj = train_pair(
            scs[0],
            scs[1],
            dataclasses.replace(cfg, finetune_iterations=0, flow_refine_iterations=0),
            None,
            init=saved,
            colours=colours,
        )
        traj.history, traj.seconds = saved.get("history", []), float(saved.get("seconds", 0.0))
        traj.grad_ratios = saved.get("grad_ratios", [])
        return traj

    @property
    def trained_from_cache(self) -> bool:
        """Whether this pair's networks were read (from the run folder or the shared cache), not trained now."""
        return self.networks_source != "trained"

    def _refined(self, g: Gaussians, capture: Capture, sc: Scaffold, fcfg: Any, fit_id: str, progress: Any):
        """The mesh-bound model of one object refined on its input views (:mod:`.refine`),
        cached beside the scaffolds by fit, scaffold and refinement fields."""
        from .refine import REFINE_FIELDS, REFINE_VERSION, BoundModel, refine_binding

        cfg = self.config
        doc = {
            "version": REFINE_VERSION,
            "fit": fit_id,
            "scaffold": scaffold_key(fit_id, cfg),
            "seed": cfg.seed,
            **{k: getattr(cfg, k) for k in REFINE_FIELDS},
        }
        key = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]
        path = cache_dir("bound") / f"{key}.pt"
        if path.is_file():
            d = torch.load(path, weights_only=False)
            return BoundModel.from_state(d["model"]), {**d["stats"], "cached": True}
        model, stats = refine_binding(
            g,
            sc.mesh,
            list(capture.cameras),
            capture.load_images(),
            fcfg,
            cfg.refine_steps,
            cfg.refine_offset_weight,
            cfg.refine_lr_offset,
            cfg.seed,
            lambda i, n, msg: progress(i, n, msg),
            mode=cfg.binding,
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save({"model": model.state(), "stats": stats, "doc": doc}, tmp)
        tmp.replace(path)
        return model, stats

    def _setup_paths(self) -> None:
        """Targets at t = 1 (partners, colours), the B side of the bidirectional morph, and
        the colour paths with their time-dependent term."""
        cfg = self.config
        from scipy.spatial import cKDTree

        a, b, traj = self.a, self.b, self.traj
        self.v_end = traj.vertices(1.0)
        with torch.no_grad():
            mu_end = a.means(self.v_end)
        pool_b = b.near_surface() if cfg.partners == "opaque" else np.arange(b.g.n)
        _, nn = cKDTree(b.g.means.detach().double().numpy()[pool_b]).query(mu_end.double().numpy(), k=1)
        self.partner = torch.as_tensor(pool_b[nn], dtype=torch.int64)
        ca = canonical_colours(a.g)
        cb = canonical_colours(b.g)
        vc_a = a.vertex_colours(ca)  # [n, 3]
        vc_b = b.vertex_colours(cb)  # [m, 3]
        if cfg.colour_target == "pi":
            target = self._gaussian_from_vertices(a, traj.pi @ vc_b)
        else:
            target = cb[self.partner]
        self.path_a = ColourPath.linear(ca, target)
        if cfg.appearance == "paper":
            self.path_a.optimise(
                a.weights,
                a.scaffold.edges,
                a.scaffold.edge_geodesic(),
                cfg.lambda_smooth,
                cfg.colour_fidelity,
                cfg.colour_iterations,
                cfg.seed,
            )
        self.path_b = None
        if cfg.bidirectional:
            self._setup_reverse(vc_a, cb)
        self._fade_a = self._fade_b = None
        self._rest_area_a = None
        if cfg.stretch_fade > 0 and a.binding is not None:
            self._rest_area_a = _face_areas(traj.v_src, a.binding.faces)  # per face
        if cfg.floater_offset > 0:
            self._fade_a, self._fade_b = self._far_or_faint(a), self._far_or_faint(b)
        if cfg.appearance == "detail":
            self._setup_detail(ca, cb, vc_a, vc_b)

    def _unstretched(self, v: torch.Tensor) -> torch.Tensor | float:
        """``[N]`` in [0, 1], A's Gaussians' opacity factor at vertices ``v`` for ``stretch_fade``: 1 where the
        face has grown less than ``stretch_fade`` times in area since rest, 0 beyond twice that (a
        smoothstep between)."""
        if self._rest_area_a is None:
            return 1.0
        b = self.a.binding
        ratio = _face_areas(v, b.faces) / self._rest_area_a.clamp_min(1e-12)
        s0 = self.config.stretch_fade
        return 1 - smoothstep((ratio[b.face] - s0) / s0)

    def _far_or_faint(self, side: Anchored) -> torch.Tensor:
        """``[N]`` bool: Gaussians that leave the morph at its start (A) or join it at its end (B):
        farther than ``floater_offset`` mean edge lengths off their face, or nearly transparent."""
        far = side.g.opacities.detach() < 0.05
        if side.binding is not None:
            far |= side.binding.offset.abs() > self.config.floater_offset * side.mean_edge
        return far

    def _setup_detail(self, ca: torch.Tensor, cb: torch.Tensor, vc_a: torch.Tensor, vc_b: torch.Tensor) -> None:
        """``appearance='detail'``: each Gaussian's colour is a low-frequency part, carried through
        Pi (vertex colours smoothed over the mesh ``detail_lowpass`` times: the colour of the part),
        plus a detail part (the rest of its colour): its own at one end, its
        partner's on the other object at the other (A's Gaussians: the B Gaussian nearest to
        where it is at t = 1; B's: the A Gaussian nearest to where it is at t = 0). The detail is
        blended with the variance-preserving weights ((1-t) h0 + t h1) / sqrt((1-t)^2 + t^2 +
        2 t (1-t) rho), rho in [0, 1] the correlation of the two details around the Gaussian
        (how alike the partners are): alike partners blend linearly, unrelated ones keep their
        contrast instead of averaging to a grey."""
        from scipy.spatial import cKDTree

        a, b, traj = self.a, self.b, self.traj
        lf_va = smooth_vertices(vc_a, a.scaffold.edges, self.config.detail_lowpass)
        lf_vb = smooth_vertices(vc_b, b.scaffold.edges, self.config.detail_lowpass)
        lf_a = self._gaussian_from_vertices(a, lf_va)
        lf_b = self._gaussian_from_vertices(b, lf_vb)
        hf_a, hf_b = ca - lf_a, cb - lf_b
        with torch.no_grad():
            v0 = self.traj.v_src
            vb0 = (self._rev_bary[..., None] * v0[self._rev_face]).sum(1)  # B's scaffold on A's rest surface
            mu_b0 = b.means(vb0)
        pool_a = a.near_surface() if self.config.partners == "opaque" else np.arange(a.g.n)
        _, nn = cKDTree(a.g.means.detach().double().numpy()[pool_a]).query(mu_b0.double().numpy(), k=1)
        partner_a = torch.as_tensor(pool_a[nn], dtype=torch.int64)
        pa, pb = self.partner, partner_a
        self._detail_a = DetailPath(
            lf_a,
            self._gaussian_from_vertices(a, traj.pi @ lf_vb),
            hf_a,
            hf_b[pa],
            local_correlation(a.g.means.detach(), hf_a, hf_b[pa]),
            b.g.sh[pa, 1:],
        )
        self._detail_b = DetailPath(
            self._gaussian_from_vertices(b, traj.pi_reverse @ lf_va),
            lf_b,
            hf_a[pb],
            hf_b,
            local_correlation(b.g.means.detach(), hf_a[pb], hf_b),
            a.g.sh[pb, 1:],
        )

    @staticmethod
    def _gaussian_from_vertices(side: Anchored, vertex_values: torch.Tensor) -> torch.Tensor:
        """Per-Gaussian values ``[N, C]`` interpolated from vertex values ``[V, C]`` (barycentric)."""
        if side.binding is not None:
            w = side.binding.bary.clamp(0, 1)
            w = w / w.sum(1, keepdim=True).clamp_min(1e-12)
            vid = side.binding.faces[side.binding.face]  # [N, 3]
            return (w[..., None] * vertex_values[vid]).sum(1)
        return vertex_values[side.node]

    def _setup_reverse(self, vc_a: torch.Tensor, cb: torch.Tensor) -> None:
        """Put B's scaffold on A's morphed surface: each B vertex follows the point of A's
        t = 1 scaffold nearest to it, plus its residual scaled by t, so V_B(1) = V_B."""
        a, b, traj = self.a, self.b, self.traj
        vb = torch.as_tensor(b.scaffold.vertices, dtype=torch.float32)
        v_end = self.v_end.double().numpy()
        if a.scaffold.faces is not None:
            q, _, face = closest_points(Mesh(v_end, a.scaffold.faces), b.scaffold.vertices)
            bd = bind(Mesh(v_end, a.scaffold.faces), q)  # q lies on its face: offset 0
            self._rev_face = torch.as_tensor(a.scaffold.faces[face], dtype=torch.int64)
            self._rev_bary = bd.bary
        else:
            from scipy.spatial import cKDTree

            _, nn = cKDTree(v_end).query(b.scaffold.vertices, k=1)
            self._rev_face = torch.as_tensor(np.stack([nn] * 3, 1), dtype=torch.int64)
            self._rev_bary = torch.full((len(nn), 3), 1.0 / 3.0)
        on_a = (self._rev_bary[..., None] * self.v_end[self._rev_face]).sum(1)
        self._rev_residual = vb - on_a
        src_col = self._gaussian_from_vertices(b, traj.pi_reverse @ vc_a)
        self.path_b = ColourPath.linear(src_col, cb)
        cfg = self.config
        if cfg.appearance == "paper":
            self.path_b.optimise(
                b.weights,
                b.scaffold.edges,
                b.scaffold.edge_geodesic(),
                cfg.lambda_smooth,
                cfg.colour_fidelity,
                cfg.colour_iterations,
                cfg.seed + 1,
            )
        gen = torch.Generator().manual_seed(cfg.seed)
        self._switch_a = torch.rand(a.g.n, generator=gen)
        self._switch_b = torch.rand(b.g.n, generator=gen)

    # --- the morph at t -----------------------------------------------------------------
    def _residual_weight(self, t: float) -> float:
        """How much of its residual (its own place minus its place on A's morphed surface) a vertex
        of B has covered at t: t (``residual='linear'``), or a smoothstep over [handover_end, 1]."""
        if self.config.residual == "linear":
            return float(t)
        lo = self.config.handover_end
        return float(smoothstep(torch.tensor((t - lo) / max(1e-9, 1.0 - lo)))) if lo < 1 else float(t >= 1)

    def _handover(self, t: float, switch: torch.Tensor) -> torch.Tensor:
        """Weight of B's Gaussians at t (A's get 1 minus it), per Gaussian ``[N]``."""
        cfg = self.config
        lo, hi = cfg.handover_start, cfg.handover_end
        if cfg.handover == "fade":
            return smoothstep(torch.full_like(switch, (t - lo) / (hi - lo)))
        width = 0.1 * (hi - lo)
        centre = lo + width / 2 + switch * (hi - lo - width)
        return smoothstep((t - centre) / width + 0.5)

    @torch.no_grad()
    def vertices_at(self, t: float) -> torch.Tensor:
        return self.traj.vertices(t)

    @torch.no_grad()
    def gaussians_at(self, t: float) -> Gaussians:
        """The morph's Gaussians at ``t`` (both sets for the bidirectional variant)."""
        t = float(t)
        if t in self._cache:
            return self._cache[t]
        cfg = self.config
        a, b = self.a, self.b
        v = self.vertices_at(t)
        va0 = self.traj.v_src
        ga = a.g
        means = a.means(v)
        quats = a.rotations(v, va0) if cfg.face_rotations else ga.quats
        sh = ga.sh.clone()
        detail = cfg.appearance == "detail"
        sh[:, 0] = rgb_to_sh(self._detail_a.at(t) if detail else self.path_a.at(t))
        fade_a = 1.0 if self._fade_a is None else torch.where(self._fade_a, 1 - smoothstep(torch.tensor(t / 0.1)), 1.0)
        if not cfg.bidirectional:
            gp = b.g.index(self.partner)
            if sh.shape[1] > 1 and gp.sh.shape[1] == sh.shape[1]:
                sh[:, 1:] = (1 - t) * ga.sh[:, 1:] + t * gp.sh[:, 1:]
            scales = (1 - t) * ga.scales + t * torch.exp(axis_matched(ga.log_scales, gp.log_scales))
            op = ((1 - t) * ga.opacities + t * gp.opacities) * fade_a
            out = Gaussians(means, quats, torch.log(scales), torch.logit(op.clamp(1e-6, 1 - 1e-6)), sh)
        else:
            h_a = self._handover(t, self._switch_a)
            op_a = ga.opacities * (1 - h_a) * fade_a * self._unstretched(v)
            if detail and sh.shape[1] > 1 and self._detail_a.sh_rest_other.shape[1] == sh.shape[1] - 1:
                sh[:, 1:] = (1 - t) * ga.sh[:, 1:] + t * self._detail_a.sh_rest_other
            side_a = Gaussians(means, quats, ga.log_scales, torch.logit(op_a.clamp(1e-6, 1 - 1e-6)), sh)
            gb = b.g
            vb = (self._rev_bary[..., None] * v[self._rev_face]).sum(1) + self._residual_weight(t) * self._rev_residual
            shb = gb.sh.clone()
            shb[:, 0] = rgb_to_sh(self._detail_b.at(t) if detail else self.path_b.at(t))
            if detail and shb.shape[1] > 1 and self._detail_b.sh_rest_other.shape[1] == shb.shape[1] - 1:
                shb[:, 1:] = (1 - t) * self._detail_b.sh_rest_other + t * gb.sh[:, 1:]
            vb0 = torch.as_tensor(b.scaffold.vertices, dtype=torch.float32)
            qb = b.rotations(vb, vb0) if cfg.face_rotations else gb.quats
            fade_b = (
                1.0
                if self._fade_b is None
                else torch.where(self._fade_b, smoothstep(torch.tensor((t - 0.9) / 0.1)), 1.0)
            )
            op_b = gb.opacities * self._handover(t, self._switch_b) * fade_b
            side_b = Gaussians(b.means(vb), qb, gb.log_scales, torch.logit(op_b.clamp(1e-6, 1 - 1e-6)), shb)
            keep_a, keep_b = op_a > 1e-4, op_b > 1e-4
            out = Gaussians.cat([side_a.index(keep_a), side_b.index(keep_b)])
        if len(self._cache) >= 16:
            self._cache.pop(next(iter(self._cache)))
        self._cache[t] = out
        return out

    @torch.no_grad()
    def mesh_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The morph's mesh at ``t``: vertices ``[V, 3]``, faces ``[F, 3]``, vertex colours
        ``[V, 3]`` in [0, 1] (what :meth:`export_geometry` writes)."""
        t = float(t)
        if self.a.scaffold.faces is None:
            raise TexmorphError(
                f"method {self.spec.id!r}: render='mesh' needs a mesh (anchor='mesh' or 'vertex'), "
                f"got anchor={self.config.anchor!r}"
            )
        v = self.vertices_at(t)
        side, verts = self.a, v
        colours = self.a.vertex_colours(self.path_a.at(t))
        if self.config.bidirectional and t >= 0.5:
            side = self.b
            verts = (self._rev_bary[..., None] * v[self._rev_face]).sum(1) + self._residual_weight(
                t
            ) * self._rev_residual
            colours = self.b.vertex_colours(self.path_b.at(t))
        return verts.double().numpy(), side.scaffold.faces, colours.clamp(0, 1).double().numpy()

    def render(self, camera: Camera, t: float) -> np.ndarray:
        from texmorph_gaussians.rendering import render_rgba

        t0 = time.perf_counter()
        if self.config.render == "mesh":
            from texmorph.raster import render_mesh

            verts, faces, colours = self.mesh_at(float(t))
            out = render_mesh(Mesh(verts, faces), camera, vertex_colors=colours)
            self.stage_seconds["rendering"] = self.stage_seconds.get("rendering", 0.0) + time.perf_counter() - t0
            return out
        out = render_rgba(self.gaussians_at(float(t)), camera, self.device)
        self.stage_seconds["rendering"] = self.stage_seconds.get("rendering", 0.0) + time.perf_counter() - t0
        return out

    # --- outputs ------------------------------------------------------------------------
    @torch.no_grad()
    def export_geometry(self, t: float, path: Path) -> None:
        """The morph's geometry at ``t`` as PLY: the deformed mesh with vertex colours (A's
        mesh, also for anchor='vertex'; for the bidirectional morph B's mesh from t = 0.5 on); for anchor='points',
        the centres of the Gaussians with opacity above 0.5 (at most 20 000, evenly chosen)."""
        t = float(t)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if self.a.scaffold.faces is None:
            import trimesh

            g = self.gaussians_at(t)
            keep = torch.nonzero(g.opacities > 0.5).squeeze(1)
            keep = keep[torch.linspace(0, len(keep) - 1, min(len(keep), 20_000)).long()] if len(keep) else keep
            cols = (g.sh[keep, 0] * SH_C0 + 0.5).clamp(0, 1).numpy()
            c = np.concatenate([np.round(cols * 255), np.full((len(cols), 1), 255)], 1).astype(np.uint8)
            trimesh.PointCloud(g.means[keep].double().numpy(), colors=c).export(path)
            return
        verts, faces, colours = self.mesh_at(t)
        Mesh(verts, faces).save(path, colours)

    def export_gaussians(self, t: float, path: Path) -> None:
        """The morph's Gaussians at ``t`` as a 3DGS PLY (antialiased rasterize mode)."""
        from texmorph_gaussians.ply import write_ply

        write_ply(
            Path(path),
            self.gaussians_at(float(t)),
            comments=["rasterize_mode antialiased", f"semmorph3d {self.spec.id} t={float(t):g}"],
        )

    def correspondence(self) -> dict[str, np.ndarray]:
        """Where each source scaffold vertex goes on the target: ``source_points [n, 3]`` (A's
        vertices at t = 0), ``target_points [n, 3]`` (the target vertex of highest Pi) and
        ``target_points_soft [n, 3]`` (``Pi V_T``), all in the normalised frames."""
        pi = self.traj.pi
        return {
            "source_points": self.traj.v_src.double().numpy(),
            "target_points": self.traj.v_tgt[pi.argmax(1)].double().numpy(),
            "target_points_soft": (pi @ self.traj.v_tgt).double().numpy(),
        }

    def summary(self) -> dict[str, Any]:
        """Per-pair facts worth recording: stage seconds, scaffold statistics, final losses."""
        last = self.traj.history[-1] if self.traj.history else {}
        pi = self.traj.pi
        ent = float(-(pi * torch.log(pi.clamp_min(1e-12))).sum(1).mean())
        out = {
            "stages": {k: round(v, 3) for k, v in self.stage_seconds.items()},
            "training_seconds_when_trained": round(self.traj.seconds, 3),
            "resumed_training": self.trained_from_cache,
            "networks_from": self.networks_source,  # trained | cache (an earlier run's) | run folder (resumed)
            # the training this pair did not redo (texmorph adds it to the pair's seconds: docs/methods.md)
            "reused_seconds": round(self.traj.seconds, 3) if self.trained_from_cache else 0.0,
            "scaffolds": self.scaffold_stats,
            "final_losses": {k: v for k, v in last.items() if k != "it"},
            "pi_entropy": round(ent, 4),
            "pi_coverage": round(float(len(torch.unique(pi.argmax(1)))) / pi.shape[1], 4),
        }
        if self.traj.grad_ratios:  # how much of each step each weighted loss term drives (docs/semmorph3d.md)
            out["grad_norm_ratio"] = {k: round(v, 4) for k, v in self.traj.grad_ratio_means().items()}
            out["grad_norm_ratio_steps"] = [
                {k: (v if k == "it" else round(v, 4)) for k, v in r.items()} for r in self.traj.grad_ratios
            ]
        if self.traj.stats:
            out["correspondence"] = self.traj.stats
        if self.refine_stats:
            out["refined_binding"] = self.refine_stats
        return out
