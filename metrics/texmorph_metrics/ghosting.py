"""Ghosting: semi-transparency in intermediate frames beyond what anti-aliased edges explain."""

from __future__ import annotations

import numpy as np

from texmorph.metric import ViewData

from ._common import intermediate

__all__ = ["ghosting", "semi_transparent_fraction", "ghosting_series"]


def semi_transparent_fraction(alpha: np.ndarray) -> float:
    """g of one straight alpha channel ``[H, W]``: #(0.1 < alpha < 0.9) / #(alpha > 0.02), 0 if empty.

    >>> semi_transparent_fraction(np.array([[1.0, 0.5], [0.0, 0.0]]))
    0.5
    """
    a = np.asarray(alpha)
    visible = int(np.count_nonzero(a > 0.02))
    if visible == 0:
        return 0.0
    return int(np.count_nonzero((a > 0.1) & (a < 0.9))) / visible


def ghosting(view: ViewData) -> dict[str, float]:
    """``{"ghosting": ...}``: excess semi-transparency of the intermediate frames (0 < t_k < 1).

        ghosting = mean_k max(0, g(F[k]) - ((1 - t_k) g(GA) + t_k g(GB)))

    with g from :func:`semi_transparent_fraction` on the straight alpha (not composited);
    0 when there is no intermediate frame. Frames: ``view.frames`` ``[K, H, W, 4]``.
    """
    ks = intermediate(view)
    if len(ks) == 0:
        return {"ghosting": 0.0}
    g_a = semi_transparent_fraction(view.ga[..., 3])
    g_b = semi_transparent_fraction(view.gb[..., 3])
    excess = [
        max(
            0.0, semi_transparent_fraction(view.frames[k, ..., 3]) - ((1.0 - view.times[k]) * g_a + view.times[k] * g_b)
        )
        for k in ks
    ]
    return {"ghosting": float(np.mean(excess))}


def ghosting_series(view: ViewData) -> dict[str, dict]:
    """The excess semi-transparency of each intermediate frame (the terms ``ghosting`` averages)."""
    ks = intermediate(view)
    g_a = semi_transparent_fraction(view.ga[..., 3])
    g_b = semi_transparent_fraction(view.gb[..., 3])
    y = [
        max(
            0.0, semi_transparent_fraction(view.frames[k, ..., 3]) - ((1.0 - view.times[k]) * g_a + view.times[k] * g_b)
        )
        for k in ks
    ]
    return {
        "ghosting_per_t": {
            "x": [float(view.times[k]) for k in ks],
            "y": y,
            "xlabel": "t",
            "ylabel": "excess semi-transparency",
        }
    }
