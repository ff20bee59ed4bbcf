"""Calibrate the 3D-consistency metric (tsed) on a split: where is its best, what makes it worse.

For every pair of the split, prints ``tsed`` / ``tsed_sed`` / ``tsed_matches`` of:

- ``gt-A``, ``gt-B``: the ground-truth renders of A (B) at every time (3D-consistent by
  construction: the metric's best reachable value on this split);
- ``crossfade``: the cross-fade of the endpoint renders (every frame a blend of two
  consistent images);
- ``warp-<p>``: the cross-fade with each view's intermediate frames warped by its own random
  smooth displacement field (largest displacement p % of the width; the per-view 2D
  morph that the metric must catch);
- ``offset``: each view's cross-fade run with its own time offset (consistent in the
  metric's sense, since both blended images are; shows what it does not see);
- any run folder given with ``--runs NAME=PRED_DIR`` (e.g. a SemMorph3D eval's predictions),
  and ``NAME+1``: the same frames with every companion view one frame ahead in time (t +
  1/(K-1) at the intermediate frames): a 3D morph whose views disagree about t.

    .venv/bin/python benchmarks/calibrate_tsed.py --split mini [--runs semmorph3d=/tmp/run/predictions]

The figures of 2026-12-17 are in benchmarks/logs/tsed_calibration.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from texmorph.imageio import read_rgba
from texmorph.metric import PairData, ViewData
from texmorph.splits import load_split
from texmorph.validate import frame_name
from texmorph_metrics.consistency import tsed
from texmorph_methods.image_pair import premultiplied_blend


def blend(ga: np.ndarray, gb: np.ndarray, t: float) -> np.ndarray:
    return premultiplied_blend(ga, gb, t).astype(np.float32)  # the cross-fade baseline's own blend


def smooth_warp(img: np.ndarray, rng: np.random.Generator, amp_px: float, grid: int = 4) -> np.ndarray:
    """``img`` warped by a random smooth field (bicubic from a grid x grid lattice), max |d| = amp_px."""
    import cv2

    H, W = img.shape[:2]
    d = rng.standard_normal((grid, grid, 2)).astype(np.float32)
    d = cv2.resize(d, (W, H), interpolation=cv2.INTER_CUBIC)
    d *= amp_px / max(float(np.abs(d).max()), 1e-8)
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    pre = np.concatenate([img[..., :3] * img[..., 3:], img[..., 3:]], -1)
    out = cv2.remap(
        pre, xs + d[..., 0], ys + d[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    a = out[..., 3:]
    return np.concatenate([np.where(a > 0, out[..., :3] / np.maximum(a, 1e-8), 0.0), a], -1).clip(0, 1)


def sequences(
    kind: str, ga: np.ndarray, gb: np.ndarray, times: np.ndarray, rng: np.random.Generator, view_index: int
) -> np.ndarray:
    if kind == "gt-A":
        return np.stack([ga] * len(times))
    if kind == "gt-B":
        return np.stack([gb] * len(times))
    if kind == "crossfade":
        return np.stack([blend(ga, gb, float(t)) for t in times])
    if kind.startswith("warp-"):
        amp = float(kind[5:]) / 100.0 * ga.shape[1]
        sub = np.random.default_rng([view_index, 7])  # one field per view, the same at every t
        state = sub.bit_generator.state
        out = []
        for t in times:
            f = blend(ga, gb, float(t))
            if 0 < t < 1:
                sub.bit_generator.state = state
                f = smooth_warp(f, sub, amp)
            out.append(f)
        return np.stack(out)
    if kind == "offset":
        off = 0.15 * ((view_index * 0.618) % 1.0 - 0.5) * 2
        return np.stack([blend(ga, gb, float(np.clip(t + off, 0, 1)) if 0 < t < 1 else float(t)) for t in times])
    raise ValueError(kind)


def pair_value(split, pair, frames_of) -> dict[str, float]:
    views = [
        ViewData(frames_of(i, cid), None, None, split.times, split.background, pair.id, cid)
        for i, cid in enumerate(pair.cameras)
    ]
    pdata = PairData(
        pair.id, views, times=tuple(split.times), cameras=dict(pair.cameras), view_pairs=tuple(pair.view_pairs)
    )
    return tsed(pdata)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="mini")
    ap.add_argument("--kinds", default="gt-A,gt-B,crossfade,warp-1,warp-2,warp-4,offset")
    ap.add_argument("--runs", nargs="*", default=[], help="NAME=PRED_DIR")
    args = ap.parse_args()
    split = load_split(args.split, build=False)
    times = np.asarray(split.times)
    rng = np.random.default_rng(0)
    rows: dict[str, list[dict[str, float]]] = {}
    for pair in split.pairs:
        gts = {c: (read_rgba(pair.gt_source[c]), read_rgba(pair.gt_target[c])) for c in pair.cameras}
        for kind in args.kinds.split(","):
            t0 = time.perf_counter()
            v = pair_value(split, pair, lambda i, c, kind=kind, gts=gts: sequences(kind, *gts[c], times, rng, i))
            rows.setdefault(kind, []).append(v)
            print(
                f"{pair.id:14s} {kind:10s} tsed {v['tsed']:.3f}  median SED {v['tsed_sed']:.2f} px  "
                f"matches {v['tsed_matches']:.0f}  ({time.perf_counter() - t0:.2f} s)",
                flush=True,
            )
        for spec in args.runs:
            name, pred = spec.split("=", 1)
            if not (Path(pred) / pair.id).is_dir():
                print(f"{pair.id:14s} {name:10s} (not in {pred}: skipped)")
                continue

            def frames(i, c, pred=Path(pred), pair=pair):
                return np.stack([read_rgba(pred / pair.id / c / frame_name(k)) for k in range(split.K)])

            def ahead(i, c, pred=Path(pred), pair=pair):
                ks = [
                    k if k in (0, split.K - 1) or not c.endswith("b") else min(k + 1, split.K - 1)
                    for k in range(split.K)
                ]
                return np.stack([read_rgba(pred / pair.id / c / frame_name(k)) for k in ks])

            for label, fn in ((name, frames), (name + "+1", ahead)):
                v = pair_value(split, pair, fn)
                rows.setdefault(label, []).append(v)
                print(
                    f"{pair.id:14s} {label:10s} tsed {v['tsed']:.3f}  median SED {v['tsed_sed']:.2f} px  "
                    f"matches {v['tsed_matches']:.0f}",
                    flush=True,
                )
    print(f"\nmean over the pairs of {split.id} v{split.version} (of {len(split.pairs)}) each row has:")
    for kind, vals in rows.items():
        print(
            f"  {kind:10s} ({len(vals)} pairs) tsed {np.mean([v['tsed'] for v in vals]):.3f}  "
            f"median SED {np.mean([v['tsed_sed'] for v in vals]):.2f} px  "
            f"matches {np.mean([v['tsed_matches'] for v in vals]):.0f}"
        )


if __name__ == "__main__":
    main()
