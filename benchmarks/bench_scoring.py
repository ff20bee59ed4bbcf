"""Time the scoring of one pair of the mini split (K = 11 frames x 16 views at 128x128).

Runs the cross-fade on the first pair (into a temporary folder), then times:
  * PNG decoding of the frames and endpoints of one view (texmorph.scoring.load_view),
  * each metric family on one view (fresh ViewData each repeat, so nothing is cached),
  * the pair-scope 3D-consistency metric (tsed) on the pair,
  * the whole per-pair scoring (texmorph.scoring.score_pair), as `eval` and `score` run it,
    with every default metric, twice in the same run: the path of 2026-12-15 (``old_path``:
    views one after the other, CIELAB of every pixel through colour-science's calls,
    OpenCV's brute-force matcher in tsed) and today's (views in threads with one-thread
    libraries, vectorised CIELAB of the covered pixels, one distance matrix per match),
    checking that every value agrees to 1e-6 relative;
and prints the share of the pair's time spent decoding PNGs.

    .venv/bin/python benchmarks/bench_scoring.py [--split mini] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Iterator

import numpy as np

from texmorph.metric import ViewData
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph.scoring import load_view, pair_data, score_pair
from texmorph.splits import data_dir, load_split


OLD, NEW = "path of 2026-12-15", "today's path"
PATHS = (OLD, NEW)


@contextlib.contextmanager
def old_path() -> Iterator[None]:
    """The scoring path as it was on 2026-12-15, emulated on today's code: views one after
    the other (``TEXMORPH_SCORE_THREADS=1``), CIELAB of every pixel through colour-science's
    own calls, and tsed's matches from OpenCV's brute-force matcher (two runs per frame
    pair). Everything else (the metrics' formulas) is shared, so the values must agree."""
    import texmorph_metrics._common as common
    import texmorph_metrics.consistency as consistency

    def lab_every_pixel(view):
        def compute():
            ends = [g for g in (view.ga_rgb, view.gb_rgb) if g is not None]
            lab = common.srgb_to_lab_reference(np.concatenate([view.frames_rgb] + [g[None] for g in ends]))
            rest = iter(lab[view.K :])
            lab_a = next(rest) if view.ga_rgb is not None else None
            lab_b = next(rest) if view.gb_rgb is not None else None
            return lab[: view.K], lab_a, lab_b

        return view.memo("texmorph_metrics.lab", compute)

    saved = (common.lab_images, consistency._match, os.environ.get("TEXMORPH_SCORE_THREADS"))
    import texmorph_metrics.colour as colour_mod
    import texmorph_metrics.fidelity as fidelity_mod

    os.environ["TEXMORPH_SCORE_THREADS"] = "1"
    colour_mod.lab_images = fidelity_mod.lab_images = lab_every_pixel
    consistency._match = consistency._match_reference
    try:
        yield
    finally:
        colour_mod.lab_images = fidelity_mod.lab_images = saved[0]
        consistency._match = saved[1]
        if saved[2] is None:
            os.environ.pop("TEXMORPH_SCORE_THREADS", None)
        else:
            os.environ["TEXMORPH_SCORE_THREADS"] = saved[2]


def _time_views(pred, split, pair, cams, families, repeats):
    """PNG decoding per view, and each metric family's seconds on fresh views (no shared memo)."""
    decode = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        views = [load_view(pred, split, pair, c, split.background) for c in cams]
        decode.append((time.perf_counter() - t0) / len(cams))
    per_family: dict[str, list[float]] = defaultdict(list)
    for _ in range(repeats):
        for v in views:
            fresh = ViewData(v.frames, v.ga, v.gb, split.times, split.background)
            for compute in families:
                fn = registry.metric(families[compute][0]).load()
                t0 = time.perf_counter()
                fn(fresh)
                per_family[compute].append(time.perf_counter() - t0)
    return views, decode, per_family


def _time_tsed(pred, split, pair, cams, views, repeats):
    """The pair-scope TSED's seconds on the decoded views."""
    tsed_spec = registry.metric("tsed")
    tsed_times = []
    for _ in range(repeats):
        pdata = pair_data(
            pred,
            split,
            pair,
            [ViewData(v.frames, v.ga, v.gb, split.times, split.background, pair.id, c) for v, c in zip(views, cams)],
        )
        t0 = time.perf_counter()
        tsed_spec.load()(pdata)
        tsed_times.append(time.perf_counter() - t0)
    return tsed_times


def _time_paths(pred, split, pair, repeats):
    """score_pair on the old and today's path, view metrics only and all with TSED; the largest relative
    difference of any value between the two paths."""
    timings: dict[tuple[str, bool], list[float]] = defaultdict(list)
    values: dict[tuple[str, bool], dict[str, float]] = {}
    full = [s for s in registry.metric_specs() if s.scope == "view" or s.id.startswith("tsed")]
    for _ in range(repeats):
        for label in PATHS:
            with old_path() if label == OLD else contextlib.nullcontext():
                for only_view in (True, False):
                    ss = [s for s in full if s.scope == "view"] if only_view else full
                    t0 = time.perf_counter()
                    vals = score_pair(pred, split, pair, ss, split.background)
                    timings[(label, only_view)].append(time.perf_counter() - t0)
                    values[(label, only_view)] = vals
    old, new = values[(OLD, False)], values[(NEW, False)]
    assert set(old) == set(new), (sorted(old), sorted(new))
    worst = max(abs(new[k] - old[k]) / max(abs(old[k]), 1e-12) for k in old)
    return timings, worst


def _print_views(split, decode, per_family, families):
    """Per view: decoding and each family, in ms and as a share; returns the view's total seconds."""
    view_decode = float(np.median(decode))
    fam = {c: float(np.median(ts)) for c, ts in per_family.items()}
    view_total = view_decode + sum(fam.values())
    frames_per_view = split.K + 2
    print(f"\nper view ({split.K} frames + 2 endpoints):")
    print(
        f"  {'PNG decoding':<44} {view_decode * 1e3:8.1f} ms  ({100 * view_decode / view_total:4.1f} %)"
        f"  = {view_decode / frames_per_view * 1e3:.2f} ms per PNG"
    )
    for c, t in sorted(fam.items(), key=lambda kv: -kv[1]):
        name = f"{c.split(':')[1]} ({', '.join(families[c])})"
        print(
            f"  {name[:44]:<44} {t * 1e3:8.1f} ms  ({100 * t / view_total:4.1f} %)"
            f"  = {t / split.K * 1e3:.2f} ms per frame"
        )
    print(f"  {'sum':<44} {view_total * 1e3:8.1f} ms")
    print(
        "  (intermediates shared through ViewData.memo, e.g. the SSIM table, are charged to the family that runs first)"
    )
    return view_decode


def _print_pairs(split, pair, cams, timings, worst, view_decode, repeats):
    """Per pair: both paths, their ratio, the values' agreement, decoding's share, the whole split."""
    print(f"\nper pair ({len(cams)} views, score_pair as eval/score run it, median of {repeats}):")
    for label in PATHS:
        v_only, every = np.median(timings[(label, True)]), np.median(timings[(label, False)])
        print(f"  {label:<24} view metrics {v_only:6.2f} s   all metrics with tsed {every:6.2f} s")
    o, n = np.median(timings[(OLD, True)]), np.median(timings[(NEW, True)])
    o_all, n_all = float(np.median(timings[(OLD, False)])), float(np.median(timings[(NEW, False)]))
    print(
        f"  view metrics: today's path takes {n / o:.2f} of the old path's time ({o / n:.1f}x faster); "
        f"tsed adds {n_all / n - 1:+.0%} to today's view metrics"
    )
    print(
        f"  all metrics with tsed: today's path takes {n_all / o_all:.2f} of the old path's time "
        f"({o_all / n_all:.1f}x faster), {n_all / o:.2f} of the old path's view metrics alone"
    )
    print(f"  largest relative difference of any value between the two paths: {worst:.2e} (bar 1e-6)")
    pair_total = float(np.median(timings[(NEW, True)]))
    print(f"  PNG decoding share of today's view metrics: {100 * view_decode * len(cams) / pair_total:.1f} %")
    n_pairs = len(split.pairs)
    print(f"whole split ({n_pairs} pairs, one process, all metrics): ~{n_all * n_pairs:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--split", default="mini")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    split = load_split(args.split, data_dir())
    pair = split.pairs[0]
    specs = [s for s in registry.metric_specs() if s.scope == "view"]
    families = defaultdict(list)
    for s in specs:
        families[s.compute].append(s.id)
    W, H = split.resolution
    print(f"split {split.id}: pair {pair.id}, {len(pair.cameras)} views x K={split.K} frames at {W}x{H}")

    with tempfile.TemporaryDirectory() as tmp:
        evaluate(
            registry.method("crossfade"),
            split,
            Path(tmp),
            registry.metric_specs(["seconds"]),
            pairs=[pair.id],
            show_progress=False,
        )
        pred = Path(tmp) / "crossfade" / split.id / "predictions"
        cams = list(pair.cameras)
        views, decode, per_family = _time_views(pred, split, pair, cams, families, args.repeats)
        tsed_times = _time_tsed(pred, split, pair, cams, views, args.repeats)
        timings, worst = _time_paths(pred, split, pair, args.repeats)

    view_decode = _print_views(split, decode, per_family, families)
    from texmorph_metrics.consistency import checked_frames

    print(
        f"\ntsed (pair scope, {len(pair.view_pairs)} view pairs x {len(checked_frames(np.asarray(split.times)))} "
        f"checked frames): "
        f"{np.median(tsed_times):.2f} s"
    )
    _print_pairs(split, pair, cams, timings, worst, view_decode, args.repeats)


if __name__ == "__main__":
    main()
