"""The Metric interface: one record per metric, and the data a metric sees.

A metric is declared by a :class:`MetricSpec` (cheap: no heavy imports) and implemented
by a function named in ``compute`` as ``"module:function"``, imported only when scoring.
Several specs may name the same function (a *family*, e.g. delta_e, delta_e_max,
delta_e_2000 and delta_e_unmatched come from one optical-flow pass); the scorer calls
each function once per view and keeps the values whose ids it asked for.

``scope="view"`` functions receive a :class:`ViewData` (one pair, one evaluation camera)
and return ``{metric_id: float}``; the per-pair value is the mean over the pair's cameras.
``scope="pair"`` functions receive a :class:`PairData` (all views and the run's cost).
The benchmark value is the macro mean over pairs (``aggregation="mean"``), or the worst
camera and pair (``aggregation="min"``, for figures that must hold everywhere).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import TexmorphError, check_id

__all__ = ["MetricSpec", "ViewData", "PairData", "PairCost", "NEEDS", "SCOPES"]

#: What a metric may need; the scorer skips a metric for a view that cannot provide it
#: (the value is then absent, never invented). ``endpoints``: both GA and GB at the view;
#: ``endpoint``: at least one of them (real captures have ground truth of one object only,
#: at that object's own held-out photos).
NEEDS = ("frames", "endpoints", "endpoint", "cost", "geometry", "parts", "mesh", "correspondence", "view_pairs")
SCOPES = ("view", "pair")
#: What a view (one camera) can provide; the rest only a pair.
VIEW_NEEDS = ("frames", "endpoints", "endpoint")
AGGREGATIONS = ("mean", "min")


@dataclass(frozen=True)
class MetricSpec:
    """One metric: identity, formula version, direction, aggregation, needs, implementation."""

    id: str  # e.g. "mse_ssim"; becomes a results key
    version: str  # formula version; bumped on any change of definition, stored with results
    higher_is_better: bool | None  # direction; no default on purpose; None only for a reference figure (below)
    description: str  # one line, shown by `texmorph ls metrics`
    compute: str  # "module:function", imported lazily
    aggregation: str = "mean"  # over cameras of a pair, then over pairs (macro); "min": the worst
    scope: str = "view"  # "view" or "pair"
    needs: tuple[str, ...] = ("frames", "endpoints")
    label: str = ""  # column title in tables (Markdown/CSV); defaults to id
    latex: str = ""  # column title in LaTeX tables; defaults to label
    paper: bool = False  # one of the paper's three headline metrics
    fmt: str = ".3f"  # number format in tables
    unit: str = ""
    # optional "module:function": ViewData -> {name: {"x": [...], "y": [...], "ideal": [...]?,
    # "xlabel": str, "ylabel": str}}, the per-frame curves behind the number (plots on the site)
    series: str = ""
    # a figure of the pair, the same for every method scored on it (SSIM(GA, GB)): shown beside the
    # scores to read them, never a score itself; it has no direction (higher_is_better=None), tables
    # give it no arrow and no bold, and comparisons skip it
    reference: bool = False

    def __post_init__(self) -> None:
        check_id("metric", self.id)
        if self.reference and self.higher_is_better is not None:
            raise TexmorphError(
                f"metric {self.id!r}: a reference figure (reference=True) has no direction; "
                f"higher_is_better must be None, got {self.higher_is_better!r}"
            )
        if not self.reference and not isinstance(self.higher_is_better, bool):
            raise TexmorphError(
                f"metric {self.id!r}: higher_is_better must be True or False (None only with "
                "reference=True, for a figure of the pair that is not a score)"
            )
        if self.scope not in SCOPES:
            raise TexmorphError(f"metric {self.id!r}: scope must be one of {SCOPES}, got {self.scope!r}")
        if self.aggregation not in AGGREGATIONS:
            raise TexmorphError(
                f"metric {self.id!r}: aggregation must be one of {AGGREGATIONS}, got {self.aggregation!r}"
            )
        bad = [n for n in self.needs if n not in NEEDS]
        if bad:
            raise TexmorphError(f"metric {self.id!r}: unknown needs {bad}; known: {list(NEEDS)}")
        if self.scope == "view" and not set(self.needs) <= set(VIEW_NEEDS):
            raise TexmorphError(
                f"metric {self.id!r}: a view-scope metric can only need {list(VIEW_NEEDS)} (one camera's frames and "
                f"ground truth); {sorted(set(self.needs) - set(VIEW_NEEDS))} come with scope='pair'"
            )
        if ":" not in self.compute:
            raise TexmorphError(f"metric {self.id!r}: compute must be 'module:function', got {self.compute!r}")

    @property
    def title(self) -> str:
        return self.label or self.id

    def record(self) -> dict[str, Any]:
        """The record stored in results.json for this metric: what it is and how tables show it
        (so that a table of old results renders as they were scored, with no registry)."""
        return {
            "version": self.version,
            "higher_is_better": self.higher_is_better,
            "aggregation": self.aggregation,
            "label": self.title,
            "latex": self.latex or self.title,
            "fmt": self.fmt,
            "unit": self.unit,
            "description": self.description,
            **({"reference": True} if self.reference else {}),
        }

    def load(self) -> Callable[..., Mapping[str, float]]:
        from .loading import import_object

        return import_object(self.compute, what=f"metric {self.id!r}")

    def load_series(self) -> Callable[..., Mapping[str, Mapping[str, Any]]] | None:
        """The per-frame curves function, or None when the metric declares none."""
        if not self.series:
            return None
        from .loading import import_object

        return import_object(self.series, what=f"metric {self.id!r} (series)")


class ViewData:
    """One pair seen from one evaluation camera: the K frames and the two endpoints.

    Shapes: ``frames`` float32 ``[K, H, W, 4]``; ``ga``, ``gb`` float32 ``[H, W, 4]``;
    all straight-alpha sRGB in [0, 1]. Shared intermediates are computed once and
    cached through :meth:`memo`, so that metric families can share work (SSIMs, Lab
    images, grayscale) without knowing about each other.
    """

    def __init__(
        self,
        frames: np.ndarray,
        ga: np.ndarray | None,
        gb: np.ndarray | None,
        times: tuple[float, ...],
        background: tuple[float, float, float] = (1.0, 1.0, 1.0),
        pair_id: str = "",
        camera_id: str = "",
    ):
        frames = np.asarray(frames, dtype=np.float32)
        if frames.ndim != 4 or frames.shape[-1] != 4:
            raise TexmorphError(f"ViewData: frames must have shape [K, H, W, 4], got {list(frames.shape)}")
        K, H, W, _ = frames.shape
        for name, g in (("ga", ga), ("gb", gb)):
            if g is not None and np.shape(g) != (H, W, 4):
                raise TexmorphError(f"ViewData: {name} must have shape {[H, W, 4]}, got {list(np.shape(g))}")
        if len(times) != K:
            raise TexmorphError(f"ViewData: {K} frames but {len(times)} times")
        self.frames = frames
        self.ga = None if ga is None else np.asarray(ga, dtype=np.float32)
        self.gb = None if gb is None else np.asarray(gb, dtype=np.float32)
        self.times = np.asarray(times, dtype=np.float64)
        self.background = tuple(float(b) for b in background)
        self.pair_id, self.camera_id = pair_id, camera_id
        self._cache: dict[str, Any] = {}
        self._keep: set[str] = set()

    @property
    def K(self) -> int:
        return self.frames.shape[0]

    def memo(self, key: str, fn: Callable[[], Any], keep: bool = False) -> Any:
        """Compute ``fn()`` once per view under ``key``.

        Keys are namespaced by the package that computes them (``"texmorph_metrics.lab"``);
        unprefixed keys are the core's (``frames_rgb``, ``ga_rgb``, ``gb_rgb``, ``frame_masks``).
        ``keep=True`` marks a small intermediate that pair-scope metrics use again after the
        view's own metrics (e.g. the 8-bit grayscale frames): :meth:`clear` leaves it.
        """
        if key not in self._cache:
            self._cache[key] = fn()
        if keep:
            self._keep.add(key)
        return self._cache[key]

    def clear(self) -> None:
        """Drop the cached intermediates except those memoised with ``keep=True`` (the scorer
        clears each view after its metrics to keep memory flat)."""
        for key in [k for k in self._cache if k not in self._keep]:
            del self._cache[key]

    def composite(self, img: np.ndarray) -> np.ndarray:
        """``rgb * alpha + bg * (1 - alpha)`` in float64, shape ``[..., 3]``."""
        from .imageops import over_background

        return over_background(img, self.background)

    @property
    def frames_rgb(self) -> np.ndarray:
        """[K, H, W, 3] float64, frames composited over the background."""
        return self.memo("frames_rgb", lambda: self.composite(self.frames))

    @property
    def ga_rgb(self) -> np.ndarray | None:
        ga = self.ga
        return None if ga is None else self.memo("ga_rgb", lambda: self.composite(ga))

    @property
    def gb_rgb(self) -> np.ndarray | None:
        gb = self.gb
        return None if gb is None else self.memo("gb_rgb", lambda: self.composite(gb))

    def provides(self, needs: tuple[str, ...]) -> bool:
        """Whether this view has what a metric with these ``needs`` requires."""
        if "endpoints" in needs and (self.ga is None or self.gb is None):
            return False
        if "endpoint" in needs and self.ga is None and self.gb is None:
            return False
        return True

    @property
    def frame_masks(self) -> np.ndarray:
        """[K, H, W] bool, ``alpha > 0.5``."""
        return self.memo("frame_masks", lambda: self.frames[..., 3] > 0.5)


@dataclass(frozen=True)
class PairCost:
    """What running the method on one pair cost (absent for submissions that do not say)."""

    seconds: float | None = None
    peak_memory_mb: float | None = None
    device: str = ""


@dataclass
class PairData:
    """All views of one pair plus its cost and optional outputs; what ``scope="pair"``
    metrics receive.

    ``geometry`` maps a frame index k to the submitted ``geometry/<k>.ply`` (only those
    present); ``correspondence`` is the submitted ``correspondence.npz``; the ground-truth
    meshes and part labels of A and B are given where the split has them. ``cameras`` are
    the pair's evaluation cameras by id and ``view_pairs`` its close camera pairs (both views
    of each among ``views``), for metrics that compare views with each other.
    """

    pair_id: str
    views: list[ViewData]
    cost: PairCost = field(default_factory=PairCost)
    times: tuple[float, ...] = ()
    geometry: dict[int, Path] = field(default_factory=dict)
    correspondence: Path | None = None
    source_mesh: Path | None = None
    target_mesh: Path | None = None
    source_parts: Path | None = None
    target_parts: Path | None = None
    cameras: Mapping[str, Any] = field(default_factory=dict)  # camera id -> texmorph.types.Camera
    view_pairs: tuple[tuple[str, str], ...] = ()

    def view(self, camera_id: str) -> ViewData:
        """The view of ``camera_id``."""
        for v in self.views:
            if v.camera_id == camera_id:
                return v
        raise TexmorphError(f"pair {self.pair_id!r}: no view {camera_id!r}; views: {[v.camera_id for v in self.views]}")

    def provides(self, needs: tuple[str, ...]) -> bool:
        """Whether this pair has what a pair-scope metric with these ``needs`` requires."""
        if "cost" in needs and self.cost.seconds is None and self.cost.peak_memory_mb is None:
            return False
        if "geometry" in needs and not self.geometry:
            return False
        if "mesh" in needs and (self.source_mesh is None or self.target_mesh is None):
            return False
        if "parts" in needs and (self.source_parts is None or self.target_parts is None):
            return False
        if "correspondence" in needs and self.correspondence is None:
            return False
        if "view_pairs" in needs:
            have = {v.camera_id for v in self.views}
            if not any(a in have and b in have and a in self.cameras and b in self.cameras for a, b in self.view_pairs):
                return False
        return True
