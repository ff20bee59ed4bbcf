"""The degenerate-submission corpus: every way of gaming the table we know of, each caught.

Each submission is generated from the `test` split's export alone (what a third party
gets: the ground-truth endpoint renders at the evaluation cameras), scored with the
default table's metrics, and must be exposed by the flag or default column this file
names for it. docs/metrics.md ("How each metric can be gamed and what catches it")
lists the same corpus. The cross-fade is the honest 2D reference the relative checks
compare against; it must itself pass both validity flags (so the flags are not on for
everything), and is caught only by ghosting.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from texmorph.export import export_split
from texmorph.imageio import read_rgba, write_rgba
from texmorph.registry import registry
from texmorph.scoring import score_predictions
from texmorph.types import Split
from texmorph.validate import frame_name, validate_predictions
from texmorph_leaderboard import DEFAULT_METRICS, FLAG_MARK, table
from texmorph_leaderboard.tables import COPY_MARK, INTERMEDIATE_MARK, flags

pytestmark = pytest.mark.slow

METRICS = [m for m in DEFAULT_METRICS if m != "seconds"] + ["coverage_min", "endpoint_margin"]


def _blend(ga: np.ndarray, gb: np.ndarray, t: float) -> np.ndarray:
    """The premultiplied cross-fade of two straight-alpha images, back to straight alpha."""
    pa, pb = ga[..., :3] * ga[..., 3:], gb[..., :3] * gb[..., 3:]
    alpha = (1 - t) * ga[..., 3:] + t * gb[..., 3:]
    rgb = np.where(alpha > 0, ((1 - t) * pa + t * pb) / np.maximum(alpha, 1e-8), 0.0)
    return np.concatenate([rgb, alpha], -1)


def _blur(img: np.ndarray) -> np.ndarray:
    import cv2

    return np.clip(cv2.GaussianBlur(img.astype(np.float32), (0, 0), 2.0), 0, 1)


def _smooth_warp(img: np.ndarray, seed: int, amp_px: float) -> np.ndarray:
    """``img`` warped by a seeded random smooth displacement field (largest displacement amp_px)."""
    import cv2

    H, W = img.shape[:2]
    d = cv2.resize(
        np.random.default_rng(seed).standard_normal((4, 4, 2)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC
    )
    d *= amp_px / float(np.abs(d).max())
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    pre = np.concatenate([img[..., :3] * img[..., 3:], img[..., 3:]], -1).astype(np.float32)
    out = cv2.remap(pre, xs + d[..., 0], ys + d[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    a = out[..., 3:]
    return np.concatenate([np.where(a > 0, out[..., :3] / np.maximum(a, 1e-8), 0.0), a], -1).clip(0, 1)


def _sequence(
    kind: str, ga: np.ndarray, gb: np.ndarray, times: np.ndarray, rng: np.random.Generator, view: int = 0
) -> list:
    K = len(times)
    fade = [_blend(ga, gb, float(t)) for t in times]
    if kind in ("crossfade", "multiview-copy"):
        return fade
    if kind == "empty":
        return [ga] + [np.zeros_like(ga)] * (K - 2) + [gb]
    if kind == "frozen":
        return [ga] * K
    if kind == "cut":
        return [ga if t < 0.5 else gb for t in times]
    if kind == "noise":
        return [rng.random(ga.shape).astype(np.float32) for _ in times]
    if kind == "static-blur":
        return [_blur(_blend(ga, gb, 0.5))] * K
    if kind == "repeated":
        return [ga] + [fade[K // 2]] * (K - 2) + [gb]
    if kind == "shuffled":
        mid = list(range(1, K - 1))
        order = mid[1:] + mid[:1]  # a derangement: no intermediate frame stays at its own time
        return [ga] + [fade[k] for k in order] + [gb]
    if kind == "swapped":
        return fade[::-1]
    if kind == "per-view-warp":
        # a per-view 2D morph: every view plausible alone (the cross-fade, bent by a smooth field), but each
        # view bent by its own field, so that the views at one t no longer show one 3D object
        amp = 0.10 * ga.shape[1]
        return [f if t in (0.0, 1.0) else _smooth_warp(f, view, amp) for f, t in zip(fade, times)]
    raise ValueError(kind)


# what exposes each degenerate submission: a flag ("endpoint", "intermediate") or a default
# column with a rule against the cross-fade (factor) or a bar (absolute)
CORPUS = {
    "empty": ("intermediate", None),
    "frozen": ("endpoint", None),
    "swapped": ("endpoint", None),
    "static-blur": ("endpoint", None),
    "noise": ("endpoint", None),
    "cut": ("delta_e_max", ("x", 2.0)),  # one jump from A to B (measured 2.8x the cross-fade's worst step)
    "repeated": ("delta_e_max", ("x", 1.5)),  # A, the middle frame K - 2 times, B (measured 1.9x)
    "shuffled": ("mse_ssim", ("x", 5.0)),  # SSIM to A / B no longer follows t (measured 18x)
    "crossfade": ("ghosting", ("above", 0.1)),  # semi-transparent where the silhouettes differ
    # each view warped by its own smooth field (10 % of the width): views disagree (measured 0.33 vs 1.00)
    "per-view-warp": ("tsed", ("below-ref", 0.3)),
    # the cross-fade claimed as a multiview (3D) method: its end frames are the held-out evaluation images
    "multiview-copy": ("ground-truth", None),
}
#: Submissions that claim the multiview track (the rest are image-pair).
MULTIVIEW = ("multiview-copy",)


@pytest.fixture(scope="module")
def corpus(test_split, tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    export = Split.load(export_split(test_split, root / "export"))
    rng = np.random.default_rng(0)
    specs = registry.metric_specs(METRICS)
    results = {}
    for kind in CORPUS:
        pred = root / kind
        pred.mkdir()
        (pred / "predictions.json").write_text(
            json.dumps(
                {
                    "format": "texmorph-predictions",
                    "format_version": 1,
                    "split": export.id,
                    "times": list(export.times),
                    "track": "multiview" if kind in MULTIVIEW else "image-pair",
                    "method": {"id": kind, "name": kind, "version": "1"},
                }
            )
        )
        for pair in export.pairs:
            for v, cid in enumerate(sorted(pair.cameras)):
                ga, gb = read_rgba(pair.gt_source[cid]), read_rgba(pair.gt_target[cid])
                for k, img in enumerate(_sequence(kind, ga, gb, np.asarray(export.times), rng, v)):
                    write_rgba(pred / pair.id / cid / frame_name(k), img)
        assert validate_predictions(pred, export).ok, kind
        res = score_predictions(pred, export, specs)
        assert not res.failed, (kind, res.per_pair)
        results[kind] = {
            "format": "texmorph-results",
            "format_version": 1,
            "method": {"id": kind, "name": kind},
            "track": "multiview" if kind in MULTIVIEW else "image-pair",
            "split": {"id": export.id, "sha256": export.sha256},
            "metrics": {s.id: {"version": s.version, "higher_is_better": s.higher_is_better} for s in specs},
            "per_pair": res.per_pair,
            "aggregate": res.aggregate,
        }
    return results


@pytest.mark.parametrize("kind", sorted(CORPUS))
def test_each_degenerate_submission_is_exposed(corpus, kind):
    by, rule = CORPUS[kind]
    agg, ref = corpus[kind]["aggregate"], corpus["crossfade"]["aggregate"]
    notes = flags(corpus[kind])
    if by == "endpoint":
        assert any(n.startswith("endpoints:") for n in notes), (kind, notes, agg)
    elif by == "intermediate":
        assert any(n.startswith("intermediate frames:") for n in notes), (kind, notes, agg)
    elif by == "ground-truth":
        assert any(n.startswith("ground truth: on the multiview track") for n in notes), (kind, notes, agg)
    else:
        assert by in DEFAULT_METRICS, f"{kind} must be caught by a default column, {by!r} is not one"
        how, bar = rule
        if how == "x":
            assert agg[by] >= bar * ref[by], (kind, by, agg[by], ref[by])
        elif how == "below-ref":
            assert agg[by] <= ref[by] - bar, (kind, by, agg[by], ref[by])
        else:
            assert agg[by] > bar, (kind, by, agg[by])


def test_the_honest_reference_passes_both_flags(corpus):
    assert flags(corpus["crossfade"]) == [], corpus["crossfade"]["aggregate"]
    assert corpus["crossfade"]["aggregate"]["coverage"] == pytest.approx(1.0, abs=0.02)


def test_flags_and_marks_appear_in_the_default_table(corpus):
    md = table(list(corpus.values()), "markdown")
    rows = {line.split(" | ")[0].lstrip("| ").split(" ")[0]: line for line in md.splitlines() if line.startswith("| ")}
    assert INTERMEDIATE_MARK in rows["empty"] and FLAG_MARK not in rows["empty"]
    for kind in ("frozen", "swapped", "static-blur", "noise"):
        assert FLAG_MARK in rows[kind], rows[kind]
    assert FLAG_MARK not in rows["crossfade"] and INTERMEDIATE_MARK not in rows["crossfade"]
    assert COPY_MARK in rows["multiview-copy"] and COPY_MARK not in rows["crossfade"]
    assert "Coverage ↑" in md.splitlines()[0]
    csv = table(list(corpus.values()), "csv").splitlines()
    head = csv[0].split(",")
    empty = next(r.split(",") for r in csv[1:] if r.startswith("empty,"))
    assert empty[head.index("intermediate_flag")] == "true" and empty[head.index("endpoint_flag")] == "false"


def test_no_degenerate_submission_heads_the_default_order(corpus):
    """The default order (tables.DEFAULT_SORT: flagged rows last, then the weakest link of ghosting and
    ΔE max) puts the honest reference first; a single column would not: each is won by a submission
    that carries no mark (docs/leaderboard.md, "Order")."""
    from texmorph_leaderboard.tables import DEFAULT_SORT

    assert DEFAULT_SORT == ("ghosting", "delta_e_max")
    md = table(list(corpus.values()), "markdown")
    order = [ln.split(" | ")[0].lstrip("| ").split(" ")[0] for ln in md.splitlines()[2:] if ln.startswith("| ")]
    assert order[0] == "crossfade", order
    assert set(order[-6:]) == {k for k, v in corpus.items() if flags(v)}  # the marked rows last
    unflagged = {k: v["aggregate"] for k, v in corpus.items() if not flags(v)}
    specs = {s.id: s for s in registry.metric_specs(METRICS)}

    def winner(mid: str) -> str:
        sign = -1 if specs[mid].higher_is_better else 1
        return min(unflagged, key=lambda k: sign * unflagged[k][mid])

    assert winner("mse_ssim") == "crossfade" and winner("delta_e_max") == "crossfade"  # the blend
    assert winner("ghosting") == "cut" and winner("delta_e") == "cut"  # the cut
    assert winner("mse_ssim_paper") == "per-view-warp"  # frames unlike both endpoints
