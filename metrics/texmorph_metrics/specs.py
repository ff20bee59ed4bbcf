"""The built-in metric records, registered through the ``texmorph.metrics`` entry points.

This module imports only ``texmorph``: listing metrics loads neither OpenCV, scikit-image,
colour-science nor torch. The implementations (``compute``) are imported when scoring.
Definitions: docs/metrics.md. Any change of a definition bumps that metric's ``version``.
"""

from __future__ import annotations

from texmorph.metric import MetricSpec

__all__ = [
    "STRUCTURE",
    "COLOUR",
    "EDGES",
    "FIDELITY",
    "GHOSTING",
    "VALIDITY",
    "CONSISTENCY",
    "COST",
    "GEOMETRY",
    "DEFORMATION",
    "DETAIL",
    "FLOATERS",
    "ALL",
]

_PKG = "texmorph_metrics"
#: Metrics of the frames alone (computable on phone pairs, which lack ground truth at most cameras).
_FRAMES_ONLY = ("frames",)
#: Endpoint fidelity: at least one of GA, GB (a phone capture's own held-out photo has one).
_ONE_ENDPOINT = ("frames", "endpoint")

STRUCTURE: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="mse_ssim",
        version="1",
        higher_is_better=False,
        description="Structural stability: mean squared deviation of SSIM(F[k], GA/GB) from the ideal "
        "linear trajectory",
        compute=f"{_PKG}.structure:mse_ssim",
        label="MSE-SSIM",
        latex=r"MSE-SSIM",
        paper=True,
        fmt=".3f",
        series=f"{_PKG}.structure:ssim_series",
    ),
    MetricSpec(
        id="mse_ssim_paper",
        version="1",
        higher_is_better=False,
        description="MSE-SSIM on the paper's scale: SSIM(F[k], GA) against 1 - t_k and SSIM(F[k], GB) against t_k",
        compute=f"{_PKG}.structure:mse_ssim",
        label="MSE-SSIM (paper)",
        latex=r"MSE-SSIM$_\mathrm{p}$",
        fmt=".3f",
    ),
    MetricSpec(
        id="ssim_ab",
        version="1",
        higher_is_better=None,
        reference=True,
        description="SSIM(GA, GB), how alike the two endpoints look: a figure of the pair (no direction) that "
        "sets the floor of mse_ssim_paper",
        compute=f"{_PKG}.structure:mse_ssim",
        label="s_AB",
        latex=r"$s_{AB}$",
        fmt=".3f",
    ),
    MetricSpec(
        id="mse_ssim_paper_fg",
        version="1",
        higher_is_better=False,
        description="mse_ssim_paper with the foreground SSIM: each SSIM map averaged over the union of the two "
        "images' foregrounds instead of the whole image",
        compute=f"{_PKG}.structure:mse_ssim_fg",
        label="MSE-SSIM (paper, fg)",
        latex=r"MSE-SSIM$_\mathrm{p,fg}$",
        fmt=".3f",
    ),
    MetricSpec(
        id="ssim_ab_fg",
        version="1",
        higher_is_better=None,
        reference=True,
        description="Foreground SSIM(GA, GB) (the map averaged over the union of the two foregrounds): a figure "
        "of the pair, the floor of mse_ssim_paper_fg",
        compute=f"{_PKG}.structure:mse_ssim_fg",
        label="s_AB fg",
        latex=r"$s_{AB}^\mathrm{fg}$",
        fmt=".3f",
    ),
)

_DELTA_E = f"{_PKG}.colour:delta_e"
COLOUR: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="delta_e",
        version="1",
        higher_is_better=False,
        description="Colour consistency: mean CIE76 DeltaE of flow-matched pixels in consecutive frames",
        compute=_DELTA_E,
        needs=_FRAMES_ONLY,
        label="ΔE",
        latex=r"$\Delta E$",
        paper=True,
        fmt=".2f",
        series=f"{_PKG}.colour:delta_e_series",
    ),
    MetricSpec(
        id="delta_e_max",
        version="1",
        higher_is_better=False,
        description="Worst step of delta_e: max over consecutive frame pairs of the mean CIE76 DeltaE",
        compute=_DELTA_E,
        needs=_FRAMES_ONLY,
        label="ΔE max",
        latex=r"$\Delta E_{\max}$",
        fmt=".2f",
    ),
    MetricSpec(
        id="delta_e_2000",
        version="1",
        higher_is_better=False,
        description="delta_e with the CIEDE2000 colour difference",
        compute=_DELTA_E,
        needs=_FRAMES_ONLY,
        label="ΔE₀₀",
        latex=r"$\Delta E_{00}$",
        fmt=".2f",
    ),
    MetricSpec(
        id="delta_e_unmatched",
        version="1",
        higher_is_better=False,
        description="Fraction of foreground pixels with no flow match in the next frame's foreground",
        compute=_DELTA_E,
        needs=_FRAMES_ONLY,
        label="ΔE unmatched",
        latex=r"$\Delta E$ unm.",
        fmt=".3f",
    ),
)

_EI = f"{_PKG}.edges:ei"
EDGES: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="ei",
        version="1",
        higher_is_better=False,
        description="Edge integrity: Canny edge components minus one, mean over frames",
        compute=_EI,
        needs=_FRAMES_ONLY,
        label="EI",
        latex=r"EI",
        paper=True,
        fmt=".1f",
    ),
    MetricSpec(
        id="ei_silhouette",
        version="1",
        higher_is_better=False,
        description="EI of the alpha mask: silhouette fragmentation alone",
        compute=_EI,
        needs=_FRAMES_ONLY,
        label="EI sil.",
        latex=r"EI$_\mathrm{sil}$",
        fmt=".1f",
    ),
)

_ENDPOINTS = f"{_PKG}.fidelity:endpoints"
FIDELITY: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="endpoint_psnr",
        version="1",
        higher_is_better=True,
        description="Endpoint fidelity: PSNR of F[0] vs GA and F[K-1] vs GB (mean; capped at 100 dB)",
        compute=_ENDPOINTS,
        needs=_ONE_ENDPOINT,
        label="PSNR₀₁",
        latex=r"PSNR$_{01}$",
        fmt=".1f",
        unit="dB",
    ),
    MetricSpec(
        id="endpoint_ssim",
        version="1",
        higher_is_better=True,
        description="Endpoint fidelity: SSIM of F[0] vs GA and F[K-1] vs GB (mean)",
        compute=_ENDPOINTS,
        needs=_ONE_ENDPOINT,
        label="SSIM₀₁",
        latex=r"SSIM$_{01}$",
        fmt=".3f",
    ),
    MetricSpec(
        id="endpoint_delta_e",
        version="1",
        higher_is_better=False,
        description="Endpoint fidelity: mean per-pixel CIE76 DeltaE of F[0] vs GA and F[K-1] vs GB",
        compute=_ENDPOINTS,
        needs=_ONE_ENDPOINT,
        label="ΔE₀₁",
        latex=r"$\Delta E_{01}$",
        fmt=".2f",
    ),
)

GHOSTING: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="ghosting",
        version="1",
        higher_is_better=False,
        description="Semi-transparency of intermediate frames beyond the endpoints' anti-aliasing",
        compute=f"{_PKG}.ghosting:ghosting",
        label="Ghosting",
        latex=r"Ghosting",
        fmt=".3f",
        series=f"{_PKG}.ghosting:ghosting_series",
    ),
)

_COVERAGE = f"{_PKG}.validity:coverage"
VALIDITY: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="coverage",
        version="1",
        higher_is_better=True,
        description="Presence: intermediate frames' covered area (sum of alpha) against the endpoints' "
        "interpolated area, min(r, 1/r), mean over frames",
        compute=_COVERAGE,
        label="Coverage",
        latex=r"Cov.",
        fmt=".2f",
    ),
    MetricSpec(
        id="coverage_min",
        version="1",
        higher_is_better=True,
        description="coverage of the worst intermediate frame; the worst camera and pair (tables flag < 0.5)",
        compute=_COVERAGE,
        aggregation="min",
        label="Cov. min",
        latex=r"Cov.$_{\min}$",
        fmt=".2f",
    ),
    MetricSpec(
        id="endpoint_margin",
        version="1",
        higher_is_better=True,
        description="How much nearer each end frame is to its own ground truth than to the other object's "
        "(PSNR difference, the worse end; the worst camera and pair; tables flag < 0.5 dB)",
        compute=f"{_PKG}.validity:endpoint_margin",
        aggregation="min",
        label="Ends margin",
        latex=r"PSNR$_{\pm}$",
        fmt=".1f",
        unit="dB",
    ),
)

_TSED = f"{_PKG}.consistency:tsed"
#: Across views: frames of close camera pairs (ring-00 / ring-00b) at one t must show one 3D object.
CONSISTENCY: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="tsed",
        version="1",
        higher_is_better=True,
        description="3D consistency (TSED): share of (close view pair, intermediate t) whose SIFT matches "
        "have a median symmetric epipolar distance <= 2 px under the known cameras (>= 10 "
        "matches)",
        compute=_TSED,
        scope="pair",
        needs=("frames", "view_pairs"),
        label="TSED",
        latex=r"TSED",
        fmt=".2f",
    ),
    MetricSpec(
        id="tsed_sed",
        version="1",
        higher_is_better=False,
        description="Median symmetric epipolar distance of all SIFT matches between close views at the "
        "intermediate times (pixels)",
        compute=_TSED,
        scope="pair",
        needs=("frames", "view_pairs"),
        label="SED",
        latex=r"SED",
        fmt=".2f",
        unit="px",
    ),
    MetricSpec(
        id="tsed_matches",
        version="1",
        higher_is_better=True,
        description="Mean number of SIFT matches per (close view pair, intermediate t): what tsed rests on",
        compute=_TSED,
        scope="pair",
        needs=("frames", "view_pairs"),
        label="Matches",
        latex=r"Matches",
        fmt=".0f",
    ),
)

_COST = f"{_PKG}.cost:cost"
COST: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="seconds",
        version="2",
        higher_is_better=False,
        description="Wall-clock seconds the method took for the pair, work resumed from an earlier attempt included",
        compute=_COST,
        scope="pair",
        needs=("cost",),
        label="Time",
        latex=r"Time",
        fmt=".3g",
        unit="s",
    ),
    MetricSpec(
        id="peak_memory_mb",
        version="1",
        higher_is_better=False,
        description="Peak resident memory of the method for the pair",
        compute=_COST,
        scope="pair",
        needs=("cost",),
        label="Memory",
        latex=r"Memory",
        fmt=".0f",
        unit="MB",
    ),
)

_CHAMFER = f"{_PKG}.geometry3d:chamfer_endpoints"
_PARTS = f"{_PKG}.geometry3d:part_transfer"
GEOMETRY: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="chamfer_endpoints",
        version="1",
        higher_is_better=False,
        description="Chamfer distance of the exported geometry at t=0 / t=1 to A's / B's ground-truth mesh "
        "(mean of the two; object-radius units)",
        compute=_CHAMFER,
        scope="pair",
        needs=("geometry", "mesh"),
        label="CD₀₁",
        latex=r"CD$_{01}$",
        fmt=".4f",
    ),
    MetricSpec(
        id="chamfer_t0",
        version="1",
        higher_is_better=False,
        description="Chamfer distance of the exported geometry at t=0 to A's ground-truth mesh",
        compute=_CHAMFER,
        scope="pair",
        needs=("geometry", "mesh"),
        label="CD₀",
        latex=r"CD$_0$",
        fmt=".4f",
    ),
    MetricSpec(
        id="chamfer_t1",
        version="1",
        higher_is_better=False,
        description="Chamfer distance of the exported geometry at t=1 to B's ground-truth mesh",
        compute=_CHAMFER,
        scope="pair",
        needs=("geometry", "mesh"),
        label="CD₁",
        latex=r"CD$_1$",
        fmt=".4f",
    ),
    MetricSpec(
        id="part_transfer",
        version="1",
        higher_is_better=True,
        description="Fraction of source points the correspondence sends to the target part of the same name",
        compute=_PARTS,
        scope="pair",
        needs=("correspondence", "mesh", "parts"),
        label="Parts",
        latex=r"Parts",
        fmt=".3f",
    ),
    MetricSpec(
        id="part_transfer_floor",
        version="1",
        higher_is_better=True,
        description="part_transfer of the identity map (nearest target part at the same position): the floor "
        "a correspondence must beat",
        compute=_PARTS,
        scope="pair",
        needs=("correspondence", "mesh", "parts"),
        label="Parts floor",
        latex=r"Parts$_\mathrm{id}$",
        fmt=".3f",
    ),
    MetricSpec(
        id="part_transfer_margin",
        version="1",
        higher_is_better=True,
        description="part_transfer minus part_transfer_floor",
        compute=_PARTS,
        scope="pair",
        needs=("correspondence", "mesh", "parts"),
        label="Parts margin",
        latex=r"Parts$_\Delta$",
        fmt="+.3f",
    ),
)

_DEFORM = f"{_PKG}.deformation:deformation"
#: The exported geometry over t (every geometry/<k>.ply, one vertex order): how the shape deforms in between.
DEFORMATION: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="arap_energy",
        version="1",
        higher_is_better=False,
        description="ARAP energy of each exported mesh against the mesh at t=0 (uniform weights, best rotation "
        "per vertex), over the rest edges' squared lengths; mean over t > 0",
        compute=_DEFORM,
        scope="pair",
        needs=("geometry",),
        label="ARAP",
        latex=r"$E_\mathrm{ARAP}$",
        fmt=".4f",
    ),
    MetricSpec(
        id="edge_stretch_p95",
        version="1",
        higher_is_better=False,
        description="95th percentile over the edges and t > 0 of each mesh edge's stretch against t=0, "
        "max(l/l0, l0/l) (1: no edge changed length)",
        compute=_DEFORM,
        scope="pair",
        needs=("geometry",),
        label="Stretch p95",
        latex=r"Stretch$_{95}$",
        fmt=".2f",
    ),
    MetricSpec(
        id="flip_rate",
        version="1",
        higher_is_better=False,
        description="Share of triangles whose normal at some t points against their t=0 normal turned by the "
        "best rotation of their neighbourhood (folds, not rigid turns)",
        compute=_DEFORM,
        scope="pair",
        needs=("geometry",),
        label="Flips",
        latex=r"Flips",
        fmt=".4f",
    ),
    MetricSpec(
        id="tear_rate",
        version="1",
        higher_is_better=False,
        description="Share of the 8-nearest-neighbour pairs of points (vertices, Gaussian centres) at t=0 whose "
        "distance more than doubles at some t",
        compute=_DEFORM,
        scope="pair",
        needs=("geometry",),
        label="Tears",
        latex=r"Tears",
        fmt=".4f",
    ),
)

_DETAIL = f"{_PKG}.detail:detail_retention"
#: Does the texture survive the morph (the "grey mud" of a soft correspondence or a cross-dissolve)?
DETAIL: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="detail_retention",
        version="1",
        higher_is_better=True,
        description="Texture contrast inside the object (RMS luma gradient) of each frame against the "
        "endpoints' interpolated, min(r, 1/r), mean over all frames",
        compute=_DETAIL,
        label="Detail",
        latex=r"Detail",
        fmt=".2f",
        series=f"{_PKG}.detail:detail_retention_series",
    ),
    MetricSpec(
        id="detail_retention_min",
        version="1",
        higher_is_better=True,
        description="detail_retention of the worst frame; the worst camera and pair",
        compute=_DETAIL,
        aggregation="min",
        label="Detail min",
        latex=r"Detail$_{\min}$",
        fmt=".2f",
    ),
)

_FLOATERS = f"{_PKG}.floaters:floaters"
#: Detached blobs beside the object that the endpoints do not have.
FLOATERS: tuple[MetricSpec, ...] = (
    MetricSpec(
        id="floater_excess",
        version="1",
        higher_is_better=False,
        description="Share of the foreground outside its largest connected piece, beyond the endpoints' "
        "interpolated share, mean over all frames",
        compute=_FLOATERS,
        label="Floaters",
        latex=r"Floaters",
        fmt=".3f",
        series=f"{_PKG}.floaters:floaters_series",
    ),
    MetricSpec(
        id="floater_excess_max",
        version="1",
        higher_is_better=False,
        description="floater_excess of the worst frame of a view (mean over cameras and pairs)",
        compute=_FLOATERS,
        label="Floaters max",
        latex=r"Floaters$_{\max}$",
        fmt=".3f",
    ),
)

ALL: tuple[MetricSpec, ...] = (
    STRUCTURE
    + COLOUR
    + EDGES
    + FIDELITY
    + GHOSTING
    + VALIDITY
    + CONSISTENCY
    + COST
    + GEOMETRY
    + DEFORMATION
    + DETAIL
    + FLOATERS
)
