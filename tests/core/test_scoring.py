"""Scoring: per-pair = mean over cameras, macro mean over pairs, views without ground truth."""

import shutil

import numpy as np
import pytest

from texmorph.registry import registry
from texmorph.scoring import load_view, score_predictions
from texmorph.types import Split
from test_validate import write_valid_predictions


def test_pair_is_the_camera_mean_and_benchmark_the_pair_mean(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    specs = registry.metric_specs(["mse_ssim", "ei", "endpoint_psnr"])
    res = score_predictions(pred, tiny_split, specs)
    fns = {s.id: s.load() for s in specs}
    for pair in tiny_split.pairs:
        per_cam = [fns["mse_ssim"](load_view(pred, tiny_split, pair, c, None))["mse_ssim"] for c in pair.cameras]
        assert res.per_pair[pair.id]["mse_ssim"] == pytest.approx(np.mean(per_cam), rel=1e-12)
    assert res.aggregate["ei"] == pytest.approx(np.mean([v["ei"] for v in res.per_pair.values()]))
    assert set(res.aggregate_by["kind"]) == {"synthetic"}


def test_views_scored_in_threads_give_the_serial_values(tiny_split, tmp_path, monkeypatch):
    from texmorph.errors import TexmorphError
    from texmorph.scoring import score_pair, score_threads

    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    specs = registry.metric_specs()
    pair = tiny_split.pairs[0]
    monkeypatch.setenv("TEXMORPH_SCORE_THREADS", "1")
    serial = score_pair(pred, tiny_split, pair, specs)
    monkeypatch.setenv("TEXMORPH_SCORE_THREADS", "3")
    assert score_threads() == 3
    assert score_pair(pred, tiny_split, pair, specs) == serial  # exactly: same order of the camera mean
    for bad in ("0", "two"):
        monkeypatch.setenv("TEXMORPH_SCORE_THREADS", bad)
        with pytest.raises(TexmorphError, match=f"TEXMORPH_SCORE_THREADS must be a positive integer, got '{bad}'"):
            score_threads()


def test_views_without_ground_truth_score_only_what_they_can(tiny_split_dir, tmp_path):
    """Like a phone pair: ring-00 has GT of A only, ring-01 none at all."""
    root = tmp_path / "split"
    shutil.copytree(tiny_split_dir, root)
    for pair in ("disc-square", "square-disc"):
        (root / pair / "eval" / "target" / "ring-00.png").unlink()
        (root / pair / "eval" / "source" / "ring-01.png").unlink()
        (root / pair / "eval" / "target" / "ring-01.png").unlink()
    split = Split.load(root)
    assert list(split.pairs[0].gt_source) == ["ring-00"] and not split.pairs[0].gt_target
    pred = write_valid_predictions(split, tmp_path / "pred")
    specs = registry.metric_specs(["mse_ssim", "ghosting", "ei", "delta_e", "endpoint_psnr"])
    res = score_predictions(pred, split, specs)
    vals = res.per_pair["disc-square"]
    assert "mse_ssim" not in vals and "ghosting" not in vals  # need both endpoints at a view
    assert {"ei", "delta_e", "endpoint_psnr"} <= set(vals)
    # endpoint PSNR from the one view that has GA: F[0] (flat grey 0.5) against GA
    view = load_view(pred, split, split.pair("disc-square"), "ring-00", None)
    comp_f = view.frames_rgb[0]
    mse = np.mean((comp_f - view.ga_rgb) ** 2)
    assert vals["endpoint_psnr"] == pytest.approx(10 * np.log10(1 / mse), rel=1e-9)
    # and the ei value is the mean over both cameras (frames-only metric)
    ei = registry.metric("ei").load()
    assert vals["ei"] == pytest.approx(
        np.mean([ei(load_view(pred, split, split.pair("disc-square"), c, None))["ei"] for c in ("ring-00", "ring-01")])
    )


def test_min_aggregation_takes_the_worst_camera_and_pair(tiny_split, tmp_path):
    """coverage_min must hold everywhere: one empty frame at one camera of one pair is the figure."""
    from texmorph.imageio import read_rgba, write_rgba

    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    for pair in tiny_split.pairs:  # a solid cross-fade-free morph: A's image, then B's
        for cid in pair.cameras:
            for k in range(tiny_split.K):
                src = pair.gt_source[cid] if tiny_split.times[k] < 0.5 else pair.gt_target[cid]
                write_rgba(pred / pair.id / cid / f"{k:03d}.png", read_rgba(src))
    specs = registry.metric_specs(["coverage", "coverage_min"])
    before = score_predictions(pred, tiny_split, specs)
    assert before.aggregate["coverage_min"] > 0.5
    pair, cid = tiny_split.pairs[1], list(tiny_split.pairs[1].cameras)[0]
    write_rgba(pred / pair.id / cid / "002.png", np.zeros((*tiny_split.resolution[::-1], 4), np.float32))
    after = score_predictions(pred, tiny_split, specs)
    assert after.per_pair[pair.id]["coverage_min"] == 0.0 and after.aggregate["coverage_min"] == 0.0
    assert after.per_pair[tiny_split.pairs[0].id] == before.per_pair[tiny_split.pairs[0].id]
    assert 0.0 < after.aggregate["coverage"] < before.aggregate["coverage"]  # the mean moves, the min says it


def test_library_threads_limits_blas_and_opencv_inside_and_restores_them():
    import cv2
    from threadpoolctl import threadpool_info

    from texmorph.scoring import library_threads

    cv2.setNumThreads(2)
    blas_before = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    assert blas_before, threadpool_info()  # NumPy's OpenBLAS is loaded, so the check below is not vacuous
    with library_threads(1):
        assert cv2.getNumThreads() == 1
        assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")
    assert cv2.getNumThreads() == 2
    assert [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"] == blas_before


def test_aggregate_by_splits_the_means_only_where_there_is_more_than_one_bucket(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    specs = registry.metric_specs(["ei"])
    res = score_predictions(pred, tiny_split, specs)
    pairs = tiny_split.pairs
    fields = {
        "kind": lambda p: p.kind,
        "group": lambda p: p.group,
        "category": lambda p: f"{p.category[0]}->{p.category[1]}",
    }
    for name, key in fields.items():
        buckets = {}
        for p in pairs:
            buckets.setdefault(key(p) or "-", []).append(res.per_pair[p.id]["ei"])
        if name != "kind" and len(buckets) == 1:
            assert name not in res.aggregate_by, (name, buckets)  # one bucket says nothing the mean does not
            continue
        assert set(res.aggregate_by[name]) == set(buckets)
        for b, vals in buckets.items():
            assert res.aggregate_by[name][b]["ei"] == pytest.approx(np.mean(vals), rel=1e-12)


def test_the_score_cache_returns_values_only_for_the_same_key(tiny_split, tmp_path):
    from texmorph.scoring import ScoreCache

    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    specs = registry.metric_specs(["ei"])
    cache = ScoreCache(tmp_path / ".scores")
    pid = tiny_split.pairs[0].id
    key = cache.key(pred / pid, tiny_split, specs, None, None)
    assert cache.get(pid, key) is None
    cache.put(pid, key, {"ei": 1.5})
    assert cache.get(pid, key) == {"ei": 1.5}
    # another metric version or other frames give another key: the stored values are not theirs
    other = cache.key(pred / pid, tiny_split, registry.metric_specs(["ei", "ghosting"]), None, None)
    assert other != key and cache.get(pid, other) is None
    frame = next((pred / pid).rglob("*.png"))
    frame.write_bytes(frame.read_bytes() + b"\0")
    changed = cache.key(pred / pid, tiny_split, specs, None, None)
    assert changed != key and cache.get(pid, changed) is None
