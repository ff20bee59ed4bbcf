"""Saving frames and ground truth as 8-bit PNG and reading them back moves scores only a little."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from texmorph_metrics.colour import delta_e
from texmorph_metrics.detail import detail_retention
from texmorph_metrics.edges import ei
from texmorph_metrics.fidelity import endpoints
from texmorph_metrics.floaters import floaters
from texmorph_metrics.ghosting import ghosting
from texmorph_metrics.structure import mse_ssim, mse_ssim_fg

import _metric_views as mv

#: Largest change allowed from 8-bit rounding (half a level, 0.002, per channel), per metric.
TOLERANCE = {
    "mse_ssim": 1e-3,
    "mse_ssim_paper": 1e-3,
    "ssim_ab": 1e-3,
    # the foreground is alpha > 0.5: a cross-fade's alpha of exactly 0.5 is 128/255 once rounded, and
    # its pixels join the foreground
    "mse_ssim_paper_fg": 2e-3,
    "ssim_ab_fg": 1e-3,
    "delta_e": 0.1,
    "delta_e_max": 0.5,
    "delta_e_2000": 0.1,
    "delta_e_unmatched": 0.01,
    "ei": 0.2,
    "ei_silhouette": 0.2,
    "endpoint_psnr": 0.5,
    "endpoint_ssim": 1e-3,
    "endpoint_delta_e": 0.1,
    "ghosting": 0.01,
    "detail_retention": 0.02,
    "detail_retention_min": 0.03,
    "floater_excess": 0.005,
    "floater_excess_max": 0.01,
}


def scores(frames: np.ndarray, ga: np.ndarray, gb: np.ndarray) -> dict[str, float]:
    view = mv.view(frames, ga, gb)
    out: dict[str, float] = {}
    for fn in (mse_ssim, mse_ssim_fg, delta_e, ei, endpoints, ghosting, detail_retention, floaters):
        out.update(fn(view))
    return out


def _sequences() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    frames, ga, gb = mv.clean_morph(64, 11)
    # K = 9 keeps the cross-fade's alphas (multiples of 1/8) off the ghosting thresholds 0.1 and 0.9,
    # which float alphas of an 11-frame cross-fade hit exactly (8-bit alphas never do: see docs).
    return {
        "clean": (frames, ga, gb),
        "cut": (mv.cut(ga, gb, 11), ga, gb),
        "crossfade": (mv.crossfade(ga, gb, 9), ga, gb),
        "reversed": (frames[::-1], ga, gb),
    }


@pytest.mark.parametrize("name", ["clean", "cut", "crossfade", "reversed"])
def test_png_roundtrip_changes_scores_within_rounding(name: str, tmp_path: Path) -> None:
    frames, ga, gb = _sequences()[name]
    before = scores(frames, ga, gb)
    after = scores(
        mv.png_roundtrip(frames, tmp_path, "f"),
        mv.png_roundtrip(ga, tmp_path, "ga"),
        mv.png_roundtrip(gb, tmp_path, "gb"),
    )
    assert set(before) == set(TOLERANCE)
    for key, tol in TOLERANCE.items():
        assert abs(after[key] - before[key]) <= tol, f"{name}: {key} {before[key]} -> {after[key]} (tol {tol})"
