"""Scoring a predictions folder: the one code path behind `texmorph eval` and `texmorph score`.

``score`` never imports method code; it reads frames from disk, builds one
:class:`~texmorph.metric.ViewData` per (pair, camera) and hands it to every metric
function once. Shared intermediates are computed once per view (``ViewData.memo``).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import threading
import traceback
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np

from .errors import TexmorphError
from .imageio import read_rgba
from .metric import MetricSpec, PairCost, PairData, ViewData
from .types import Pair, Split
from .validate import frame_name

__all__ = [
    "score_predictions",
    "score_pair",
    "pair_data",
    "ScoreResult",
    "load_view",
    "predictions_sha256",
    "aggregate",
    "aggregate_by_group",
]

ProgressFn = Callable[[int, int, str], None]


@dataclass
class ScoreResult:
    specs: list[MetricSpec]
    per_pair: dict[str, dict[str, Any]] = field(default_factory=dict)
    aggregate: dict[str, float] = field(default_factory=dict)
    aggregate_by: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)

    @property
    def failed(self) -> list[str]:
        return [p for p, v in self.per_pair.items() if "error" in v]


def load_view(
    pred_dir: Path, split: Split, pair: Pair, camera_id: str, frame_background: tuple[float, float, float] | None
) -> ViewData:
    """Frames ``[K, H, W, 4]`` of one pair/camera and its two ground-truth endpoints."""
    frames = np.stack(
        [read_rgba(pred_dir / pair.id / camera_id / frame_name(k), frame_background) for k in range(split.K)]
    )
    ga = read_rgba(pair.gt_source[camera_id]) if camera_id in pair.gt_source else None
    gb = read_rgba(pair.gt_target[camera_id]) if camera_id in pair.gt_target else None
    return ViewData(frames, ga, gb, split.times, split.background, pair.id, camera_id)


def pair_data(
    pred_dir: Path, split: Split, pair: Pair, views: list[ViewData], cost: PairCost | None = None
) -> PairData:
    """What pair-scope metrics see: the views, the cost, the optional outputs, the GT meshes."""
    geo_dir = Path(pred_dir) / pair.id / "geometry"
    geometry = {k: p for k in range(split.K) if (p := geo_dir / f"{k:03d}.ply").is_file()}
    corr = Path(pred_dir) / pair.id / "correspondence.npz"
    return PairData(
        pair.id,
        views,
        cost or PairCost(),
        tuple(split.times),
        geometry,
        corr if corr.is_file() else None,
        *(
            getattr(pair.source_truth, "mesh_path", None),
            getattr(pair.target_truth, "mesh_path", None),
            getattr(pair.source_truth, "parts_path", None),
            getattr(pair.target_truth, "parts_path", None),
        ),
        cameras=dict(pair.cameras),
        view_pairs=tuple(pair.view_pairs),
    )


def _group(specs: Iterable[MetricSpec]) -> dict[str, list[MetricSpec]]:
    groups: dict[str, list[MetricSpec]] = defaultdict(list)
    for s in specs:
        groups[s.compute].append(s)
    return dict(groups)


def _finite(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def score_threads() -> int:
    """Threads that score the views of a pair: ``TEXMORPH_SCORE_THREADS``, else the CPU count (at most 4)."""
    import os

    env = os.environ.get("TEXMORPH_SCORE_THREADS", "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            raise TexmorphError(f"TEXMORPH_SCORE_THREADS must be a positive integer, got {env!r}") from None
        if n < 1:
            raise TexmorphError(f"TEXMORPH_SCORE_THREADS must be a positive integer, got {env!r}")
        return n
    return max(1, min(4, os.cpu_count() or 1))


@contextlib.contextmanager
def library_threads(n: int) -> Iterator[None]:
    """Within the block, the BLAS of NumPy and OpenCV's own pool use ``n`` threads each
    (restored after it).

    The scorer parallelises over views (and tsed over frames) with its own threads; their
    NumPy products and OpenCV calls must not each start a pool of their own as well: on
    the 2-core machine, OpenBLAS's spinning workers made a descriptor product 5x slower
    when the scorer's two threads ran beside them.
    """
    import cv2
    from threadpoolctl import threadpool_limits

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        with threadpool_limits(limits=n):
            yield
    finally:
        cv2.setNumThreads(before)


def score_pair(
    pred_dir: Path,
    split: Split,
    pair: Pair,
    specs: list[MetricSpec],
    frame_background: tuple[float, float, float] | None = None,
    cost: PairCost | None = None,
    on_view: Callable[[int, int], None] | None = None,
) -> dict[str, float]:
    """Per-pair values: mean (or minimum, by the spec's ``aggregation``) over the pair's cameras
    of each view-scope metric, plus pair-scope ones. ``on_view(done, views)`` hears of each
    camera scored (from the scoring threads).

    A metric is averaged over the cameras that provide what it needs; a metric that no
    camera of the pair can compute is absent from the pair's values.
    """
    groups = _group(specs)
    fns = {c: ss[0].load() for c, ss in groups.items()}
    view_groups = {c: ss for c, ss in groups.items() if ss[0].scope == "view"}
    pair_groups = {c: ss for c, ss in groups.items() if ss[0].scope == "pair"}

    def one_view(cid: str) -> tuple[ViewData, dict[str, float]]:
        view = load_view(pred_dir, split, pair, cid, frame_background)
        got: dict[str, float] = {}
        for compute, ss in view_groups.items():
            if not view.provides(ss[0].needs):
                continue  # e.g. no ground truth of B at a phone capture's own photos
            out = fns[compute](view)
            for s in ss:
                if s.id not in out:
                    raise TexmorphError(
                        f"metric function {compute} returned no value for {s.id!r} (returned {sorted(out)})"
                    )
                got[s.id] = float(out[s.id])
        view.clear()  # keep memory flat: intermediates are per view
        if on_view is not None:
            with lock:
                finished[0] += 1
                on_view(finished[0], len(cams))
        return view, got

    cams = list(pair.cameras)
    finished, lock = [0], threading.Lock()
    workers = score_threads()
    if workers > 1 and len(cams) > 1:
        # views are independent; NumPy and OpenCV release the GIL in their heavy calls
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(min(workers, len(cams))) as ex, library_threads(1):
            done = list(ex.map(one_view, cams))  # in camera order, whatever order they finish in
    else:
        done = [one_view(c) for c in cams]
    per_camera: dict[str, list[float]] = defaultdict(list)
    views: list[ViewData] = []
    for view, got in done:
        for mid, v in got.items():
            per_camera[mid].append(v)
        if pair_groups:
            views.append(view)
    values: dict[str, float] = {}
    how = {s.id: s.aggregation for s in specs}
    for mid, vals in per_camera.items():
        f = _finite(np.min(vals) if how.get(mid) == "min" else np.mean(vals))
        if f is not None:
            values[mid] = f
    if pair_groups:
        pdata = pair_data(pred_dir, split, pair, views, cost)
        for compute, ss in pair_groups.items():
            if not pdata.provides(ss[0].needs):
                continue  # e.g. no geometry submitted, or no part labels in this split
            out = fns[compute](pdata)
            for s in ss:
                f = _finite(out.get(s.id))
                if f is not None:
                    values[s.id] = f
    return values


def aggregate(per_pair: Mapping[str, Mapping[str, Any]], specs: list[MetricSpec]) -> dict[str, float]:
    """Macro mean (or, for ``aggregation="min"``, the minimum) over the pairs that have a
    value (failed pairs have none)."""
    out: dict[str, float] = {}
    for s in specs:
        vals = [v[s.id] for v in per_pair.values() if isinstance(v.get(s.id), (int, float))]
        if vals:
            out[s.id] = float(np.min(vals) if s.aggregation == "min" else np.mean(vals))
    return out


def score_predictions(
    pred_dir: str | Path,
    split: Split,
    specs: list[MetricSpec],
    pairs: Iterable[str] | None = None,
    frame_background: tuple[float, float, float] | None = None,
    costs: Mapping[str, PairCost] | None = None,
    errors: Mapping[str, str] | None = None,
    skipped: Mapping[str, str] | None = None,
    cache: "ScoreCache | None" = None,
    progress: ProgressFn | None = None,
) -> ScoreResult:
    """Score ``pred_dir`` (already validated) on ``pairs`` (default: all of the split).

    ``errors`` are pairs that failed upstream (the method raised); ``skipped`` are pairs
    the method cannot take by its track (image-pair methods on phone pairs). Both are
    recorded, not scored; only errors count as failures. A pair whose scoring raises is recorded with its error too;
    the other pairs are still scored.
    """
    pred_dir = Path(pred_dir)
    res = ScoreResult(specs=list(specs))
    wanted = list(pairs) if pairs is not None else [p.id for p in split.pairs]
    for pid, err in (errors or {}).items():
        res.per_pair[pid] = {"error": err}
    for pid, why in (skipped or {}).items():
        res.per_pair[pid] = {"skipped": why}
    todo = [p for p in wanted if p not in res.per_pair]
    for i, pid in enumerate(todo):
        pair = split.pair(pid)
        if progress:
            progress(i, len(todo), pid)
        cost = (costs or {}).get(pid)
        key = None
        if cache is not None:
            key = cache.key(pred_dir / pid, split, specs, frame_background, cost)
            hit = cache.get(pid, key)
            if hit is not None:
                res.per_pair[pid] = hit
                continue
        views_done = None
        if progress is not None:

            def views_done(k: int, n: int, i: int = i, pid: str = pid, tell: Callable = progress) -> None:
                tell(i, len(todo), f"{pid}: {k}/{n} views")

        try:
            values = score_pair(pred_dir, split, pair, specs, frame_background, cost, views_done)
        except Exception as e:  # one broken pair must not sink the run
            res.per_pair[pid] = {
                "error": f"scoring failed: {type(e).__name__}: {e}",
                "traceback": traceback.format_exc(limit=8),
            }
            continue
        res.per_pair[pid] = values
        if cache is not None and key is not None:
            cache.put(pid, key, values)
    if progress:
        progress(len(todo), len(todo), "")
    for pid in wanted:  # stable order: the split's
        res.per_pair[pid] = res.per_pair.pop(pid)
    res.aggregate = aggregate(res.per_pair, res.specs)
    res.aggregate_by = aggregate_by_group(res.per_pair, split, res.specs)
    return res


def aggregate_by_group(
    per_pair: Mapping[str, Mapping[str, Any]], split: Split, specs: list[MetricSpec]
) -> dict[str, dict[str, dict[str, float]]]:
    """The results' ``aggregate_by``: the means per kind, and per group and per category pair
    where there is more than one."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for field_name, key_fn in (
        ("kind", lambda p: p.kind),
        ("group", lambda p: p.group),
        ("category", lambda p: f"{p.category[0]}->{p.category[1]}"),
    ):
        buckets: dict[str, dict[str, Mapping[str, Any]]] = defaultdict(dict)
        for pid, vals in per_pair.items():
            buckets[key_fn(split.pair(pid)) or "-"][pid] = vals
        if len(buckets) > 1 or field_name == "kind":
            out[field_name] = {k: aggregate(v, specs) for k, v in sorted(buckets.items())}
    return out


def _sha_files(root: Path, exclude: tuple[str, ...] = ()) -> str:
    """sha256 over (relative path, file sha256) of the files below ``root``, hidden ones and
    those under a top-level name in ``exclude`` left out."""
    from .hashing import folder_digests

    h = hashlib.sha256()
    digests = folder_digests(root, skip=lambda parts: parts[0] in exclude or any(p.startswith(".") for p in parts))
    for rel, digest in digests.items():
        h.update(rel.encode() + b"\0" + bytes.fromhex(digest))
    return h.hexdigest()


def predictions_sha256(pred_dir: Path) -> str:
    """sha256 over every file of the submission (path and content); results.json and the
    pictures `score` writes (sheets/) excluded."""
    return _sha_files(Path(pred_dir), exclude=("results.json", "sheets"))


class ScoreCache:
    """Per-pair scores keyed by the pair's frame hashes, split hash and metric versions.

    Lets an interrupted `texmorph eval` resume without rescoring finished pairs.
    """

    def __init__(self, root: Path):
        self.root = Path(root)

    def key(
        self,
        pair_dir: Path,
        split: Split,
        specs: list[MetricSpec],
        frame_background: tuple[float, float, float] | None,
        cost: PairCost | None,
    ) -> str:
        h = hashlib.sha256()
        h.update(_sha_files(pair_dir).encode())
        h.update(f"{split.sha256}|{frame_background}|{cost}".encode())
        for s in sorted(specs, key=lambda s: s.id):
            h.update(f"|{s.id}:{s.version}".encode())
        return h.hexdigest()

    def get(self, pair_id: str, key: str) -> dict[str, Any] | None:
        import json

        p = self.root / f"{pair_id}.json"
        if not p.is_file():
            return None
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError:
            return None
        return d["values"] if d.get("key") == key else None

    def put(self, pair_id: str, key: str, values: Mapping[str, Any]) -> None:
        import json

        from .imageio import atomic_write_bytes

        atomic_write_bytes(self.root / f"{pair_id}.json", json.dumps({"key": key, "values": values}).encode())
