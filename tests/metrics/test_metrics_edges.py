"""EI and ei_silhouette: hand-drawn images with a known number of edge components, and direction."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics.edges import edge_fragments, ei

import _metric_views as mv


def white(size: int = 32) -> np.ndarray:
    return mv.flat(size, (1.0, 1.0, 1.0))


def squares(n: int) -> np.ndarray:
    """An opaque white image with ``n`` (0..3) separate dark filled rectangles: n closed edge loops."""
    img = white()
    boxes = [(4, 10, 4, 10), (14, 24, 18, 28), (20, 28, 4, 12)]
    for y0, y1, x0, x1 in boxes[:n]:
        img[y0:y1, x0:x1, :3] = 0.2
    return img


def test_edge_components_of_hand_drawn_images() -> None:
    gray = (squares(3)[..., 0] * 255).astype(np.uint8)
    assert edge_fragments(gray) == 2  # three loops: n - 1
    assert edge_fragments(np.full((16, 16), 255, dtype=np.uint8)) == 0  # no edges
    one = np.full((16, 16), 255, dtype=np.uint8)
    one[4:12, 4:12] = 0
    assert edge_fragments(one) == 0  # one loop: a whole silhouette is not fragmented


def test_ei_is_the_mean_over_frames() -> None:
    frames = np.stack([squares(0), squares(1), squares(2), squares(3)])
    got = ei(mv.view(frames, frames[0], frames[-1]))
    assert got["ei"] == pytest.approx((0 + 0 + 1 + 2) / 4)
    assert got["ei_silhouette"] == 0.0  # opaque everywhere: the mask has no edges


def test_silhouette_counts_holes_in_the_alpha_mask() -> None:
    solid = mv.disc(48, 24, 24, 18)
    holed = solid.copy()
    holed[14:18, 14:18, 3] = 0.0  # one hole: outer boundary + hole boundary
    two_holes = holed.copy()
    two_holes[28:31, 28:31, 3] = 0.3  # alpha <= 0.5 is background too
    got = ei(mv.view(np.stack([solid, holed, two_holes]), solid, solid))
    assert got["ei_silhouette"] == pytest.approx((0 + 1 + 2) / 3)


def test_punched_holes_score_worse_than_the_clean_morph() -> None:
    frames, ga, gb = mv.clean_morph(64, 11)
    holed = frames.copy()
    rng = np.random.default_rng(2)
    for k in range(1, 10):
        cx = int((1 - k / 10) * 0.35 * 64 + k / 10 * 0.62 * 64)
        cy = int((1 - k / 10) * 0.45 * 64 + k / 10 * 0.55 * 64)
        for _ in range(3):
            y, x = cy + rng.integers(-6, 7), cx + rng.integers(-6, 7)
            holed[k, y : y + 3, x : x + 3, 3] = 0.0
    clean = ei(mv.view(frames, ga, gb))
    bad = ei(mv.view(holed, ga, gb))
    assert bad["ei_silhouette"] > clean["ei_silhouette"] + 1.0
    assert bad["ei"] > clean["ei"]
