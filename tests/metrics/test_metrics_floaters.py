"""Floaters: values worked out by hand on small alpha masks, a flood-fill twin, direction."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from texmorph_metrics.floaters import detached_fraction, floaters, floaters_series

import _metric_views as mv


def _detached_slow(alpha: np.ndarray) -> float:
    """The definition by breadth-first flood fill over the 8 neighbours of each foreground pixel."""
    fg = np.asarray(alpha) > 0.5
    H, W = fg.shape
    seen = np.zeros_like(fg)
    sizes = []
    for y0 in range(H):
        for x0 in range(W):
            if not fg[y0, x0] or seen[y0, x0]:
                continue
            seen[y0, x0] = True
            queue, n = deque([(y0, x0)]), 0
            while queue:
                y, x = queue.popleft()
                n += 1
                for dy in (-1, 0, 1):
                    for dx in (-1, 0, 1):
                        yy, xx = y + dy, x + dx
                        if 0 <= yy < H and 0 <= xx < W and fg[yy, xx] and not seen[yy, xx]:
                            seen[yy, xx] = True
                            queue.append((yy, xx))
            sizes.append(n)
    return 0.0 if not sizes else (sum(sizes) - max(sizes)) / sum(sizes)


def rgba(alpha: np.ndarray) -> np.ndarray:
    img = np.full(alpha.shape + (4,), 0.5, dtype=np.float32)
    img[..., 3] = alpha
    return img


def body_with_blob() -> np.ndarray:
    """A 3x3 body, a pixel touching it at a corner (connected: 8 neighbours) and a detached 2-pixel blob."""
    a = np.zeros((6, 6), dtype=np.float32)
    a[0:3, 0:3] = 1.0
    a[3, 3] = 1.0
    a[5, 4:6] = 1.0
    return a


def test_detached_fraction_by_hand():
    assert detached_fraction(body_with_blob()) == pytest.approx(2 / 12)
    assert detached_fraction(np.zeros((4, 4))) == 0.0
    assert detached_fraction(np.ones((4, 4))) == 0.0
    half = body_with_blob()
    half[5, 4:6] = 0.5  # alpha > 0.5 strictly: the blob at 0.5 is not foreground
    assert detached_fraction(half) == 0.0
    two = np.zeros((4, 6))
    two[:, :2] = 1.0
    two[:, 4:] = 1.0  # two equal pieces: one of them is outside the largest
    assert detached_fraction(two) == pytest.approx(0.5)


def test_floater_excess_by_hand():
    ga = rgba(np.pad(np.ones((3, 3), np.float32), ((0, 3), (0, 3))))  # one piece: phi = 0
    gb_alpha = np.zeros((6, 6), np.float32)
    gb_alpha[0:3, 0:3] = 1.0
    gb_alpha[5, 5] = 1.0  # phi = 1 / 10
    gb = rgba(gb_alpha)
    frames = np.stack([ga, rgba(body_with_blob()), gb])
    out = floaters(mv.view(frames, ga, gb))
    # t = 0.5: phi = 1/6 against (0 + 0.1) / 2; the ends match their ground truth exactly
    assert out["floater_excess_max"] == pytest.approx(1 / 6 - 0.05)
    assert out["floater_excess"] == pytest.approx((1 / 6 - 0.05) / 3)
    # fewer detached pixels than the endpoints interpolate to is no credit
    clean = floaters(mv.view(np.stack([ga, ga, gb]), ga, gb))
    assert clean == {"floater_excess": 0.0, "floater_excess_max": 0.0}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_the_flood_fill_twin(seed):
    rng = np.random.default_rng(seed)
    for density in (0.2, 0.45, 0.6):
        a = (rng.uniform(size=(23, 17)) < density).astype(np.float32) * rng.uniform(0.3, 1.0, (23, 17))
        assert detached_fraction(a) == pytest.approx(_detached_slow(a), abs=1e-12)


def test_a_solid_morph_has_none_and_blobs_beside_it_count():
    frames, ga, gb = mv.clean_morph(48, 7)
    assert floaters(mv.view(frames, ga, gb))["floater_excess_max"] == 0.0
    blobbed = frames.copy()
    blobbed[2:5, 40:44, 2:6, 3] = 1.0  # a 4x4 blob in a corner, away from the disc, for t in [1/3, 2/3]
    ser = floaters_series(mv.view(blobbed, ga, gb))["floater_excess_per_t"]["y"]
    assert ser[0] == 0.0 and ser[1] == 0.0 and ser[-1] == 0.0
    for k in (2, 3, 4):
        disc_area = int((frames[k, ..., 3] > 0.5).sum())
        assert ser[k] == pytest.approx(16 / (disc_area + 16))
    out = floaters(mv.view(blobbed, ga, gb))
    assert out["floater_excess"] == pytest.approx(np.mean(ser)) and out["floater_excess_max"] == max(ser)
