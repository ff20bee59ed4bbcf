"""The metric contract pinned: each documented parameter of EI against images whose answer
follows from the parameter's literal value (docs/metrics.md), not from this package's
constants. A drifted threshold changes one of these counts.

Canny on a vertical step of height d between two flat regions: the 3x3 Sobel response at
the step is 4 d (L1 magnitude, no vertical component on a full-height step), so the step is
a strong edge when 4 d > high = 200, a weak one when low = 100 < 4 d <= 200 (kept only when
connected to a strong edge), and no edge when 4 d <= 100.
"""

from __future__ import annotations

import numpy as np
import pytest

from texmorph_metrics.edges import edge_fragments

H, W = 48, 40


def _two_steps(d: int) -> np.ndarray:
    """A strong full-height step (70 levels) at column 8, and a full-height step of d at column 24."""
    img = np.full((H, W), 100, np.uint8)
    img[:, 8:] = 170
    img[:, 24:] = 170 + d
    return img


def _broken_step(weak: int) -> np.ndarray:
    """One step at column 16: 70 levels in rows 0-15 and 32-47, ``weak`` levels in rows 16-31."""
    img = np.full((H, W), 100, np.uint8)
    for r in range(H):
        img[r, 16:] = 100 + (weak if 16 <= r < 32 else 70)
    return img


@pytest.mark.parametrize("d, ei", [(49, 0), (50, 0), (51, 1), (52, 1)])
def test_high_threshold_is_200(d, ei):
    # 4 d = 196, 200: not above 200, the second step is not strong and, alone, not kept: one edge, EI 0.
    # 4 d = 204, 208: strong: two edges, EI 1 (a high threshold of 190 or 210 moves one of these).
    assert edge_fragments(_two_steps(d)) == ei


@pytest.mark.parametrize("weak, ei", [(24, 1), (26, 0)])
def test_low_threshold_is_100(weak, ei):
    # 4 * 24 = 96 <= 100: the middle is dropped, the step breaks into two edges (EI 1); a low
    # threshold of 90 would keep it. 4 * 26 = 104 > 100: the weak middle joins the two strong
    # ends into one edge (EI 0); a low threshold of 110 would break it.
    assert edge_fragments(_broken_step(weak)) == ei


def test_components_are_8_connected_and_ei_is_n_minus_1():
    img = np.zeros((32, 32), np.uint8)
    img[8:24, 8:24] = 255  # a square: one closed edge ring
    assert edge_fragments(img) == 0
    img[2:5, 28:31] = 255  # a second, separate blob
    assert edge_fragments(img) == 1
    diag = np.zeros((32, 32), np.uint8)
    for i in range(6, 26):
        diag[i, :i] = 255  # a staircase: its edge pixels touch only diagonally in places
    assert edge_fragments(diag) == 0
    assert edge_fragments(np.full((32, 32), 128, np.uint8)) == 0  # no edge at all: 0, not -1


def test_grayscale_conversion_by_hand():
    """u8 = clip(rint(rgb * 255), 0, 255), then 0.299 R + 0.587 G + 0.114 B, rounded (docs/metrics.md)."""
    from texmorph_metrics._common import to_gray_u8

    rgb = np.array(
        [
            [
                [
                    [0.0, 0.0, 0.0],
                    [1.0, 1.0, 1.0],
                    [1.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0],
                    [0.0, 0.0, 1.0],
                    [0.5, 0.5, 0.5],
                    [1.2, -0.1, 0.5],
                ]
            ]
        ]
    )
    # 255 * 0.299 = 76.2, 255 * 0.587 = 149.7, 255 * 0.114 = 29.1; 0.5 -> rint(127.5) = 128 (half to even);
    # out of range clips: (255, 0, 128) -> 76.2 + 0 + 14.6 = 90.8 -> 91
    assert to_gray_u8(rgb)[0, 0].tolist() == [0, 255, 76, 150, 29, 128, 91]


def test_intermediate_frames_are_strictly_between_0_and_1():
    """0 < t_k < 1: with K = 11 that is t = 0.1 .. 0.9 (k = 1 .. 9), both ends excluded."""
    from texmorph_metrics._common import intermediate

    import _metric_views as mv

    frames, ga, gb = mv.clean_morph(16, 11)
    assert intermediate(mv.view(frames, ga, gb)).tolist() == list(range(1, 10))
