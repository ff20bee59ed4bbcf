"""Endpoint fidelity: PSNR, SSIM and DeltaE of the endpoint frames, worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics.fidelity import PSNR_CAP_DB, endpoints, psnr

import _metric_views as mv

C1 = 0.01**2


def test_psnr_by_hand() -> None:
    a = np.full((4, 4, 3), 0.2)
    assert psnr(a, a + 0.1) == pytest.approx(20.0)  # MSE 0.01
    assert psnr(a, a + 0.01) == pytest.approx(40.0)
    assert psnr(a, a) == PSNR_CAP_DB == 100.0  # identical images: capped, not inf
    b = a.copy()
    b[0, 0, 0] += 0.4  # MSE = 0.16 / 48
    assert psnr(a, b) == pytest.approx(10 * np.log10(48 / 0.16))


def test_endpoints_by_hand() -> None:
    # GA: grey of L* 50; F[0]: grey of L* 60; F[K-1] = GB exactly
    v50, v60 = mv.grey_of_lightness(50), mv.grey_of_lightness(60)
    ga, f0 = mv.flat(16, (v50,) * 3), mv.flat(16, (v60,) * 3)
    gb = mv.disc(16, 8, 8, 6)
    frames = np.stack([f0, gb, gb])
    got = endpoints(mv.view(frames, ga, gb))
    assert got["endpoint_psnr"] == pytest.approx((-20 * np.log10(v60 - v50) + 100.0) / 2, abs=1e-4)
    ssim_flat = (2 * v50 * v60 + C1) / (v50**2 + v60**2 + C1)
    assert got["endpoint_ssim"] == pytest.approx((ssim_flat + 1.0) / 2, abs=1e-6)
    assert got["endpoint_delta_e"] == pytest.approx((10.0 + 0.0) / 2, abs=1e-3)


def test_endpoints_use_the_composite_over_the_background() -> None:
    ga = mv.patch(16, (0.0, 0.0, 0.0), 4, 12)
    shown_only_by_alpha = ga.copy()
    shown_only_by_alpha[..., :3] = 0.0  # rgb differs only where alpha = 0: invisible
    got = endpoints(mv.view(np.stack([shown_only_by_alpha, ga]), ga, ga))
    assert got == {"endpoint_psnr": 100.0, "endpoint_ssim": pytest.approx(1.0), "endpoint_delta_e": 0.0}


def test_wrong_endpoints_score_worse() -> None:
    frames, ga, gb = mv.clean_morph(32, 11)
    good = endpoints(mv.view(frames, ga, gb))
    bad = endpoints(mv.view(frames[::-1], ga, gb))
    assert bad["endpoint_psnr"] < good["endpoint_psnr"] - 20
    assert bad["endpoint_ssim"] < good["endpoint_ssim"] - 0.1
    assert bad["endpoint_delta_e"] > good["endpoint_delta_e"] + 5


def test_psnr_cap_applies_at_mse_1e_10_and_not_above() -> None:
    """PSNR = min(100, 10 log10(1 / MSE)); MSE <= 1e-10 reports 100 (docs/metrics.md)."""
    a = np.zeros((10, 10, 3))
    for mse, expect in ((5e-10, 10 * np.log10(1 / 5e-10)), (5e-11, 100.0), (2e-9, 10 * np.log10(1 / 2e-9))):
        b = np.full((10, 10, 3), np.sqrt(mse))
        assert psnr(a, b) == pytest.approx(expect, abs=1e-6), mse
    assert 93.0 < psnr(a, np.full((10, 10, 3), np.sqrt(5e-10))) < 93.1


def test_the_target_endpoint_is_the_last_frame() -> None:
    frames, ga, gb = mv.clean_morph(32, 5)
    frames = mv.crossfade(ga, gb, 5)  # exact GA at k = 0 and exact GB at k = K - 1 only
    out = endpoints(mv.view(frames, ga, gb))
    assert out["endpoint_psnr"] == pytest.approx(100.0, abs=1e-9)
    assert out["endpoint_ssim"] == pytest.approx(1.0, abs=1e-9)
    assert out["endpoint_delta_e"] == pytest.approx(0.0, abs=1e-6)
