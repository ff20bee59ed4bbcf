"""Training the correspondence and the morphing flow of one pair (paper Sec. 3.3).

``train_pair(src, tgt, config)`` optimises both GCNs with Adam on
``lambda_geo L_geo + lambda_arap L_arap + lambda_align L_align`` (Eqs. 5, 6, 8) and, with
``smooth_in_training``, ``lambda_smooth L_smooth`` (Eq. 7) on the vertex colours
``C(t) = (1 - t) C_A + t Pi C_B`` at the sampled times, so that L_smooth's gradient reaches Pi
(Eq. 9 as one objective); it returns a :class:`Trajectory`: the vertices at any t, Pi, and
the networks to save. The time-dependent colour term itself is fitted in :mod:`.appearance`.

Schedule (``recipe="semmorph3d"``): for the first ``warmup`` fraction of the steps the path is
the single step 0 -> 1; afterwards each step draws ``time_samples`` stratified intermediate
times. ``recipe="neuromorph"`` is NeuroMorph's training as its public code has it
(``interpolation_net.py``, ``main_train.py``): uniform times k / (T + 1), T = 0 for the first
half of the steps, then 1, 3 and 7 (its 300 / 450 / 525 of 600 epochs); the symmetric,
unnormalised ARAP of consecutive states (:func:`~texmorph_methods.semmorph3d.arap.arap_energy_edges`)
from V itself to t = 1; alignment ``(201 / n)(|Pi V_T - X(1)|^2 + |V_T - Pi' X(1)|^2)`` (sums);
``lambda_geo mean((Pi D_T Pi^T - D_S)^2)`` on unnormalised geodesics, switched off after the
first half.

``semmorph3d-plus`` adds (not in the paper): intrinsic descriptors (HKS / WKS,
:mod:`texmorph_methods.semmorph3d.spectral`) as extra GCN inputs (``descriptors``); a global
rotation search (``align="rotation"``, :func:`.correspondence.rotation_search`) that turns A
into B's frame before Pi, the trajectory turning rigidly from A's pose to B's while it
morphs; and a sharp Pi (``correspondence="sinkhorn"``, annealed log-domain Sinkhorn on the
trained features' cosines) against which the flow alone is trained for
``flow_refine_iterations`` more steps. Every random choice comes from one generator seeded by
``config.seed``, so a CPU run is repeatable for the same torch version and thread count.
"""

from __future__ import annotations

import functools
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from texmorph.errors import TexmorphError
from texmorph_gaussians.fpstate import pinned_float_state
from texmorph_gaussians.threads import deterministic_torch_ops

from .arap import arap_energy_edges, face_edges
from .losses import alignment_to, arap_path, geodesic_distortion, texture_smoothness
from .networks import FeatureNet, FlowNet, column_softmax_product, row_softmax_products, soft_correspondences
from .scaffold import Scaffold

__all__ = [
    "MorphNets",
    "Trajectory",
    "Alignment",
    "train_pair",
    "grad_checkpoints",
    "GRAD_CHECKPOINTS",
    "save_networks",
    "load_networks",
    "NETWORKS_FORMAT",
    "TRAIN_FIELDS",
    "LATER_TRAIN_FIELDS",
    "training_fields",
    "training_code_digest",
    "TRAINING_MODULES",
    "COLOUR_FIELDS",
    "TRAIN_VERSION",
]

NETWORKS_FORMAT = "texmorph-semmorph3d-networks-1"
#: Bumped when a change here changes what training produces (part of the cache key).
TRAIN_VERSION = "4"  # 3: torch's deterministic operators, the compiled graph product and rotations; 4: the
# geodesic term on the 64 largest entries of each row of Pi (geo_topk)
#: The config fields training depends on; variants that differ only elsewhere (colours,
#: handover, Gaussian rotations) share one trained pair.
TRAIN_FIELDS = (
    "mesh_extractor",
    "mesh_resolution",
    "mesh_vertices",
    "anchor",
    "graph",
    "knn",
    "reject_shortcuts",
    "hidden",
    "layers",
    "sigma",
    "iterations",
    "lr",
    "time_samples",
    "warmup",
    "geo_rows",
    "geo_topk",
    "lambda_geo",
    "lambda_arap",
    "lambda_align",
    "align_reverse",
    "geo_schedule",
    "seed",
    "init_from",
    "finetune_iterations",
    "recipe",
    "smooth_in_training",
    "descriptors",
    "align",
    "correspondence",
    "sinkhorn_eps",
    "flow_refine_iterations",
)
#: fields added after TRAIN_VERSION 2, with the default at which training is what it was before them:
#: they enter a training's key only when set otherwise, so earlier trainings keep their keys
LATER_TRAIN_FIELDS = {"sinkhorn_column_kl": 0.0}


#: the modules whose code decides what a training produces (besides its inputs and config): a trained
#: pair is cached under a digest of their bytes, so that an edit to any of them trains again even when
#: TRAIN_VERSION was not bumped; with smooth_in_training the colours' modules too
TRAINING_MODULES = (
    "texmorph_methods.semmorph3d.train",
    "texmorph_methods.semmorph3d.networks",
    "texmorph_methods.semmorph3d.losses",
    "texmorph_methods.semmorph3d.arap",
    "texmorph_methods.semmorph3d.kernels",
    "texmorph_methods.semmorph3d.correspondence",
    "texmorph_methods.semmorph3d.spectral",
    "texmorph_gaussians.fpstate",
    "texmorph_gaussians.threads",
)
COLOUR_MODULES = (
    "texmorph_methods.semmorph3d.anchored",
    "texmorph_methods.semmorph3d.appearance",
    "texmorph_methods.semmorph3d.binding",
    "texmorph_methods.semmorph3d.refine",
)


@functools.lru_cache(maxsize=2)
def training_code_digest(colours: bool = False) -> str:
    """sha256 over the source files of :data:`TRAINING_MODULES` (and :data:`COLOUR_MODULES` when
    ``colours``) and the versions of torch and numba, which compute the training's numbers."""
    import importlib.util

    import numba

    h = hashlib.sha256(f"torch {torch.__version__}\nnumba {numba.__version__}\n".encode())
    for name in TRAINING_MODULES + (COLOUR_MODULES if colours else ()):
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise TexmorphError(f"semmorph3d: cannot find the source of {name} to key the trained networks")
        h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes() + b"\0")
    return h.hexdigest()


def training_fields(config: Any) -> dict[str, Any]:
    """The config fields a training depends on, as its cache key holds them (TRAIN_FIELDS, and each of
    LATER_TRAIN_FIELDS that differs from its default)."""
    out = {k: getattr(config, k) for k in TRAIN_FIELDS}
    out.update({k: getattr(config, k) for k, d in LATER_TRAIN_FIELDS.items() if getattr(config, k, d) != d})
    return out


#: with smooth_in_training, the colours enter training: the fields that decide them are part of the key
COLOUR_FIELDS = (
    "fit_preset",
    "refine_steps",
    "refine_offset_weight",
    "refine_lr_offset",
    "binding",
    "lambda_smooth",
    "anchor",
)
#: HKS and WKS channels of the ``descriptors="spectral"`` GCN inputs, from this many eigenpairs
N_HKS, N_WKS, N_EIGEN = 8, 16, 64


class MorphNets(nn.Module):
    def __init__(self, hidden: int = 128, layers: int = 5, extra_inputs: int = 0):
        super().__init__()
        self.features = FeatureNet(hidden, layers, extra_inputs=extra_inputs)
        self.flow = FlowNet(hidden, layers)


@dataclass
class Side:
    """A scaffold as tensors."""

    v: torch.Tensor  # [V, 3]
    nrm: torch.Tensor  # [V, 3]
    adj: torch.Tensor  # sparse [V, V]
    arap_edges: torch.Tensor  # [2E, 2] directed
    geo: torch.Tensor  # [V, V] normalised by its mean
    geo_raw: torch.Tensor  # [V, V] object units (NeuroMorph's)
    face_edges: torch.Tensor | None  # [3F, 2] the edges of every face (NeuroMorph's ARAP)
    desc: torch.Tensor | None = None  # [V, D] extra GCN inputs (intrinsic descriptors)
    geo_symmetric: bool = False  # geo is exactly symmetric (the geodesic term's cheaper backward)

    @classmethod
    def of(cls, sc: Scaffold) -> "Side":
        dir_edges = np.concatenate([sc.edges, sc.edges[:, ::-1]])
        geo = torch.as_tensor(sc.geodesic, dtype=torch.float32)
        fe = None if sc.faces is None else torch.as_tensor(face_edges(sc.faces), dtype=torch.int64)
        return cls(
            torch.as_tensor(sc.vertices, dtype=torch.float32),
            torch.as_tensor(sc.normals, dtype=torch.float32),
            sc.adjacency(),
            torch.as_tensor(np.ascontiguousarray(dir_edges), dtype=torch.int64),
            geo / geo.mean().clamp_min(1e-12),
            geo,
            fe,
            geo_symmetric=bool(torch.equal(geo, geo.T)),
        )


@dataclass(frozen=True, eq=False)
class Alignment:
    """A rigid motion ``x -> R (x - c_src) + c_tgt`` taking the source into the target's frame,
    and the path from the identity to it: at t the rotation by (1 - t) of R's angle back, about
    the centre ``(1 - t) c_src + t c_tgt``."""

    R: torch.Tensor  # [3, 3]
    c_src: torch.Tensor  # [3]
    c_tgt: torch.Tensor  # [3]

    @classmethod
    def identity(cls) -> "Alignment":
        return cls(torch.eye(3), torch.zeros(3), torch.zeros(3))

    @property
    def is_identity(self) -> bool:
        return bool(torch.equal(self.R, torch.eye(3)) and torch.equal(self.c_src, self.c_tgt))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Source frame -> target frame, ``[..., 3]``."""
        return (x - self.c_src) @ self.R.T + self.c_tgt

    def rotation_back(self, t: float) -> torch.Tensor:
        """``[3, 3]`` the rotation from the target frame back to the world at t (R^T at t = 0, I at 1)."""
        from scipy.spatial.transform import Rotation

        rv = Rotation.from_matrix(self.R.T.double().numpy()).as_rotvec()
        return torch.as_tensor(Rotation.from_rotvec((1.0 - t) * rv).as_matrix(), dtype=self.R.dtype)

    def to_world(self, x: torch.Tensor, t: float) -> torch.Tensor:
        """Points ``[..., 3]`` of the morph in the target frame at time t -> the world."""
        if self.is_identity:
            return x
        centre = (1.0 - t) * self.c_src + t * self.c_tgt
        return (x - self.c_tgt) @ self.rotation_back(t).T + centre


@dataclass(eq=False)
class Trajectory:
    """The trained morph of the source scaffold: ``vertices(t)`` for any t in [0, 1]."""

    nets: MorphNets
    v_src: torch.Tensor  # [n, 3] the source vertices (world)
    v_tgt: torch.Tensor  # [m, 3]
    pi: torch.Tensor  # [n, m] rows sum to 1
    pi_reverse: torch.Tensor  # [m, n] rows sum to 1 (column softmax of the same similarities)
    adj: torch.Tensor
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    align: Alignment = field(default_factory=Alignment.identity)  # source -> target frame (identity: none)
    stats: dict[str, Any] = field(default_factory=dict)  # rotation search, Pi's sharpness
    potentials: dict[str, Any] | None = None  # the Sinkhorn potentials f, g and eps of a sharp Pi (to rebuild it)
    # |grad (weight x term)| / |grad loss| of each loss term at the steps of grad_checkpoints
    grad_ratios: list[dict[str, float]] = field(default_factory=list)

    def grad_ratio_means(self) -> dict[str, float]:
        """Each term's gradient-norm ratio averaged over the measured steps (``{}`` when none was)."""
        keys = sorted({k for r in self.grad_ratios for k in r if k != "it"})
        return {k: float(np.mean([r[k] for r in self.grad_ratios if k in r])) for k in keys}

    @property
    def v_flow(self) -> torch.Tensor:
        """The source vertices in the frame the flow runs in (the target's, after the alignment)."""
        return self.align.forward(self.v_src)

    @property
    def displacement(self) -> torch.Tensor:
        return self.pi @ self.v_tgt - self.v_flow

    @torch.no_grad()
    def vertices(self, t: float) -> torch.Tensor:
        """``V_S(t)`` ``[n, 3]`` (Eq. 3, turned from A's pose to B's by the alignment, if any);
        exactly ``V_S`` at t = 0."""
        t = float(t)
        if not 0.0 <= t <= 1.0:
            raise TexmorphError(f"t must lie in [0, 1], got {t}")
        if t == 0.0:
            return self.v_src.clone()
        return self.align.to_world(self.nets.flow(self.v_flow, self.displacement, t, self.adj), t)


def _features(nets: MorphNets, a: Side, b: Side) -> tuple[torch.Tensor, torch.Tensor]:
    return nets.features(a.v, a.nrm, a.adj, a.desc), nets.features(b.v, b.nrm, b.adj, b.desc)


def pis(nets: MorphNets, a: Side, b: Side, sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Pi ``[n, m]`` and its reverse ``[m, n]`` (a transposed view) from the features of both sides."""
    fa, fb = _features(nets, a, b)
    return soft_correspondences(fa, fb, sigma)


def _neuromorph_times(it: int, iterations: int) -> list[float]:
    """NeuroMorph's schedule (SettingsFaust): T = 0, then 1, 3, 7 at 1/2, 3/4, 7/8 of the steps;
    the states at k / (T + 1), k = 1..T + 1, after the rest state."""
    f = it / max(1, iterations)
    n_t = 0 if f < 0.5 else 1 if f < 0.75 else 3 if f < 0.875 else 7
    return [0.0] + [k / (n_t + 1) for k in range(1, n_t + 2)]


def _spectral_inputs(a: Scaffold, b: Scaffold) -> tuple[torch.Tensor, torch.Tensor]:
    """HKS / WKS of both scaffolds, standardised by the statistics of the two together (the same
    affine map for both, so that equal descriptors stay equal)."""
    from .spectral import spectral_descriptors

    if a.faces is None or b.faces is None:
        raise TexmorphError("semmorph3d: descriptors='spectral' needs mesh scaffolds (anchor='mesh')")
    da = spectral_descriptors(a.vertices, a.faces, N_EIGEN, N_HKS, N_WKS)
    db = spectral_descriptors(b.vertices, b.faces, N_EIGEN, N_HKS, N_WKS)
    both = np.concatenate([da, db])
    mu, sd = both.mean(0), both.std(0) + 1e-9
    return (torch.as_tensor((da - mu) / sd, dtype=torch.float32), torch.as_tensor((db - mu) / sd, dtype=torch.float32))


def _times(k: int, gen: torch.Generator) -> list[float]:
    """0, ``k`` stratified uniform times in (0, 1), 1."""
    if k <= 0:
        return [0.0, 1.0]
    u = torch.rand(k, generator=gen).tolist()
    return [0.0] + [(i + 0.05 + 0.9 * ui) / k for i, ui in enumerate(u)] + [1.0]


def _aligned_sides(
    src: Scaffold, tgt: Scaffold, config: Any, init: dict[str, Any] | None
) -> tuple[Side, Side, Alignment, dict[str, Any]]:
    """Both scaffolds as tensors with their descriptors, the source turned into the target's frame by
    the alignment (the one ``init`` was trained in, or a new rotation search), and the search's stats."""
    a, b = Side.of(src), Side.of(tgt)
    stats: dict[str, Any] = {}
    if config.descriptors == "spectral":
        a.desc, b.desc = _spectral_inputs(src, tgt)
    align = Alignment.identity()
    if init is not None and init.get("align") is not None and config.align == "rotation":
        d = init["align"]  # the alignment the networks were trained in (a search again could differ)
        align = Alignment(d["R"], d["c_src"], d["c_tgt"])
        stats.update(init.get("stats") or {})
    elif config.align == "rotation":
        from .correspondence import rotation_search

        fit = rotation_search(
            src.vertices,
            tgt.vertices,
            None if a.desc is None else a.desc.double().numpy(),
            None if b.desc is None else b.desc.double().numpy(),
            seed=config.seed,
        )
        align = Alignment(
            torch.as_tensor(fit.R, dtype=torch.float32),
            torch.as_tensor(fit.centre_src, dtype=torch.float32),
            torch.as_tensor(fit.centre_tgt, dtype=torch.float32),
        )
        stats["rotation"] = {
            "angle_deg": round(fit.angle_deg, 2),
            "score": round(fit.score, 5),
            "identity_score": round(fit.identity_score, 5),
        }
    if config.align == "rotation" and not align.is_identity:
        a.v = align.forward(a.v)
        a.nrm = a.nrm @ align.R.T
    return a, b, align, stats


@dataclass(eq=False)
class _Step:
    """What one training step needs besides the networks: the sides, the colours of L_smooth, the generator."""

    a: Side
    b: Side
    config: Any
    gen: torch.Generator
    iterations: int
    colours: tuple[torch.Tensor, torch.Tensor] | None  # [n, 3], [m, 3] vertex colours (smooth_in_training)
    smooth_edges: torch.Tensor | None  # [E, 2] the source's edges and their geodesic lengths [E] (L_smooth)
    smooth_geo: torch.Tensor | None

    def loss(self, nets: MorphNets, it: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The loss of step ``it`` and its unweighted terms (module docstring: the two recipes). Pi enters
        through its products only (:func:`~.networks.row_softmax_products`), without the logit floor:
        denormals are flushed in training (:func:`train_pair`)."""
        a, b, config, gen = self.a, self.b, self.config, self.gen
        n = a.v.shape[0]
        neuro = config.recipe == "neuromorph"
        if neuro:
            times = _neuromorph_times(it, self.iterations)
            warm = it < self.iterations // 2
            geo_on = config.lambda_geo > 0 and warm
        else:
            warm = it < int(round(config.warmup * self.iterations))
            times = _times(0 if warm else config.time_samples, gen)
            geo_on = config.lambda_geo > 0 and (config.geo_schedule == "always" or warm)
        rows = torch.randperm(n, generator=gen)[: min(config.geo_rows, n)] if geo_on else None
        smooth = self.colours is not None and config.lambda_smooth > 0
        fa, fb = _features(nets, a, b)
        z = (config.sigma * fa) @ fb.T  # Eq. 2's logits; Pi is their row softmax, Pi' their column softmax
        carried = torch.cat([b.v, self.colours[1]], 1) if smooth else b.v  # type: ignore[index]
        through_pi, pi_rows = row_softmax_products(z, carried, rows)
        target = through_pi[:, :3]  # Pi V_T
        states = [a.v, *nets.flow.states(a.v, target - a.v, times[1:], a.adj).unbind(0)]
        reverse = column_softmax_product(z, states[-1]) if neuro or config.align_reverse > 0 else None  # Pi' X(1)
        terms: dict[str, torch.Tensor] = {}
        if neuro:
            scale = 201.0 / n
            terms["align"] = scale * ((target - states[-1]) ** 2).sum()
            terms["align_reverse"] = scale * ((b.v - reverse) ** 2).sum()  # type: ignore[operator]
            if config.lambda_arap > 0:
                terms["arap"] = sum(
                    arap_energy_edges(x, y, a.face_edges) + arap_energy_edges(y, x, a.face_edges)
                    for x, y in zip(states[:-1], states[1:])
                )
            geo = (a.geo_raw, b.geo_raw)
        else:
            terms["align"] = alignment_to(states[-1], target)
            if reverse is not None:
                terms["align_reverse"] = ((b.v - reverse) ** 2).sum(-1).mean()
            if config.lambda_arap > 0:
                terms["arap"] = arap_path(states, times, a.arap_edges)
            geo = (a.geo, b.geo)
        if rows is not None:
            terms["geo"] = geodesic_distortion(
                pi_rows, geo[0][rows][:, rows], geo[1], None, b.geo_symmetric, config.geo_topk
            )
        if smooth:
            c_a = self.colours[0]  # type: ignore[index]
            ts = times[1:-1] or [float(torch.rand(1, generator=gen))]
            tt = torch.as_tensor(ts, dtype=torch.float32)[:, None, None]
            cols = (1 - tt) * c_a + tt * through_pi[:, 3:]  # [T, n, 3]: the target colours carried through Pi
            terms["smooth"] = texture_smoothness(cols, self.smooth_edges, self.smooth_geo)
        weights = _term_weights(config)
        loss = sum(weights[k] * v for k, v in terms.items())
        return loss, terms  # type: ignore[return-value]


def _optimise(
    nets: MorphNets, step: _Step, progress: Callable[[int, int, str], None] | None, t0: float
) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    """Adam on both networks for ``step.iterations`` steps: the history of losses and terms, and the
    gradient-norm ratios of the terms at the steps of :func:`grad_checkpoints`."""
    config, iterations = step.config, step.iterations
    opt = torch.optim.Adam(nets.parameters(), lr=config.lr)
    params = [p for p in nets.parameters() if p.requires_grad]
    checkpoints = grad_checkpoints(iterations)
    weights = _term_weights(config)
    history: list[dict[str, float]] = []
    grad_ratios: list[dict[str, float]] = []
    for it in range(iterations):
        loss, terms = step.loss(nets, it)
        opt.zero_grad(set_to_none=True)
        if it in checkpoints:
            grad_ratios.append(_grad_ratios(it, loss, terms, weights, params))
        else:
            loss.backward()
        opt.step()
        rec = {
            "it": it,
            "loss": float(loss.detach()),
            **{k: float(v.detach()) for k, v in terms.items()},
            "seconds": time.perf_counter() - t0,
        }
        history.append(rec)
        if progress is not None and (it % 10 == 0 or it == iterations - 1):
            progress(it + 1, iterations, f"train {it + 1}/{iterations} loss {rec['loss']:.4g}")
    return history, grad_ratios


@torch.no_grad()
def _final_correspondence(
    nets: MorphNets, a: Side, b: Side, config: Any, init: dict[str, Any] | None, iterations: int, stats: dict
) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any] | None]:
    """Pi and its reverse from the trained features: the softmax of Eq. 2, or the sharp Sinkhorn plan
    (rebuilt from ``init``'s potentials when no step was taken), with its potentials."""
    pi, pi_rev = pis(nets, a, b, config.sigma)
    if config.lambda_geo > 0 and 0 < config.geo_topk < pi.shape[1]:  # the share of Pi the geodesic term sees
        kept = pi.topk(config.geo_topk, 1).values.sum(1)
        stats["geo_topk_mass"] = {"mean": round(float(kept.mean()), 6), "min": round(float(kept.min()), 6)}
    potentials = None
    if config.correspondence == "sinkhorn":
        from .correspondence import pi_from_potentials, sharp_correspondence

        t1 = time.perf_counter()
        fa, fb = _features(nets, a, b)
        if init is not None and init.get("potentials") is not None and iterations == 0:
            potentials = init["potentials"]
            pi = pi_from_potentials(fa, fb, potentials)
        else:
            pi, potentials = sharp_correspondence(
                fa, fb, eps_end=config.sinkhorn_eps, column_kl=config.sinkhorn_column_kl
            )
            stats["sinkhorn_seconds"] = round(time.perf_counter() - t1, 3)
        pi_rev = pi.T / pi.T.sum(1, keepdim=True).clamp_min(1e-30)
    return pi, pi_rev, potentials


# denormals flushed (softmax(100 cos) underflows to them: 8x slower without) in every thread torch uses, the
# caller's included, and back as it was after (gaussians.fpstate); torch's deterministic operators (at two threads
# the backward of an index adds with atomics in arrival order: gaussians.threads)
@pinned_float_state(flush_denormal=True)
@deterministic_torch_ops()
def train_pair(
    src: Scaffold,
    tgt: Scaffold,
    config: Any,
    progress: Callable[[int, int, str], None] | None = None,
    init: dict[str, Any] | None = None,
    colours: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> Trajectory:
    """Optimise the networks for ``src -> tgt`` (module docstring). ``init``: networks from
    :func:`load_networks` to start from (then ``config.finetune_iterations`` steps).
    ``colours``: the vertex colours ``([n, 3], [m, 3])`` of both scaffolds, needed with
    ``config.smooth_in_training``."""
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    t0 = time.perf_counter()
    a, b, align, stats = _aligned_sides(src, tgt, config, init)
    stats["prepare_seconds"] = round(time.perf_counter() - t0, 3)
    if config.smooth_in_training and colours is None:
        raise TexmorphError("semmorph3d: smooth_in_training needs the vertex colours of both scaffolds")
    nets = MorphNets(config.hidden, config.layers, 0 if a.desc is None else a.desc.shape[1])
    iterations = config.iterations
    if init is not None:
        nets.load_state_dict(init["state"])
        iterations = config.finetune_iterations
    if config.geo_schedule not in ("always", "warmup"):
        raise TexmorphError(f"semmorph3d: geo_schedule must be 'always' or 'warmup', got {config.geo_schedule!r}")
    smooth = config.smooth_in_training and colours is not None
    step = _Step(
        a,
        b,
        config,
        gen,
        iterations,
        tuple(c.float() for c in colours) if smooth else None,  # type: ignore[arg-type, union-attr]
        torch.as_tensor(src.edges, dtype=torch.int64) if smooth else None,
        torch.as_tensor(src.edge_geodesic(), dtype=torch.float32) if smooth else None,
    )
    history, grad_ratios = _optimise(nets, step, progress, t0)
    pi, pi_rev, potentials = _final_correspondence(nets, a, b, config, init, iterations, stats)
    if config.correspondence == "sinkhorn" and config.flow_refine_iterations > 0:
        history += _refine_flow(nets, a, b, pi, pi_rev, config, gen, progress, t0)
    nets.eval()
    return Trajectory(
        nets,
        torch.as_tensor(src.vertices, dtype=torch.float32),
        b.v,
        pi,
        pi_rev,
        a.adj,
        history,
        time.perf_counter() - t0,
        align,
        stats,
        potentials,
        grad_ratios,
    )


#: Training steps at which the gradient norm of each loss term is measured (:func:`grad_checkpoints`).
GRAD_CHECKPOINTS = 10


def grad_checkpoints(iterations: int) -> set[int]:
    """The steps whose per-term gradient norms are measured: ``GRAD_CHECKPOINTS`` evenly spaced ones,
    the first and the last included (each costs one extra backward pass per term)."""
    if iterations <= 0:
        return set()
    return {int(round(k * (iterations - 1) / GRAD_CHECKPOINTS)) for k in range(GRAD_CHECKPOINTS + 1)}


def _term_weights(config: Any) -> dict[str, float]:
    """The weight of each loss term in the training loss, as :func:`train_pair` sums them."""
    reverse = 1.0 if config.recipe == "neuromorph" else config.align_reverse
    return {
        "align": config.lambda_align,
        "align_reverse": config.lambda_align * reverse,
        "arap": config.lambda_arap,
        "geo": config.lambda_geo,
        "smooth": config.lambda_smooth,
    }


def _grad_ratios(
    it: int,
    loss: torch.Tensor,
    terms: dict[str, torch.Tensor],
    weights: dict[str, float],
    params: list[torch.Tensor],
) -> dict[str, float]:
    """``|grad (weight x term)| / |grad loss|`` over all the networks' parameters for each term of one
    step, and ``loss.backward()`` (what the step applies: the same gradient as without the measurement)."""

    def norm(grads: Any) -> float:
        return float(torch.sqrt(sum((g.double() ** 2).sum() for g in grads if g is not None)))

    per_term = {
        k: norm(torch.autograd.grad(weights[k] * v, params, retain_graph=True, allow_unused=True))
        for k, v in terms.items()
        if v.requires_grad
    }
    loss.backward()
    total = norm(p.grad for p in params)
    return {"it": it, **{k: v / max(total, 1e-30) for k, v in per_term.items()}}


def _refine_flow(
    nets: MorphNets,
    a: Side,
    b: Side,
    pi: torch.Tensor,
    pi_rev: torch.Tensor,
    config: Any,
    gen: torch.Generator,
    progress: Callable[[int, int, str], None] | None,
    t0: float,
) -> list[dict[str, float]]:
    """Train the flow alone for ``flow_refine_iterations`` steps against a fixed (sharp) Pi:
    alignment forward and reverse, and the ARAP path over stratified times."""
    opt = torch.optim.Adam(nets.flow.parameters(), lr=config.lr)
    disp = (pi @ b.v - a.v).detach()
    target = (pi @ b.v).detach()
    out = []
    n_it = config.flow_refine_iterations
    for it in range(n_it):
        times = _times(config.time_samples, gen)
        states = [a.v, *nets.flow.states(a.v, disp, times[1:], a.adj).unbind(0)]
        terms = {
            "align": alignment_to(states[-1], target),
            "align_reverse": ((b.v - pi_rev @ states[-1]) ** 2).sum(-1).mean(),
        }
        loss = config.lambda_align * (terms["align"] + config.align_reverse * terms["align_reverse"])
        if config.lambda_arap > 0:
            terms["arap"] = arap_path(states, times, a.arap_edges)
            loss = loss + config.lambda_arap * terms["arap"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        out.append(
            {
                "it": config.iterations + it,
                "loss": float(loss.detach()),
                **{k: float(v.detach()) for k, v in terms.items()},
                "seconds": time.perf_counter() - t0,
            }
        )
        if progress is not None and (it % 10 == 0 or it == n_it - 1):
            progress(it + 1, n_it, f"flow against the sharp Pi {it + 1}/{n_it} loss {out[-1]['loss']:.4g}")
    return out


def save_networks(path: Path, traj: Trajectory, config: Any, key: str) -> None:
    import dataclasses

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "format": NETWORKS_FORMAT,
            "key": key,
            "config": dataclasses.asdict(config),
            "state": traj.nets.state_dict(),
            "history": traj.history,
            "seconds": traj.seconds,
            "align": {"R": traj.align.R, "c_src": traj.align.c_src, "c_tgt": traj.align.c_tgt},
            "potentials": traj.potentials,
            "stats": traj.stats,
            "grad_ratios": traj.grad_ratios,
        },
        tmp,
    )
    tmp.replace(path)


def load_networks(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise TexmorphError(
            f"init_from: {p} does not exist (expected the networks.pt of an earlier semmorph3d run, "
            "in its work/<pair>/ folder)"
        )
    d = torch.load(p, weights_only=False)
    if not isinstance(d, dict) or d.get("format") != NETWORKS_FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise TexmorphError(
            f"init_from: {p} is not a semmorph3d networks file (format {got!r}, expected {NETWORKS_FORMAT})"
        )
    return d
