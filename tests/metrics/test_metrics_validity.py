"""Validity metrics (coverage, endpoint_margin) against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics.fidelity import psnr
from texmorph_metrics.validity import coverage, endpoint_margin

import _metric_views as mv


def _squares(K: int = 5):
    # A: a 4x4 square (16 px), B: an 8x8 square (64 px) on a 16 px canvas
    return mv.patch(16, (0.8, 0.2, 0.2), 6, 10), mv.patch(16, (0.2, 0.2, 0.8), 4, 12)


def test_coverage_by_hand():
    ga, gb = _squares()
    # t = 0.25, 0.5, 0.75: expected areas 28, 40, 52 px
    frames = np.stack([ga, mv.patch(16, (0.5,) * 3, 2, 9), np.zeros_like(ga), mv.flat(16, (0.5,) * 3), gb])
    out = coverage(mv.view(frames, ga, gb))
    c = [min(49 / 28, 28 / 49), 0.0, min(256 / 52, 52 / 256)]
    assert out["coverage"] == pytest.approx(np.mean(c), abs=1e-12)
    assert out["coverage_min"] == 0.0


def test_coverage_of_a_cross_fade_is_one_and_soft_alpha_counts_by_its_value():
    ga, gb = _squares()
    assert coverage(mv.view(mv.crossfade(ga, gb, 5), ga, gb)) == pytest.approx(
        {"coverage": 1.0, "coverage_min": 1.0}, abs=1e-6
    )
    half = gb.copy()
    half[..., 3] *= 0.5  # 32 px of coverage at every t
    frames = np.stack([ga, half, half, half, gb])
    expect = [min(32 / a, a / 32) for a in (28, 40, 52)]
    assert coverage(mv.view(frames, ga, gb))["coverage"] == pytest.approx(np.mean(expect), abs=1e-6)


def test_endpoint_margin_by_hand_and_its_sign_for_frozen_and_swapped():
    ga, gb = mv.flat(8, (0.2, 0.2, 0.2)), mv.flat(8, (0.6, 0.6, 0.6))
    near_a = mv.flat(8, (0.25, 0.25, 0.25))
    frames = np.stack([near_a, ga, gb])  # the margin reads the last frame, not the one before
    m0 = psnr(near_a[..., :3], ga[..., :3]) - psnr(near_a[..., :3], gb[..., :3])
    assert endpoint_margin(mv.view(frames, ga, gb))["endpoint_margin"] == pytest.approx(m0, abs=1e-9)
    assert m0 == pytest.approx(20 * np.log10(0.35 / 0.05), abs=1e-5)  # float32 images; m1 = 100 - PSNR(B, A)
    frozen = np.stack([ga, ga, ga])
    assert endpoint_margin(mv.view(frozen, ga, gb))["endpoint_margin"] == pytest.approx(
        psnr(ga[..., :3], gb[..., :3]) - 100.0
    )
    static = np.stack([near_a] * 3)  # one image at both ends: m1 = -m0, so the margin is never positive
    assert endpoint_margin(mv.view(static, ga, gb))["endpoint_margin"] == pytest.approx(-m0)


def test_coverage_edge_cases_empty_endpoints_and_a_single_intermediate_frame():
    empty = np.zeros((8, 8, 4), np.float32)
    ga, gb = _squares()
    # both endpoints empty: an empty frame is as expected (1), any covered pixel is not (0)
    assert coverage(mv.view(np.stack([empty, empty, empty]), empty, empty))["coverage"] == 1.0
    some = empty.copy()
    some[2, 2, 3] = 0.05  # a faint pixel is covered area too
    assert coverage(mv.view(np.stack([empty, some, empty]), empty, empty))["coverage"] == 0.0
    # K = 3: the one intermediate frame counts; K = 2: there is none
    assert coverage(mv.view(np.stack([ga, np.zeros_like(ga), gb]), ga, gb)) == {"coverage": 0.0, "coverage_min": 0.0}
    assert coverage(mv.view(np.stack([ga, gb]), ga, gb)) == {"coverage": 1.0, "coverage_min": 1.0}


def test_coverage_of_tiny_areas_and_a_frame_at_5_percent():
    ga, gb = _squares()
    # a frame covering 5 % of the expected area scores 0.05, not 0
    faint = np.zeros_like(ga)
    faint[..., 3] = 0.05 * 28 / (16 * 16)  # 5 % of the 28 px expected at t = 0.25, spread over the image
    out = coverage(mv.view(np.stack([ga, faint, gb]), ga, gb))  # K = 3: t = 0.5, expected 40 px
    assert out["coverage"] == pytest.approx(0.05 * 28 / 40, rel=1e-5)
    # sub-pixel areas are areas: endpoints of 0.05 px and a frame of 0.05 px agree (1)
    dot_a, dot_b = np.zeros((8, 8, 4), np.float32), np.zeros((8, 8, 4), np.float32)
    dot_a[1, 1, 3] = dot_b[6, 6, 3] = 0.05
    mid = np.zeros((8, 8, 4), np.float32)
    mid[3, 3, 3] = 0.05
    assert coverage(mv.view(np.stack([dot_a, mid, dot_b]), dot_a, dot_b))["coverage"] == pytest.approx(1.0, abs=1e-6)
