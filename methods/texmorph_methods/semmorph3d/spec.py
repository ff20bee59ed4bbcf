"""Specs of SemMorph3D, its ablations and the NeuroMorph recipe (cheap: imports only texmorph).

One implementation (``texmorph_methods.semmorph3d.method:SemMorph3D``), one config class;
each variant is its own method id whose config differs only in its defaults, so that
tables show it as a row and ``--set`` can still change any field. The exception is
``semmorph3d-no-mesh``, the paper's point-based morph, which has no mesh, graph or networks:
its own implementation (``.points:PointMorph``) and config (:class:`PointMorphConfig`).
docs/semmorph3d.md describes every field and where it departs from the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

from texmorph import MethodSpec, TexmorphError

from ..morphflow.spec import check_transport_fields

__all__ = [
    "SemMorphConfig",
    "SEMMORPH3D",
    "SEMMORPH3D_BI",
    "SEMMORPH3D_PLUS",
    "PointMorphConfig",
    "NO_MESH",
    "KNN",
    "NEAREST_VERTEX",
    "HYBRID_GRAPH",
    "NO_SMOOTH",
    "NO_GEO",
    "NO_ARAP",
    "NEUROMORPH",
    "NEUROMORPH_MESH",
    "SPECS",
]

#: Fields with a fixed set of values.
CHOICES = {
    "mesh_extractor": ("density", "tsdf", "poisson", "density-parts"),
    "anchor": ("mesh", "points", "vertex"),
    "binding": ("projection", "closest"),
    "graph": ("hybrid", "mesh"),
    "colour_target": ("pi", "nearest"),
    "handover": ("fade", "dissolve"),
    "geo_schedule": ("always", "warmup"),
    "render": ("gaussians", "mesh"),
    "recipe": ("semmorph3d", "neuromorph"),
    "descriptors": ("none", "spectral"),
    "align": ("none", "rotation"),
    "correspondence": ("softmax", "sinkhorn"),
    "appearance": ("paper", "detail"),
    "partners": ("all", "opaque"),
    "residual": ("linear", "late"),
}
PAPER = "Li et al., SemMorph3D: Unsupervised Semantic-Aware 3D Morphing via Mesh-Guided Gaussians"
IMPL = "texmorph_methods.semmorph3d.method:SemMorph3D"


@dataclass(frozen=True)
class SemMorphConfig:
    # --- inputs: fits and base meshes ---
    fit_preset: str = "default"  # Gaussian fit of A and B (texmorph_gaussians.fitting.PRESETS), shared by every pair
    # density | tsdf | poisson (texmorph_gaussians.geometry.extract: one closed component); density-parts: the
    # density extractor keeping every piece of the object, not only the largest (.parts)
    mesh_extractor: str = "density"
    mesh_resolution: int = 128  # voxels along the longest side of the extraction grid
    mesh_vertices: int = 2000  # vertices after decimation (the size of Pi and of the geodesic matrices)
    # mesh: Gaussians bound to faces (Eq. 1); vertex: each Gaussian follows its nearest mesh vertex, offset kept
    # (semmorph3d-nearest-vertex); points: the flow on samples of the Gaussian centres over a k-NN graph (-knn)
    anchor: str = "mesh"
    # mesh anchor: projection: the mean's projection onto its nearest face's plane plus the normal offset (Eq. 1);
    # closest: its closest point on the face plus the rest in the face's frame (no extrapolated coordinates; .binding)
    binding: str = "projection"
    refine_steps: int = 0  # steps of the mesh-bound model on the input views after binding (0: bind the fit as it is)
    refine_offset_weight: float = 0.01  # penalty on (d / mean edge length)^2 during the refinement
    refine_lr_offset: float = 2e-4  # Adam step of the normal offsets d (object units)
    # --- geodesics (the hybrid graph) ---
    graph: str = "hybrid"  # hybrid: mesh edges + k-NN shortcuts (paper); mesh: mesh edges only (NeuroMorph)
    knn: int = 8  # neighbours per vertex in the k-NN graph
    reject_shortcuts: bool = True  # drop k-NN edges whose mesh path is over 2x their length (gaps between parts)
    # --- networks ---
    hidden: int = 128  # width of both GCNs
    layers: int = 5  # graph convolutions per GCN (the paper's 5)
    sigma: float = 100.0  # softmax temperature of Pi (Eq. 2; NeuroMorph's 100)
    # --- optimisation ---
    iterations: int = 500  # Adam steps (the paper: 500-1000)
    lr: float = 3e-3  # Adam learning rate, both networks
    time_samples: int = 3  # intermediate times per step after the warm-up (ARAP path, Eq. 6)
    warmup: float = 0.5  # fraction of the steps with no intermediate time (NeuroMorph's schedule)
    geo_rows: int = 500  # rows of Pi per step in the geodesic term (unbiased subset of Eq. 5)
    geo_topk: int = 64  # entries of each of those rows in the geodesic term's products, its largest (0: all; losses.py)
    lambda_geo: float = 1.0  # weight of L_geo (geodesic distances normalised by their mean)
    lambda_arap: float = 1.0  # weight of L_arap
    lambda_align: float = 2000.0  # weight of L_align (mean squared distance, object units)
    align_reverse: float = 1.0  # relative weight of NeuroMorph's reverse alignment |V_T - Pi' V(1)|^2 (not in Eq. 8)
    geo_schedule: str = "always"  # always | warmup (NeuroMorph switches the geodesic term off after the warm-up)
    recipe: str = "semmorph3d"  # semmorph3d | neuromorph (NeuroMorph's loss sums, time schedule and ARAP; train.py)
    # L_smooth on (1 - t) C_A + t Pi C_B inside training: its gradient reaches Pi (Eq. 9)
    smooth_in_training: bool = False
    # none | spectral: HKS + WKS of the mesh Laplacian as extra GCN inputs (rotation invariant)
    descriptors: str = "none"
    align: str = "none"  # none | rotation: global rotation search before Pi; the morph turns from A's pose to B's
    correspondence: str = "softmax"  # softmax: Eq. 2; sinkhorn: annealed log-domain Sinkhorn on the trained cosines
    sinkhorn_eps: float = 0.005  # final entropic temperature of the Sinkhorn correspondence (cosine units)
    sinkhorn_column_kl: float = 0.0  # 0: every target vertex receives its share exactly; > 0: held by a KL weight
    flow_refine_iterations: int = 0  # flow-only Adam steps against the Sinkhorn Pi (features frozen)
    seed: int = 0  # seeds the networks, the row subsets and the time samples
    # --- appearance ---
    lambda_smooth: float = 1.0  # weight of L_smooth on the time-dependent vertex colours (Eq. 7); 0: linear colours
    colour_fidelity: float = 1.0  # weight pulling the time-dependent colours to the linear interpolation
    colour_iterations: int = 200  # Adam steps on the time-dependent SH (after the geometry, for the final Pi)
    colour_target: str = "pi"  # pi: target colours carried through Pi (paper); nearest: nearest target Gaussian at t=1
    face_rotations: bool = False  # rotate the Gaussians with their faces (our extension)
    partners: str = "all"  # B partners of A's Gaussians (opacity, scales, nearest colours): all | opaque (opacity
    # above 0.5 and within 2 mean edge lengths of B's mesh)
    appearance: str = "paper"  # paper: colour paths of Sec. 3.2; detail: low frequencies through Pi, detail from the
    # partners on the other object, both objects' Gaussians drawn (needs bidirectional)
    detail_lowpass: int = 40  # appearance='detail': rounds of mesh smoothing of the vertex colours that leave the
    # part colours (carried through Pi); the rest is the detail (carried by the partners)
    floater_offset: float = 0.0  # > 0: Gaussians farther than this many mean edge lengths off their face, or with
    # opacity < 0.05, fade out over t in [0, 0.1] (B's: fade in over [0.9, 1]) instead of swinging with it
    stretch_fade: float = 0.0  # > 0 (bidirectional, mesh anchor): A's Gaussians fade out where their face's area has
    # grown over this many times its rest area (fully at twice that): spread apart there, they show as haze; B's cover
    # --- bidirectional morph (semmorph3d-bi) ---
    bidirectional: bool = False  # also carry B's own Gaussians backwards and hand over from A's to B's
    handover: str = "fade"  # fade: all of A's Gaussians fade out as B's fade in; dissolve: each at its own random time
    handover_start: float = 0.3  # the handover happens for t in [start, end]
    handover_end: float = 0.7
    residual: str = "linear"  # B's way from A's morphed surface to its own: linear (t x residual) | late (a smoothstep
    # over [handover_end, 1]: B's Gaussians lie on A's surface while both are drawn)
    # --- output ---
    # gaussians: the morphed Gaussians; mesh: the morphed scaffold mesh with vertex colours (pyrender, flat)
    render: str = "gaussians"
    # --- reuse (intra-category) ---
    init_from: str = ""  # networks.pt of an earlier run: start from its networks
    finetune_iterations: int = 0  # Adam steps after init_from (0: use the networks as they are)

    def __post_init__(self) -> None:
        for k, choices in CHOICES.items():
            if getattr(self, k) not in choices:
                raise TexmorphError(f"semmorph3d: {k} must be one of {', '.join(choices)}, got {getattr(self, k)!r}")
        if self.render == "mesh" and self.anchor == "points":
            raise TexmorphError(
                f"semmorph3d: render='mesh' shows the morphed mesh, which needs anchor='mesh' or 'vertex', got "
                f"anchor={self.anchor!r}"
            )
        if not 0.0 <= self.handover_start < self.handover_end <= 1.0:
            raise TexmorphError(
                f"semmorph3d: need 0 <= handover_start < handover_end <= 1, got "
                f"{self.handover_start}, {self.handover_end}"
            )
        for k in (
            "iterations",
            "time_samples",
            "geo_rows",
            "geo_topk",
            "colour_iterations",
            "finetune_iterations",
            "knn",
            "refine_steps",
            "flow_refine_iterations",
            "detail_lowpass",
        ):
            if getattr(self, k) < 0:
                raise TexmorphError(f"semmorph3d: {k} must be >= 0, got {getattr(self, k)}")
        if self.mesh_vertices < 50 or self.mesh_resolution < 16 or self.layers < 1 or self.hidden < 1:
            raise TexmorphError(
                f"semmorph3d: need mesh_vertices >= 50, mesh_resolution >= 16, layers >= 1 and "
                f"hidden >= 1, got {self.mesh_vertices}, {self.mesh_resolution}, {self.layers}, "
                f"{self.hidden}"
            )
        if self.appearance == "detail" and not self.bidirectional:
            raise TexmorphError(
                "semmorph3d: appearance='detail' draws B's own Gaussians too: it needs bidirectional=true"
            )
        if (self.refine_steps or self.descriptors != "none" or self.align != "none") and self.anchor == "points":
            raise TexmorphError(
                f"semmorph3d: refine_steps, descriptors and align need a mesh (anchor='mesh' or 'vertex'), got "
                f"anchor={self.anchor!r}"
            )
        if self.refine_steps and self.anchor != "mesh":
            raise TexmorphError(
                f"semmorph3d: refine_steps refines Gaussians bound to faces, which needs anchor='mesh', got "
                f"anchor={self.anchor!r}"
            )
        if (
            self.sinkhorn_eps <= 0
            or self.sinkhorn_column_kl < 0
            or self.refine_offset_weight < 0
            or self.refine_lr_offset <= 0
            or self.floater_offset < 0
            or self.stretch_fade < 0
        ):
            raise TexmorphError(
                f"semmorph3d: need sinkhorn_eps > 0, sinkhorn_column_kl >= 0, refine_offset_weight >= 0, "
                f"refine_lr_offset > 0 and floater_offset, stretch_fade >= 0, got {self.sinkhorn_eps}, "
                f"{self.sinkhorn_column_kl}, {self.refine_offset_weight}, {self.refine_lr_offset}, "
                f"{self.floater_offset}, {self.stretch_fade}"
            )
        if self.stretch_fade and (not self.bidirectional or self.anchor != "mesh"):
            raise TexmorphError(
                f"semmorph3d: stretch_fade hands A's stretched regions over to B's Gaussians, which needs "
                f"bidirectional=true and anchor='mesh', got bidirectional={self.bidirectional}, anchor={self.anchor!r}"
            )
        if not 0.0 <= self.warmup <= 1.0 or self.sigma <= 0 or self.lr <= 0:
            raise TexmorphError(
                f"semmorph3d: need warmup in [0, 1], sigma > 0 and lr > 0, got {self.warmup}, {self.sigma}, {self.lr}"
            )


@dataclass(frozen=True)
class _BiConfig(SemMorphConfig):
    bidirectional: bool = True


@dataclass(frozen=True)
class _PlusConfig(SemMorphConfig):
    iterations: int = 300
    lambda_arap: float = 10.0  # 10x the faithful row: lower ghosting and EI in all six mini (pair, seed) cells
    refine_steps: int = 300
    refine_offset_weight: float = 0.001  # 0.01 cost the dog 1.8 dB on its input views; 0.001: all within 0.5 dB
    binding: str = "closest"
    face_rotations: bool = True
    descriptors: str = "spectral"
    align: str = "rotation"
    correspondence: str = "sinkhorn"
    sinkhorn_column_kl: float = 0.1  # a balanced Pi sends a part's surplus elsewhere (a giraffe's neck): ghosting
    flow_refine_iterations: int = 150
    bidirectional: bool = True
    appearance: str = "detail"
    partners: str = "opaque"
    floater_offset: float = 3.0
    stretch_fade: float = 1.5


@dataclass(frozen=True)
class _KnnConfig(SemMorphConfig):
    anchor: str = "points"


@dataclass(frozen=True)
class _NearestVertexConfig(SemMorphConfig):
    anchor: str = "vertex"


@dataclass(frozen=True)
class _HybridGraphConfig(SemMorphConfig):
    mesh_extractor: str = "density-parts"
    reject_shortcuts: bool = False


@dataclass(frozen=True)
class PointMorphConfig:
    """``semmorph3d-no-mesh``: the transport of ``morphflow`` (its fields, its defaults) and no mesh (.points)."""

    fit_preset: str = "default"  # Gaussian fits of A and B (texmorph_gaussians.fitting.PRESETS), shared with semmorph3d
    support: int = 4096  # Gaussians per side the transport is solved between (a seeded, mass-weighted pick)
    blur: float = 0.02  # geomloss's blur: the entropic scale in object units (epsilon = blur^2)
    scaling: float = 0.9  # geomloss's epsilon-scaling ratio (closer to 1: more Sinkhorn iterations, more exact)
    colour_weight: float = 0.25  # weight of colour (RGB in [0, 1]) against position in the transport cost
    min_opacity: float = 0.05  # Gaussians fainter than this carry no mass (they still follow the flow)
    neighbours: int = 4  # support points whose flow each other Gaussian follows (inverse-distance weights)
    seed: int = 0  # seeds the support pick

    def __post_init__(self) -> None:
        check_transport_fields(self, "semmorph3d-no-mesh")


@dataclass(frozen=True)
class _NoSmoothConfig(SemMorphConfig):
    lambda_smooth: float = 0.0


@dataclass(frozen=True)
class _NoGeoConfig(SemMorphConfig):
    lambda_geo: float = 0.0


@dataclass(frozen=True)
class _NoArapConfig(SemMorphConfig):
    lambda_arap: float = 0.0


@dataclass(frozen=True)
class _NeuroMorphConfig(SemMorphConfig):
    """NeuroMorph's training as its public code sets it (interpolation_net.py, main_train.py):
    lr 1e-4, 600 steps, lambda_geo 50 (unnormalised geodesics), alignment weight 1 on its
    (201 / n)-scaled sums, the 0 / 1 / 3 / 7 time schedule and its symmetric ARAP (train.py)."""

    graph: str = "mesh"
    lambda_smooth: float = 0.0
    geo_schedule: str = "warmup"
    recipe: str = "neuromorph"
    lr: float = 1e-4
    iterations: int = 600
    lambda_geo: float = 50.0
    lambda_align: float = 1.0


@dataclass(frozen=True)
class _NeuroMorphMeshConfig(_NeuroMorphConfig):
    render: str = "mesh"


def _spec(
    id: str,
    name: str,
    description: str,
    config: type,
    paper: str = PAPER,
    ablation_of: str = "",
    implementation: str = IMPL,
) -> MethodSpec:
    return MethodSpec(
        id=id,
        name=name,
        version="1",
        description=description,
        track="multiview",
        implementation=implementation,
        inputs=("source_views", "target_views"),
        outputs=("rgba", "geometry", "correspondence", "gaussians"),
        config=config,
        paper=paper,
        license="Apache-2.0",
        ablation_of=ablation_of,
    )


SEMMORPH3D = _spec(
    "semmorph3d",
    "SemMorph3D",
    "Mesh-guided Gaussian morph: GCN correspondence and flow on extracted meshes, dual-domain losses",
    SemMorphConfig,
)
SEMMORPH3D_BI = _spec(
    "semmorph3d-bi",
    "SemMorph3D (bidirectional)",
    "SemMorph3D with B's own Gaussians carried backwards and a handover, so both endpoints are fits",
    _BiConfig,
)
SEMMORPH3D_PLUS = _spec(
    "semmorph3d-plus",
    "SemMorph3D+ (ours)",
    "Beyond the paper: intrinsic descriptors and a rotation search before Pi, a sharp Sinkhorn Pi, "
    "refined Gaussians bound to the closest points of their faces, detail carried from both objects, "
    "stretched regions handed over to B's Gaussians",
    _PlusConfig,
    paper="texmorph's extension of " + PAPER,
)
NO_MESH = _spec(
    "semmorph3d-no-mesh",
    "SemMorph3D w/o mesh guidance",
    "Ablation, the paper's point-based morph: a transport between the Gaussians (position + colour, as "
    "morphflow's), each Gaussian interpolated on its own; no mesh, graph, networks or ARAP",
    PointMorphConfig,
    ablation_of="semmorph3d",
    implementation="texmorph_methods.semmorph3d.points:PointMorph",
)
KNN = _spec(
    "semmorph3d-knn",
    "SemMorph3D on a k-NN graph",
    "Ablation: the flow on Gaussian centres over a k-NN graph, no mesh anchor",
    _KnnConfig,
    ablation_of="semmorph3d",
)
NEAREST_VERTEX = _spec(
    "semmorph3d-nearest-vertex",
    "SemMorph3D, nearest-vertex binding",
    "Ablation: each Gaussian follows its nearest mesh vertex instead of its face (no barycentric binding)",
    _NearestVertexConfig,
    ablation_of="semmorph3d",
)
HYBRID_GRAPH = _spec(
    "semmorph3d-hybrid-graph",
    "SemMorph3D, hybrid graph across pieces",
    "Every piece of the extracted mesh kept and the k-NN shortcuts between them too: the hybrid graph "
    "bridging the gaps, as the paper claims it",
    _HybridGraphConfig,
    ablation_of="semmorph3d",
)
NO_SMOOTH = _spec(
    "semmorph3d-no-smooth",
    "SemMorph3D w/o L_smooth",
    "Ablation: no texture-aware smoothness loss (colours interpolated linearly)",
    _NoSmoothConfig,
    ablation_of="semmorph3d",
)
NO_GEO = _spec(
    "semmorph3d-no-geo",
    "SemMorph3D w/o L_geo",
    "Ablation: no geodesic distortion loss",
    _NoGeoConfig,
    ablation_of="semmorph3d",
)
NO_ARAP = _spec(
    "semmorph3d-no-arap", "SemMorph3D w/o L_arap", "Ablation: no ARAP loss", _NoArapConfig, ablation_of="semmorph3d"
)
NEUROMORPH = _spec(
    "neuromorph",
    "NeuroMorph-like",
    "NeuroMorph's training recipe (its weights, lr, time schedule, symmetric ARAP) with our GCNs on the "
    "same meshes; no texture loss",
    _NeuroMorphConfig,
    paper="Eisenberger et al., NeuroMorph: Unsupervised Shape Interpolation and Correspondence in One Go, CVPR 2021",
)
NEUROMORPH_MESH = _spec(
    "neuromorph-mesh",
    "NeuroMorph-like (mesh)",
    "The NeuroMorph recipe shown as the paper shows it: the morphed mesh with vertex colours, "
    "rendered flat (pyrender), no Gaussians",
    _NeuroMorphMeshConfig,
    paper=NEUROMORPH.paper,
)

SPECS = (
    SEMMORPH3D,
    SEMMORPH3D_BI,
    SEMMORPH3D_PLUS,
    NO_MESH,
    KNN,
    NEAREST_VERTEX,
    HYBRID_GRAPH,
    NO_SMOOTH,
    NO_GEO,
    NO_ARAP,
    NEUROMORPH,
    NEUROMORPH_MESH,
)
