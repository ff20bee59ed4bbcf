"""The fast SSIM against scikit-image called with the documented literal parameters (never
through this package's constants), and against SSIM values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph.errors import TexmorphError
from texmorph_metrics._ssim import ssim, ssim_reference, ssim_table

import _metric_views as mv

TOL = 1e-6


def skimage_ssim(x: np.ndarray, y: np.ndarray) -> float:
    """docs/metrics.md's definition, literally: an independent expected value."""
    from skimage.metrics import structural_similarity

    return float(
        structural_similarity(
            x, y, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1
        )
    )


def _flat_ssim(a: float, b: float) -> float:
    """SSIM of two constant images: the variances vanish, so S = (2ab + C1) / (a^2 + b^2 + C1)."""
    c1 = 0.01**2
    return (2 * a * b + c1) / (a * a + b * b + c1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_matches_skimage_on_random_images(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for h, w in [(11, 11), (16, 23), (40, 33)]:
        x = rng.random((3, h, w, 3))
        y = np.clip(x[:2] + rng.normal(0.0, rng.uniform(0.01, 0.5), (2, h, w, 3)), 0.0, 1.0)
        table = ssim_table(x, y)
        for i in range(3):
            for j in range(2):
                ref = skimage_ssim(x[i], y[j])
                assert abs(table[i, j] - ref) < TOL, f"seed {seed}: SSIM {table[i, j]} vs skimage {ref} ({h}x{w})"
                assert abs(ssim_reference(x[i], y[j]) - ref) < 1e-12  # the slow twin is that call


def test_fast_matches_skimage_on_photographs_and_renders() -> None:
    from skimage import data

    astronaut = data.astronaut()[::4, ::4] / 255.0  # [128, 128, 3]
    cat = data.chelsea()[:128, 100:228] / 255.0
    frames, ga, gb = mv.clean_morph(128, 5)
    comp = mv.view(frames, ga, gb).frames_rgb
    pairs = [
        (astronaut, cat),
        (astronaut, np.clip(astronaut * 0.8 + 0.1, 0, 1)),
        (comp[0], comp[2]),
        (comp[1], astronaut),
        (cat, cat),
    ]
    for x, y in pairs:
        assert abs(ssim(x, y) - skimage_ssim(x, y)) < TOL


def test_constant_images_by_hand() -> None:
    a = np.full((16, 16, 3), 0.2)
    b = np.full((16, 16, 3), 0.8)
    assert ssim(a, b) == pytest.approx((2 * 0.2 * 0.8 + 1e-4) / (0.04 + 0.64 + 1e-4), abs=1e-12)
    assert ssim(a, b) == pytest.approx(_flat_ssim(0.2, 0.8), abs=1e-12)
    assert ssim(a, a) == pytest.approx(1.0, abs=1e-12)


def test_table_layout() -> None:
    rng = np.random.default_rng(0)
    xs, refs = rng.random((4, 12, 12, 3)), rng.random((2, 12, 12, 3))
    table = ssim_table(xs, refs)
    assert table.shape == (4, 2)
    for i in range(4):
        for j in range(2):
            assert table[i, j] == pytest.approx(skimage_ssim(xs[i], refs[j]), abs=TOL)  # row = image, column = ref


def test_the_window_sigma_is_pinned() -> None:
    """A different Gaussian sigma moves the value by far more than the tolerance (so a drifted
    constant cannot pass the comparisons above)."""
    from skimage.metrics import structural_similarity

    from skimage import data

    x = data.astronaut()[::4, ::4] / 255.0
    y = np.clip(x * 0.7 + 0.2 * np.roll(x, 3, axis=1), 0, 1)
    other = structural_similarity(
        x, y, gaussian_weights=True, sigma=1.4, use_sample_covariance=False, data_range=1.0, channel_axis=-1
    )
    assert abs(ssim(x, y) - skimage_ssim(x, y)) < TOL and abs(other - skimage_ssim(x, y)) > 100 * TOL


def test_too_small_or_misshapen_images_are_refused_with_the_shapes() -> None:
    with pytest.raises(TexmorphError, match=r"at least 11x11 pixels \(the window\), got 10x30$"):
        ssim(np.zeros((10, 30, 3)), np.zeros((10, 30, 3)))
    with pytest.raises(TexmorphError, match=r"got 30x10$"):
        ssim(np.zeros((30, 10, 3)), np.zeros((30, 10, 3)))
    with pytest.raises(TexmorphError, match=r"\[1, 16, 16\]"):
        ssim_table(np.zeros((1, 16, 16)), np.zeros((1, 16, 16, 3)))
    with pytest.raises(TexmorphError, match=r"must have shape \[N, H, W, 3\], got \[1, 16, 16, 4\]"):
        ssim_table(np.zeros((1, 16, 16, 4)), np.zeros((1, 16, 16, 3)))  # RGBA: four dimensions, wrong channels
    with pytest.raises(TexmorphError, match=r"got \[16, 16, 3\]"):
        ssim_table(np.zeros((16, 16, 3)), np.zeros((1, 16, 16, 3)))  # three channels, one dimension short
    with pytest.raises(TexmorphError, match="sizes differ"):
        ssim_table(np.zeros((1, 16, 16, 3)), np.zeros((1, 16, 17, 3)))
