"""The per-frame curves the site plots are the terms of the documented numbers."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from texmorph_metrics.colour import delta_e, delta_e_series
from texmorph_metrics.detail import detail_retention, detail_retention_series
from texmorph_metrics.floaters import floaters, floaters_series
from texmorph_metrics.ghosting import ghosting, ghosting_series
from texmorph_metrics.structure import mse_ssim, ssim_series

import _metric_views as mv


def _ss(x, y):
    return structural_similarity(
        x, y, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1
    )


@pytest.mark.parametrize("kind", ["clean", "crossfade"])
def test_ssim_series_and_its_ideal_lines_by_hand(kind):
    frames, ga, gb = mv.clean_morph(48, 5)
    if kind == "crossfade":
        frames = mv.crossfade(ga, gb, 5)
    view = mv.view(frames, ga, gb)
    ser = ssim_series(view)
    t = np.linspace(0, 1, 5)
    s_ab = _ss(view.ga_rgb, view.gb_rgb)
    np.testing.assert_allclose(ser["ssim_to_a"]["ideal"], (1 - t) + t * s_ab, atol=1e-6)
    np.testing.assert_allclose(ser["ssim_to_b"]["ideal"], (1 - t) * s_ab + t, atol=1e-6)
    np.testing.assert_allclose(ser["ssim_to_a"]["y"], [_ss(f, view.ga_rgb) for f in view.frames_rgb], atol=1e-6)
    np.testing.assert_allclose(ser["ssim_to_b"]["y"], [_ss(f, view.gb_rgb) for f in view.frames_rgb], atol=1e-6)
    np.testing.assert_allclose(ser["ssim_to_a"]["x"], t)
    # MSE-SSIM is the mean over k of the two squared gaps of these curves
    gap = (
        np.subtract(ser["ssim_to_a"]["y"], ser["ssim_to_a"]["ideal"]) ** 2
        + np.subtract(ser["ssim_to_b"]["y"], ser["ssim_to_b"]["ideal"]) ** 2
    )
    assert mse_ssim(view)["mse_ssim"] == pytest.approx(gap.mean(), rel=1e-9)


def test_delta_e_and_ghosting_series_are_the_terms_of_their_numbers():
    frames, ga, gb = mv.clean_morph(48, 5)
    for fr in (frames, mv.crossfade(ga, gb, 5), mv.cut(ga, gb, 5)):
        view = mv.view(fr, ga, gb)
        de, s = delta_e(view), delta_e_series(view)["delta_e_steps"]
        assert len(s["y"]) == 4 and s["x"] == pytest.approx([0.125, 0.375, 0.625, 0.875])
        assert np.mean(s["y"]) == pytest.approx(de["delta_e"]) and max(s["y"]) == pytest.approx(de["delta_e_max"])
        g = ghosting_series(view)["ghosting_per_t"]
        assert g["x"] == pytest.approx([0.25, 0.5, 0.75])
        assert np.mean(g["y"]) == pytest.approx(ghosting(view)["ghosting"])


def test_detail_and_floater_series_are_the_terms_of_their_numbers():
    frames, ga, gb = mv.clean_morph(48, 5)
    for fr in (frames, mv.crossfade(ga, gb, 5), mv.cut(ga, gb, 5)):
        view = mv.view(fr, ga, gb)
        d, s = detail_retention(view), detail_retention_series(view)["detail_retention_per_t"]
        assert s["x"] == pytest.approx([0, 0.25, 0.5, 0.75, 1]) and s["ideal"] == [1.0] * 5
        assert np.mean(s["y"]) == pytest.approx(d["detail_retention"]) and min(s["y"]) == d["detail_retention_min"]
        f, e = floaters(view), floaters_series(view)["floater_excess_per_t"]
        assert np.mean(e["y"]) == pytest.approx(f["floater_excess"]) and max(e["y"]) == f["floater_excess_max"]
