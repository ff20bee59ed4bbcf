"""MSE-SSIM: hand-computed values on flat images, the cut, the cross-fade, and its direction."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics._ssim import ssim_reference
from texmorph_metrics.structure import mse_ssim, mse_ssim_from_ssims

import _metric_views as mv

C1 = 0.01**2


def _flat_ssim(a: float, b: float) -> float:
    """SSIM of two constant images (variances and covariance are zero)."""
    return (2 * a * b + C1) / (a * a + b * b + C1)


GREY_A, GREY_B = 0.2, 0.8
S_AB = (2 * 0.2 * 0.8 + C1) / (0.04 + 0.64 + C1)  # 0.32010 / 0.68010


@pytest.fixture
def flat_endpoints() -> tuple[np.ndarray, np.ndarray]:
    return mv.flat(16, (GREY_A,) * 3), mv.flat(16, (GREY_B,) * 3)


def test_constant_sequence_by_hand(flat_endpoints) -> None:
    # F[k] = GA: actual(k, A) = 1, actual(k, B) = s_AB, so each term is 2 t_k^2 (1 - s_AB)^2
    # and with K = 11, (1/K) sum t_k^2 = 3.85 / 11 = 0.35: MSE-SSIM = 0.7 (1 - s_AB)^2.
    ga, gb = flat_endpoints
    got = mse_ssim(mv.view(np.stack([ga] * 11), ga, gb))["mse_ssim"]
    assert got == pytest.approx(0.7 * (1 - S_AB) ** 2, abs=1e-6)
    assert got == pytest.approx(0.7 * (1 - 0.3201 / 0.6801) ** 2, abs=1e-6)


def test_cut_by_hand(flat_endpoints) -> None:
    # GA for t < 0.5 gives 2 t^2 (1 - s)^2 (sum of t^2 over k = 0..4 is 0.30); GB from t = 0.5 gives
    # 2 (1 - t)^2 (1 - s)^2 (sum of (1 - t)^2 over k = 5..10 is 0.55): MSE-SSIM = 2 * 0.85 / 11 (1 - s)^2.
    ga, gb = flat_endpoints
    got = mse_ssim(mv.view(mv.cut(ga, gb, 11), ga, gb))["mse_ssim"]
    assert got == pytest.approx(1.7 / 11 * (1 - S_AB) ** 2, abs=1e-6)


def test_crossfade_of_flat_images_by_hand(flat_endpoints) -> None:
    # The composited cross-fade is the constant c_k = 0.2 + 0.6 t_k, so every SSIM is a flat one.
    ga, gb = flat_endpoints
    K = 5
    expected = 0.0
    for k in range(K):
        t = k / (K - 1)
        c = GREY_A + (GREY_B - GREY_A) * t
        expected += ((1 - t) + t * S_AB - _flat_ssim(c, GREY_A)) ** 2
        expected += ((1 - t) * S_AB + t - _flat_ssim(c, GREY_B)) ** 2
    got = mse_ssim(mv.view(mv.crossfade(ga, gb, K), ga, gb))["mse_ssim"]
    assert got == pytest.approx(expected / K, abs=1e-6)


def test_textured_crossfade_against_skimage_ssims() -> None:
    frames, ga, gb = mv.clean_morph(32, 11)
    v = mv.view(mv.crossfade(ga, gb, 11), ga, gb)
    rgb = v.frames_rgb
    s_ab = ssim_reference(v.ga_rgb, v.gb_rgb)
    expected = 0.0
    for k, t in enumerate(v.times):
        expected += ((1 - t) + t * s_ab - ssim_reference(rgb[k], v.ga_rgb)) ** 2
        expected += ((1 - t) * s_ab + t - ssim_reference(rgb[k], v.gb_rgb)) ** 2
    assert mse_ssim(v)["mse_ssim"] == pytest.approx(expected / 11, abs=1e-6)


def test_formula_on_explicit_ssims() -> None:
    t = np.array([0.0, 0.5, 1.0])
    # ideal middle = 0.75 for both; actual 1.0 and 0.5: (0.0625 + 0.0625) / 3
    assert mse_ssim_from_ssims(t, np.array([1, 1, 0.5]), np.array([0.5, 0.5, 1]), 0.5) == pytest.approx(0.125 / 3)
    # following the ideal exactly scores 0
    assert mse_ssim_from_ssims(t, np.array([1, 0.75, 0.5]), np.array([0.5, 0.75, 1]), 0.5) == 0.0


def test_frozen_middle_scores_worse_than_the_clean_morph() -> None:
    frames, ga, gb = mv.clean_morph(64, 11)
    frozen = frames.copy()
    frozen[1:-1] = frames[0]
    clean = mse_ssim(mv.view(frames, ga, gb))["mse_ssim"]
    bad = mse_ssim(mv.view(frozen, ga, gb))["mse_ssim"]
    assert bad > 2 * clean


def test_paper_scale_reading_by_hand_and_on_the_cross_fade():
    """SSIM to A against 1 - t and SSIM to B against t; the values independent of the module."""
    from skimage.metrics import structural_similarity

    from texmorph_metrics.structure import mse_ssim, mse_ssim_paper_from_ssims

    t = np.array([0.0, 0.5, 1.0])
    assert mse_ssim_paper_from_ssims(t, np.array([1.0, 0.7, 0.2]), np.array([0.2, 0.4, 1.0])) == pytest.approx(
        ((0.2**2 + 0.1**2) + 0.2**2 + 0.2**2) / 3
    )
    frames, ga, gb = mv.clean_morph(48, 5)
    view = mv.view(frames, ga, gb)
    comp = view.frames_rgb

    def ss(x, y):
        return structural_similarity(
            x, y, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1
        )

    ts = np.linspace(0, 1, 5)
    expect = np.mean(
        [((1 - tk) - ss(comp[k], view.ga_rgb)) ** 2 + (tk - ss(comp[k], view.gb_rgb)) ** 2 for k, tk in enumerate(ts)]
    )
    assert mse_ssim(view)["mse_ssim_paper"] == pytest.approx(expect, rel=1e-6)
    # exact endpoints still score 2 s_AB^2 / K at the two ends alone: the floor is set by the pair
    s_ab = ss(view.ga_rgb, view.gb_rgb)
    assert mse_ssim(view)["mse_ssim_paper"] >= 2 * s_ab**2 / 5 - 1e-12
