"""s_AB beside the paper's scale, and the foreground SSIM readings (mse_ssim_paper_fg, ssim_ab_fg): hand values,
the scikit-image twin, and what the foreground leaves out."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics._ssim import ssim, ssim_fg_reference, ssim_table, ssim_table_fg
from texmorph_metrics.structure import mse_ssim, mse_ssim_fg, mse_ssim_paper_from_ssims

import _metric_views as mv

C1 = 0.01**2


def _flat_ssim(a: float, b: float) -> float:
    return (2 * a * b + C1) / (a * a + b * b + C1)


def test_ssim_ab_is_ssim_of_the_endpoints_by_hand():
    ga, gb = mv.flat(16, (0.2,) * 3), mv.flat(16, (0.8,) * 3)
    out = mse_ssim(mv.view(np.stack([ga, gb]), ga, gb))
    assert out["ssim_ab"] == pytest.approx(_flat_ssim(0.2, 0.8), abs=1e-9)
    # exact endpoints, K = 2: the paper's scale is (1/2)(s_AB^2 + s_AB^2) = s_AB^2, its floor for this pair
    assert out["mse_ssim_paper"] == pytest.approx(out["ssim_ab"] ** 2, abs=1e-9)


def test_foreground_ssim_of_opaque_images_is_the_ssim():
    # every pixel is foreground: the union is the whole crop, so the two readings agree (flat greys by hand)
    a, b = mv.flat(16, (0.3,) * 3), mv.flat(16, (0.6,) * 3)
    full, fg = ssim_table_fg(
        a[None, ..., :3].astype(float),
        b[None, ..., :3].astype(float),
        np.ones((1, 16, 16), bool),
        np.ones((1, 16, 16), bool),
    )
    assert full[0, 0] == pytest.approx(_flat_ssim(0.3, 0.6), abs=1e-9) and fg[0, 0] == pytest.approx(full[0, 0])


def test_foreground_ssim_ignores_the_background_and_is_one_without_foreground():
    # A disc on white, and the same with a faint (alpha 0.4: not foreground) dark smudge in a far corner:
    # the whole-image SSIM drops, the foreground SSIM is exactly 1 (every window around a foreground pixel
    # sees two identical images).
    ga = mv.disc(48, 16, 16, 8)
    smudged = ga.copy()
    smudged[40:46, 40:46] = [0.0, 0.0, 0.0, 0.4]
    v = mv.view(np.stack([smudged, smudged]), ga, ga)
    xs = v.frames_rgb[:1]
    masks_x, masks_r = v.frame_masks[:1], (ga[..., 3] > 0.5)[None]
    full, fg = ssim_table_fg(xs, v.ga_rgb[None], masks_x, masks_r)
    assert full[0, 0] < 0.99 and fg[0, 0] == 1.0
    # nothing in the foreground of either image: 1.0 (both are the background there)
    empty = np.zeros((1, 48, 48), bool)
    assert ssim_table_fg(xs, v.ga_rgb[None], empty, empty)[1][0, 0] == 1.0


@pytest.mark.parametrize("seed", [0, 1])
def test_foreground_ssim_matches_its_skimage_twin(seed):
    rng = np.random.default_rng(seed)
    x = rng.random((3, 24, 30, 3))
    y = np.clip(x[:2] + rng.normal(0, 0.2, (2, 24, 30, 3)), 0, 1)
    mx, my = rng.random((3, 24, 30)) > 0.6, rng.random((2, 24, 30)) > 0.7
    full, fg = ssim_table_fg(x, y, mx, my)
    np.testing.assert_allclose(full, ssim_table(x, y), atol=1e-12)
    for i in range(3):
        for j in range(2):
            assert fg[i, j] == pytest.approx(ssim_fg_reference(x[i], y[j], mx[i] | my[j]), abs=1e-6)


def test_mse_ssim_paper_fg_by_its_definition_and_the_pair_floor():
    # two discs far apart on white: the whole-image s_AB is high (the shared white background), the
    # foreground one low; exact endpoints (K = 2) score s_AB^2 on either scale, so the foreground scale's
    # floor is far lower
    ga, gb = mv.disc(64, 16, 16, 8), mv.disc(64, 45, 45, 8, phase=1.0, tint=(0.1, 0.6, 0.8))
    v = mv.view(np.stack([ga, gb]), ga, gb)
    whole, fg = mse_ssim(v), mse_ssim_fg(v)
    assert fg["ssim_ab_fg"] < 0.2 and whole["ssim_ab"] > 0.7  # measured 0.106 and 0.728
    assert fg["mse_ssim_paper_fg"] == pytest.approx(fg["ssim_ab_fg"] ** 2, abs=1e-9)
    assert whole["ssim_ab"] == pytest.approx(ssim(v.ga_rgb, v.gb_rgb), abs=1e-12)
    # a cross-fade: the paper-scale formula on the foreground SSIMs, computed here from the twin
    frames = mv.crossfade(ga, gb, 5)
    v = mv.view(frames, ga, gb)
    masks = v.frame_masks
    ma, mb = ga[..., 3] > 0.5, gb[..., 3] > 0.5
    sa = [ssim_fg_reference(v.frames_rgb[k], v.ga_rgb, masks[k] | ma) for k in range(5)]
    sb = [ssim_fg_reference(v.frames_rgb[k], v.gb_rgb, masks[k] | mb) for k in range(5)]
    expected = mse_ssim_paper_from_ssims(v.times, np.array(sa), np.array(sb))
    assert mse_ssim_fg(v)["mse_ssim_paper_fg"] == pytest.approx(expected, abs=1e-6)
