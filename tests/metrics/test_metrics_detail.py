"""Detail retention: values worked out by hand on tiny images, a slow pixel-loop twin, direction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from texmorph_metrics.detail import detail_retention, detail_retention_series, interior_detail, interior_mask

import _metric_views as mv


def _detail_slow(rgb: np.ndarray, alpha: np.ndarray, radius: int = 2) -> float:
    """The definition, pixel by pixel: interior = every pixel of the (2r+1)^2 square in the image
    and alpha > 0.5; central-difference gradient of each channel; RMS over the interior and channels."""
    H, W = alpha.shape
    vals = []
    for y in range(H):
        for x in range(W):
            inside = all(
                0 <= y + dy < H and 0 <= x + dx < W and alpha[y + dy, x + dx] > 0.5
                for dy in range(-radius, radius + 1)
                for dx in range(-radius, radius + 1)
            )
            if inside:
                for ch in range(3):
                    gx = (float(rgb[y, x + 1, ch]) - float(rgb[y, x - 1, ch])) / 2
                    gy = (float(rgb[y + 1, x, ch]) - float(rgb[y - 1, x, ch])) / 2
                    vals.append(gx * gx + gy * gy)
    return math.sqrt(sum(vals) / len(vals)) if vals else 0.0


def _retention_slow(frames: np.ndarray, ga: np.ndarray, gb: np.ndarray, bg: float = 1.0) -> list[float]:
    def comp(img):
        return img[..., :3].astype(np.float64) * img[..., 3:] + bg * (1 - img[..., 3:].astype(np.float64))

    d_a, d_b = _detail_slow(comp(ga), ga[..., 3]), _detail_slow(comp(gb), gb[..., 3])
    K = len(frames)
    out = []
    for k, f in enumerate(frames):
        t = k / (K - 1)
        d, e = _detail_slow(comp(f), f[..., 3]), (1 - t) * d_a + t * d_b
        if e <= 0:
            out.append(1.0 if d <= 0 else 0.0)
        else:
            out.append(0.0 if d <= 0 else min(d / e, e / d))
    return out


def ramp(slope: float, size: int = 10, lo: int = 1, hi: int = 9) -> np.ndarray:
    """A grey RGBA image: grey level 0.05 + slope * x inside the opaque square [lo:hi, lo:hi], transparent outside."""
    img = np.zeros((size, size, 4), dtype=np.float64)
    x = np.arange(size, dtype=np.float64)[None, :].repeat(size, 0)
    img[..., :3] = (0.05 + slope * x)[..., None]
    img[lo:hi, lo:hi, 3] = 1.0
    return img.astype(np.float32)


def test_interior_is_the_foreground_eroded_by_two_pixels_and_the_border():
    a = np.zeros((10, 10))
    a[1:9, 1:9] = 1.0
    inner = interior_mask(a)
    assert inner.sum() == 16 and inner[3:7, 3:7].all()
    full = interior_mask(np.ones((8, 8)))
    assert full.sum() == 16 and full[2:6, 2:6].all()  # the image border counts as outside
    assert not interior_mask(np.full((8, 8), 0.5)).any()  # alpha > 0.5, strictly


def test_detail_of_a_ramp_and_of_a_step_by_hand():
    # grey 0.05 + 0.04 x: every interior pixel has gx = 0.04 in each channel, gy = 0
    img = ramp(0.04)
    assert interior_detail(img[..., :3], img[..., 3]) == pytest.approx(0.04, abs=1e-7)
    step = np.zeros((8, 8, 3))
    step[:, 4:] = 1.0
    # interior columns 2..5; columns 3 and 4 see (1 - 0) / 2: sqrt((2 * 0.25) / 4)
    assert interior_detail(step, np.ones((8, 8))) == pytest.approx(math.sqrt(0.125))
    assert interior_detail(step, np.zeros((8, 8))) == 0.0


def test_a_texture_of_two_colours_of_equal_lightness_counts():
    img = np.zeros((8, 8, 3))
    img[:, :4] = (0.6, 0.2, 0.2)
    img[:, 4:] = (0.2, 0.4, 0.2)  # about the same luma (0.322 and 0.318): red-green stripes
    # R steps by 0.4, G by 0.2, B not at all: sqrt((2 / 4) * (0.2^2 + 0.1^2 + 0) / 3)
    assert interior_detail(img, np.ones((8, 8))) == pytest.approx(np.sqrt(0.5 * (0.04 + 0.01) / 3))


def test_the_silhouette_edge_is_not_texture():
    flat = mv.patch(24, (0.2, 0.5, 0.9), 4, 20)  # a flat-coloured square on a white background
    view = mv.view(np.stack([flat] * 3), flat, flat)
    assert interior_detail(view.frames_rgb[0], flat[..., 3]) == 0.0
    assert detail_retention(view) == {"detail_retention": 1.0, "detail_retention_min": 1.0}  # 0 against 0


def test_detail_retention_by_hand():
    ga, gb = ramp(0.02), ramp(0.06)  # D = 0.02 and 0.06; at t = 0.5 the endpoints interpolate to 0.04
    out = detail_retention(mv.view(np.stack([ga, ramp(0.02), gb]), ga, gb))
    assert out["detail_retention_min"] == pytest.approx(0.5, abs=1e-6)  # r = 0.02 / 0.04
    assert out["detail_retention"] == pytest.approx((1 + 0.5 + 1) / 3, abs=1e-6)
    over = detail_retention(mv.view(np.stack([ga, ramp(0.08), gb]), ga, gb))  # r = 2: speckle scores 1 / r
    assert over["detail_retention_min"] == pytest.approx(0.5, abs=1e-6)
    exact = detail_retention(mv.view(np.stack([ga, ramp(0.04), gb]), ga, gb))
    assert exact["detail_retention_min"] == pytest.approx(1.0, abs=1e-6)
    empty = np.zeros_like(ga)  # no interior pixel where the endpoints expect texture
    assert detail_retention(mv.view(np.stack([ga, empty, gb]), ga, gb))["detail_retention_min"] == 0.0


@pytest.mark.parametrize("kind", ["clean", "crossfade", "blurred", "noisy"])
def test_matches_the_slow_twin(kind):
    frames, ga, gb = mv.clean_morph(32, 5)
    rng = np.random.default_rng(3)
    if kind == "crossfade":
        frames = mv.crossfade(ga, gb, 5)
    elif kind == "blurred":
        import cv2

        frames = frames.copy()
        for k in range(1, 4):
            frames[k, ..., :3] = cv2.GaussianBlur(frames[k, ..., :3], (0, 0), 2.0)
    elif kind == "noisy":
        frames = frames.copy()
        frames[..., :3] = np.clip(frames[..., :3] + rng.normal(0, 0.05, frames[..., :3].shape), 0, 1)
        frames[..., 3] = np.clip(frames[..., 3] + rng.uniform(-0.3, 0.3, frames[..., 3].shape), 0, 1)
    view = mv.view(frames, ga, gb)
    slow = _retention_slow(frames, ga, gb)
    ser = detail_retention_series(view)["detail_retention_per_t"]
    np.testing.assert_allclose(ser["y"], slow, atol=1e-9)
    out = detail_retention(view)
    assert out["detail_retention"] == pytest.approx(np.mean(slow), abs=1e-9)
    assert out["detail_retention_min"] == pytest.approx(min(slow), abs=1e-9)


def test_a_cross_dissolve_of_two_textures_loses_contrast_and_blur_loses_more():
    rng = np.random.default_rng(0)
    size = 64

    def textured() -> np.ndarray:
        img = np.zeros((size, size, 4), dtype=np.float32)
        img[..., :3] = rng.uniform(0.2, 0.8, (size, size, 1))
        img[8:56, 8:56, 3] = 1.0
        return img

    ga, gb = textured(), textured()
    fade = mv.crossfade(ga, gb, 3)
    s = detail_retention_series(mv.view(fade, ga, gb))["detail_retention_per_t"]["y"]
    assert s[0] == pytest.approx(1.0) and s[2] == pytest.approx(1.0)
    assert s[1] == pytest.approx(math.sqrt(0.5), abs=0.05)  # uncorrelated: sqrt((1-t)^2 + t^2) of the contrast
    import cv2

    blurred = fade.copy()
    blurred[1, ..., :3] = cv2.GaussianBlur(fade[1, ..., :3], (0, 0), 2.0)
    assert detail_retention(mv.view(blurred, ga, gb))["detail_retention_min"] < 0.3


def test_any_linear_blend_of_two_uncorrelated_textures_bottoms_at_one_over_root_two():
    """Whatever the two contrasts, (1 - t) X_A + t X_B of uncorrelated textures keeps
    sqrt((1-t)^2 D_A^2 + t^2 D_B^2) / ((1-t) D_A + t D_B) of the reference, 1/sqrt(2) at
    t = D_A / (D_A + D_B) (docs/metrics.md): a blend with that contrast scaled back up to the
    reference's (variance-preserving weights) scores 1 at every t."""
    rng = np.random.default_rng(1)
    size, K, k = 96, 11, 4.0  # B's texture has 4 times A's contrast: the bottom is at t = 1 / (1 + 4) = 0.2
    mean = np.full((size, size, 1), 0.5)
    xa, xb = rng.normal(0, 0.04, (size, size, 1)), rng.normal(0, 0.04 * k, (size, size, 1))

    def rgba(rgb: np.ndarray) -> np.ndarray:
        img = np.zeros((size, size, 4), dtype=np.float32)
        img[..., :3] = np.clip(rgb, 0, 1)
        img[8:-8, 8:-8, 3] = 1.0
        return img

    ga, gb = rgba(mean + xa), rgba(mean + xb)
    fade = mv.crossfade(ga, gb, K)
    s = np.asarray(detail_retention_series(mv.view(fade, ga, gb))["detail_retention_per_t"]["y"])
    t = np.linspace(0, 1, K)
    predicted = np.sqrt((1 - t) ** 2 + (t * k) ** 2) / ((1 - t) + t * k)
    np.testing.assert_allclose(s, predicted, atol=0.03)
    assert int(np.argmin(s)) == 2 and s[2] == pytest.approx(math.sqrt(0.5), abs=0.03)
    gained = np.stack(
        [rgba(mean + ((1 - tk) * xa + tk * xb) / p) for tk, p in zip(t, predicted)]
    )  # the same blend, its contrast scaled by the reference over what it keeps
    kept = detail_retention(mv.view(gained, ga, gb))
    assert kept["detail_retention_min"] > 0.97, kept
