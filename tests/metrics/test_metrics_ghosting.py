"""Ghosting: values worked out by hand on 4x4 alpha masks, and direction."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics.ghosting import ghosting, semi_transparent_fraction

import _metric_views as mv


def rgba(alpha: list[list[float]]) -> np.ndarray:
    a = np.asarray(alpha, dtype=np.float32)
    img = np.full(a.shape + (4,), 0.5, dtype=np.float32)
    img[..., 3] = a
    return img


# g = #(0.1 < a < 0.9) / #(a > 0.02)
GA = rgba([[1, 1, 1, 1], [1, 1, 1, 1], [0.5, 0.5, 0, 0], [0, 0, 0, 0]])  # 2 / 10 = 0.2
GB = rgba([[1] * 4] * 4)  # 0 / 16 = 0
F_ZERO = rgba([[1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.01]])  # 0 / 4 = 0 (0.01 is invisible)
F_THIRD = rgba([[1, 1, 1, 1], [1, 1, 1, 1], [0.5, 0.5, 0.5, 0.5], [0.01, 0.01, 0.01, 0.01]])  # 4 / 12
F_HALF = rgba([[1, 1, 1, 1], [0.2, 0.2, 0.8, 0.8], [0, 0, 0, 0], [0, 0, 0, 0]])  # 4 / 8


def test_semi_transparent_fraction_by_hand() -> None:
    assert semi_transparent_fraction(GA[..., 3]) == pytest.approx(0.2)
    assert semi_transparent_fraction(GB[..., 3]) == 0.0
    assert semi_transparent_fraction(F_ZERO[..., 3]) == 0.0
    assert semi_transparent_fraction(F_THIRD[..., 3]) == pytest.approx(1 / 3)
    assert semi_transparent_fraction(F_HALF[..., 3]) == pytest.approx(0.5)
    assert semi_transparent_fraction(np.zeros((4, 4))) == 0.0
    # the bounds are strict: 0.1 and 0.9 are not semi-transparent, 0.02 is not visible
    assert semi_transparent_fraction(np.array([[0.1, 0.9, 0.02, 1.0]])) == 0.0


def test_ghosting_by_hand() -> None:
    # t = 0, .25, .5, .75, 1; baseline (1 - t) 0.2 + t 0 = 0.15, 0.10, 0.05 for the three middle frames
    # excess: max(0, 0 - 0.15) = 0, 1/3 - 0.10, 0.5 - 0.05: ghosting = (0 + 0.23333 + 0.45) / 3
    frames = np.stack([GA, F_ZERO, F_THIRD, F_HALF, GB])
    assert ghosting(mv.view(frames, GA, GB))["ghosting"] == pytest.approx((0 + (1 / 3 - 0.1) + 0.45) / 3)
    assert ghosting(mv.view(frames, GA, GB))["ghosting"] == pytest.approx(0.227778, abs=1e-6)
    # the endpoints frames themselves are not intermediate: changing them changes nothing
    other = frames.copy()
    other[0], other[-1] = F_HALF, F_HALF
    assert ghosting(mv.view(other, GA, GB))["ghosting"] == pytest.approx(0.227778, abs=1e-6)


def test_cut_and_constant_sequences_by_hand() -> None:
    # cut with K = 3: the middle frame (t = 0.5) is GB: max(0, 0 - 0.1) = 0
    assert ghosting(mv.view(mv.cut(GA, GB, 3), GA, GB))["ghosting"] == 0.0
    # constant GA with K = 3: max(0, 0.2 - 0.1) = 0.1
    assert ghosting(mv.view(np.stack([GA] * 3), GA, GB))["ghosting"] == pytest.approx(0.1)
    # K = 2 has no intermediate frame
    assert ghosting(mv.view(np.stack([GA, GB]), GA, GB))["ghosting"] == 0.0


def test_crossfade_ghosts_and_a_solid_morph_does_not() -> None:
    frames, ga, gb = mv.clean_morph(64, 11)
    solid = ghosting(mv.view(frames, ga, gb))["ghosting"]
    faded = ghosting(mv.view(mv.crossfade(ga, gb, 11), ga, gb))["ghosting"]
    assert solid < 0.01
    assert faded > 0.3


def test_semi_transparent_holes_score_worse() -> None:
    frames, ga, gb = mv.clean_morph(64, 11)
    holed = frames.copy()
    holed[1:-1, 20:40, 20:40, 3] *= 0.5
    assert ghosting(mv.view(holed, ga, gb))["ghosting"] > ghosting(mv.view(frames, ga, gb))["ghosting"] + 0.05


def test_the_three_alpha_bounds_are_strict_and_exact_on_float_input():
    """g = #(0.1 < alpha < 0.9) / #(alpha > 0.02), strict inequalities at the documented values."""
    from texmorph_metrics.ghosting import semi_transparent_fraction as g

    # 0.021 is visible, 0.02 is not; 0.105 is semi-transparent, 0.1 is not; 0.895 is, 0.9 is not
    a = np.array([[0.021, 0.02, 0.105, 0.1], [0.895, 0.9, 1.0, 0.0]])
    assert g(a) == pytest.approx(2 / 6)  # visible: 0.021, 0.105, 0.1, 0.895, 0.9, 1.0; semi: 0.105, 0.895
    assert g(np.array([[0.0205, 0.5]])) == pytest.approx(1 / 2)  # 0.0205 > 0.02 is visible
