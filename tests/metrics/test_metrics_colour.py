"""Delta-E: Lab against a hand-coded conversion, hand-computed sequences, flow matching, direction."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph.errors import TexmorphError
from texmorph.metric import ViewData
from texmorph_metrics._common import srgb_to_lab
from texmorph_metrics.colour import delta_e, flow_matches

import _metric_views as mv

# IEC 61966-2-1 sRGB -> XYZ matrix and the D65 white of the CIE 1931 2 degree observer (xy).
M_SRGB = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
D65_XY = (0.3127, 0.3290)


def lab_by_hand(rgb: np.ndarray) -> np.ndarray:
    """sRGB [..., 3] -> CIELAB, written out from the standards (independent of colour-science)."""
    c = np.asarray(rgb, dtype=np.float64)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ M_SRGB.T
    x, y = D65_XY
    white = np.array([x / y, 1.0, (1 - x - y) / y])
    t = xyz / white
    d = 6 / 29
    f = np.where(t > d**3, np.cbrt(t), t / (3 * d * d) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


def ciede2000_lightness_only(L1: float, L2: float) -> float:
    """CIEDE2000 of two neutral colours: only the lightness term, |dL| / S_L."""
    Lm = (L1 + L2) / 2
    S_L = 1 + 0.015 * (Lm - 50) ** 2 / np.sqrt(20 + (Lm - 50) ** 2)
    return abs(L2 - L1) / S_L


def grey_patch_sequence(lightness: list[float], size: int = 32) -> np.ndarray:
    return np.stack([mv.patch(size, (mv.grey_of_lightness(L),) * 3, 8, 24) for L in lightness])


def test_lab_matches_the_hand_coded_conversion() -> None:
    rng = np.random.default_rng(20261215)  # fixed: a failure reproduces
    rgb = np.concatenate([rng.random((500, 3)), np.eye(3), [[0, 0, 0], [1, 1, 1], [0.04, 0.04, 0.04]]])
    np.testing.assert_allclose(srgb_to_lab(rgb), lab_by_hand(rgb), atol=1e-6)
    assert srgb_to_lab(np.ones(3))[0] == pytest.approx(100.0, abs=1e-6)
    assert lab_by_hand(np.full(3, mv.grey_of_lightness(50)))[0] == pytest.approx(50.0, abs=1e-9)


def test_constant_sequence_scores_zero() -> None:
    frames, ga, gb = mv.clean_morph(32, 11)
    got = delta_e(mv.view(np.stack([frames[4]] * 11), ga, gb))
    assert got == {"delta_e": 0.0, "delta_e_max": 0.0, "delta_e_2000": 0.0, "delta_e_unmatched": 0.0}


def test_known_lightness_jumps_on_a_flat_patch() -> None:
    # Neutral greys differ only in L* (|a*|, |b*| < 0.01 from the rounded sRGB matrix), so every
    # flow-matched pixel of step k has DeltaE76 = |L[k+1] - L[k]| whatever the flow does inside the patch.
    L = [50.0, 52.0, 56.0, 62.0, 70.0]  # steps 2, 4, 6, 8
    frames = grey_patch_sequence(L)
    got = delta_e(mv.view(frames, frames[0], frames[-1]))
    assert got["delta_e"] == pytest.approx((2 + 4 + 6 + 8) / 4, abs=2e-3)
    assert got["delta_e_max"] == pytest.approx(8.0, abs=2e-3)
    de00 = np.mean([ciede2000_lightness_only(a, b) for a, b in zip(L[:-1], L[1:])])
    assert got["delta_e_2000"] == pytest.approx(de00, abs=2e-3)
    # mean lightness 51, 54, 59, 66 -> S_L = 1.0033, 1.0400, 1.1209, 1.2311
    assert de00 == pytest.approx(np.mean([2 / 1.0033, 4 / 1.04, 6 / 1.1209, 8 / 1.2311]), abs=1e-3)
    assert got["delta_e_unmatched"] < 0.25


def test_steps_without_matches_count_zero_and_unmatched_is_a_pixel_fraction() -> None:
    empty = np.zeros((32, 32, 4), dtype=np.float32)
    grey = grey_patch_sequence([50.0])[0]  # 16 x 16 = 256 foreground pixels
    # step 0: F[0] has no foreground (nothing to match, nothing counted);
    # step 1: 256 foreground pixels, none can land in the empty F[2].
    got = delta_e(mv.view(np.stack([empty, grey, empty]), empty, empty))
    assert got == {"delta_e": 0.0, "delta_e_max": 0.0, "delta_e_2000": 0.0, "delta_e_unmatched": 1.0}
    # no foreground at all: everything is 0
    got = delta_e(mv.view(np.stack([empty] * 3), empty, empty))
    assert got == {"delta_e": 0.0, "delta_e_max": 0.0, "delta_e_2000": 0.0, "delta_e_unmatched": 0.0}
    # L 50 -> 60 -> empty: step 0 is 10, step 1 has no match: mean 5, max 10, unmatched >= 1/2
    frames = np.concatenate([grey_patch_sequence([50.0, 60.0]), empty[None]])
    got = delta_e(mv.view(frames, frames[0], empty))
    assert got["delta_e"] == pytest.approx(5.0, abs=1e-3)
    assert got["delta_e_max"] == pytest.approx(10.0, abs=2e-3)
    assert 0.5 <= got["delta_e_unmatched"] < 0.6


def test_flow_matches_rounds_and_rejects_targets_outside_or_in_background() -> None:
    H, W = 3, 4
    flow = np.zeros((H, W, 2), dtype=np.float32)
    src = np.zeros((H, W), dtype=bool)
    dst = np.ones((H, W), dtype=bool)
    src[0, 0] = src[1, 1] = src[2, 3] = src[0, 2] = True
    flow[0, 0] = (1.4, 1.6)  # x +1, y +2 -> (2, 1)
    flow[1, 1] = (0.5, -0.5)  # rint to even: x +0, y -0 -> (1, 1), in the background of dst below
    flow[2, 3] = (1.0, 0.0)  # -> column 4: outside
    flow[0, 2] = (-2.0, 0.0)  # -> (0, 0)
    dst[1, 1] = False
    p, q = flow_matches(flow, src, dst)
    assert sorted(map(tuple, p)) == [(0, 0), (0, 2)]
    assert dict(zip(map(tuple, p), map(tuple, q))) == {(0, 0): (2, 1), (0, 2): (0, 0)}


def test_colour_noise_scores_worse_than_the_clean_morph() -> None:
    frames, ga, gb = mv.clean_morph(64, 11)
    rng = np.random.default_rng(1)
    noisy = frames.copy()
    noisy[..., :3] = np.clip(noisy[..., :3] + rng.normal(0, 0.05, noisy[..., :3].shape), 0, 1)
    clean = delta_e(mv.view(frames, ga, gb))
    bad = delta_e(mv.view(noisy, ga, gb))
    for key in ("delta_e", "delta_e_max", "delta_e_2000"):
        assert bad[key] > clean[key] + 1.0, key


def test_frames_too_small_for_dis_are_refused() -> None:
    tiny = np.zeros((2, 8, 8, 4), dtype=np.float32)
    with pytest.raises(TexmorphError, match="8x8"):
        delta_e(mv.view(tiny, tiny[0], tiny[0]))


def test_scores_repeat_exactly() -> None:
    frames, ga, gb = mv.clean_morph(64, 11)
    assert delta_e(mv.view(frames, ga, gb)) == delta_e(mv.view(frames.copy(), ga, gb))


def test_fast_lab_equals_colour_science_calls() -> None:
    # the vectorised hot path against its slow twin (colour.sRGB_to_XYZ then colour.XYZ_to_Lab), including
    # values on both sides of the sRGB decoding knee and image stacks as the scorer passes them
    from texmorph_metrics._common import srgb_to_lab_reference

    rng = np.random.default_rng(20261217)
    knee = 0.04045
    rgb = np.concatenate(
        [
            rng.random((4000, 3)),
            np.eye(3),
            [[0, 0, 0], [1, 1, 1]],
            np.full((3, 3), knee) + np.array([[-1e-7], [0.0], [1e-7]]),
        ]
    )
    fast, ref = srgb_to_lab(rgb), srgb_to_lab_reference(rgb)
    np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-10)
    stack = rng.random((3, 7, 5, 3))
    np.testing.assert_allclose(srgb_to_lab(stack), srgb_to_lab_reference(stack), rtol=1e-10, atol=1e-10)


def test_lab_of_covered_pixels_equals_converting_every_pixel() -> None:
    # lab_images converts only the pixels with alpha > 0 and fills the rest with the
    # background's CIELAB; that must equal converting every composited pixel
    from texmorph_metrics._common import lab_images, srgb_to_lab_reference

    rng = np.random.default_rng(20261218)
    frames = rng.random((4, 9, 11, 4)).astype(np.float32)
    frames[..., 3] = np.where(rng.random((4, 9, 11)) < 0.6, 0.0, frames[..., 3])  # 60 % uncovered
    ga, gb = frames[0].copy(), frames[-1].copy()
    gb[..., 3] = 0.0  # an endpoint with nothing on it
    for bg in ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (0.2, 0.5, 0.9)):
        v = ViewData(frames, ga, gb, mv.times(4), background=bg)
        lab, lab_a, lab_b = lab_images(v)
        for got, rgb in ((lab, v.frames_rgb), (lab_a, v.ga_rgb), (lab_b, v.gb_rgb)):
            np.testing.assert_allclose(got, srgb_to_lab_reference(rgb), rtol=1e-10, atol=1e-10)


def test_dis_needs_12_pixels_on_the_longer_side_only() -> None:
    # docs/metrics.md: "optical flow needs a width or height of at least 12": 12x12, 8x32 and 32x8
    # score (a grey square L* 50 -> 60: DeltaE76 10), 11x11 is refused
    g50, g60 = mv.grey_of_lightness(50.0), mv.grey_of_lightness(60.0)
    for h, w in [(12, 12), (8, 32), (32, 8)]:
        frames = np.zeros((2, h, w, 4), dtype=np.float32)
        frames[:, 2:6, 2:6] = (g50, g50, g50, 1.0)
        frames[1, 2:6, 2:6, :3] = g60
        got = delta_e(mv.view(frames, frames[0], frames[1]))
        assert got["delta_e"] == pytest.approx(10.0, abs=1e-3), (h, w)
    tiny = np.zeros((2, 11, 11, 4), dtype=np.float32)
    with pytest.raises(TexmorphError, match="11x11"):
        delta_e(mv.view(tiny, tiny[0], tiny[0]))


def test_a_single_matched_pixel_counts() -> None:
    # one opaque pixel, L* 50 then 60, in place: its one match is step 0's mean (DeltaE76 10)
    g50, g60 = mv.grey_of_lightness(50.0), mv.grey_of_lightness(60.0)
    frames = np.zeros((2, 32, 32, 4), dtype=np.float32)
    frames[0, 16, 16] = (g50, g50, g50, 1.0)
    frames[1, 16, 16] = (g60, g60, g60, 1.0)
    got = delta_e(mv.view(frames, frames[0], frames[1]))
    assert got["delta_e"] == pytest.approx(10.0, abs=1e-3)
    assert got["delta_e_max"] == pytest.approx(10.0, abs=1e-3)
    assert got["delta_e_2000"] == pytest.approx(ciede2000_lightness_only(50.0, 60.0), abs=1e-3)
    assert got["delta_e_unmatched"] == 0.0


def test_flow_runs_from_each_frame_to_the_next() -> None:
    # a flat grey 16 x 16 square moving right by 3 px a frame: the flow F[k] -> F[k+1] is +3 px, so
    # every foreground pixel lands in the next square (the colour is equal: DeltaE 0). A flow
    # towards the previous frame (-3 px) would leave 3/8 of the pixels unmatched.
    g = mv.grey_of_lightness(50.0)
    frames = np.zeros((4, 64, 64, 4), dtype=np.float32)
    for k in range(4):
        frames[k, 20:36, 8 + 3 * k : 24 + 3 * k] = (g, g, g, 1.0)
    got = delta_e(mv.view(frames, frames[0], frames[-1]))
    assert got["delta_e_unmatched"] < 0.05
    assert got["delta_e"] == pytest.approx(0.0, abs=1e-6)


def test_flow_matches_rejects_targets_below_the_last_row() -> None:
    src = np.ones((3, 4), dtype=bool)
    flow = np.zeros((3, 4, 2), dtype=np.float32)
    flow[2, 1] = (0.0, 1.0)  # row 2 + 1 = 3 = H: outside
    flow[0, 3] = (0.0, 2.0)  # row 2: inside
    p, q = flow_matches(flow, src, src)
    assert (2, 1) not in set(map(tuple, p)) and len(p) == 11
    assert dict(zip(map(tuple, p), map(tuple, q)))[(0, 3)] == (2, 3)
