"""Floaters: detached pieces of the silhouette that the endpoints do not have.

A 3D morph whose faint or far-off primitives drift away from the surface shows blobs
beside the object (under a chin, between legs). EI counts them as edge fragments among
all the texture edges, at the weight of a single stray pixel; this measures their area
(docs/metrics.md, "Floaters").
"""

from __future__ import annotations

import numpy as np

from texmorph.metric import ViewData

__all__ = ["floaters", "floaters_series", "detached_fraction"]


def detached_fraction(alpha: np.ndarray) -> float:
    """phi of one straight alpha ``[H, W]``: the share of the foreground (alpha > 0.5) outside its
    largest 8-connected component; 0 for an empty foreground.

    >>> a = np.zeros((5, 5)); a[:3, :3] = 1; a[4, 4] = 1   # 9 pixels and a detached one
    >>> detached_fraction(a)
    0.1
    """
    import cv2

    fg = (np.asarray(alpha) > 0.5).astype(np.uint8)
    total = int(fg.sum())
    if total == 0:
        return 0.0
    n, _, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    largest = int(stats[1:, cv2.CC_STAT_AREA].max())
    return (total - largest) / total


def _excess(view: ViewData) -> list[float]:
    p_a = detached_fraction(view.ga[..., 3])
    p_b = detached_fraction(view.gb[..., 3])
    return [
        max(0.0, detached_fraction(view.frames[k, ..., 3]) - ((1.0 - view.times[k]) * p_a + view.times[k] * p_b))
        for k in range(view.K)
    ]


def floaters(view: ViewData) -> dict[str, float]:
    """``floater_excess`` (mean over all K frames) and ``floater_excess_max`` (worst frame) of one
    view; lower is better, 0 is best.

        phi(X) = #(foreground outside the largest 8-connected component) / #(foreground)
        e_k    = max(0, phi(F[k]) - ((1 - t_k) phi(GA) + t_k phi(GB)))

    on the straight alpha (foreground: alpha > 0.5). An object in one piece scores 0; a blob of
    2 % of the object's area beside it 0.02 at that frame. Needs both endpoints.
    """
    e = _excess(view)
    return {"floater_excess": float(np.mean(e)), "floater_excess_max": float(np.max(e))}


def floaters_series(view: ViewData) -> dict[str, dict]:
    """The per-frame excess e_k that ``floater_excess`` averages."""
    return {
        "floater_excess_per_t": {
            "x": [float(t) for t in view.times],
            "y": _excess(view),
            "xlabel": "t",
            "ylabel": "detached area beyond the endpoints'",
        }
    }
