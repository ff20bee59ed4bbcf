"""Detail retention: does the surface texture survive the morph, or wash out into a mottle?

A morph that carries colours through a soft correspondence, or cross-dissolves two
textures, keeps the silhouette and the mean colour but loses the texture's contrast:
every other metric misses it (ΔE even rewards it). This compares the texture contrast
inside the object at each t with what the endpoints interpolate to (docs/metrics.md,
"Detail retention").
"""

from __future__ import annotations

import numpy as np

from texmorph.metric import ViewData

__all__ = ["detail_retention", "detail_retention_series", "interior_mask", "interior_detail", "ERODE_RADIUS"]

#: Pixels this close (Chebyshev distance) to a non-foreground pixel or to the image border are
#: not interior: the silhouette's own edge, and its anti-aliased rim, must not count as texture.
ERODE_RADIUS = 2


def interior_mask(alpha: np.ndarray, radius: int = ERODE_RADIUS) -> np.ndarray:
    """``[H, W]`` bool: alpha > 0.5 at every pixel of the (2 radius + 1)^2 square around it, and
    the square inside the image."""
    import cv2

    fg = (np.asarray(alpha) > 0.5).astype(np.uint8)
    k = 2 * radius + 1
    # BORDER_CONSTANT 0: the border is outside the object, so pixels near it are not interior
    er = cv2.erode(fg, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return er.astype(bool)


def interior_detail(rgb: np.ndarray, alpha: np.ndarray) -> float:
    """D of one composited image ``[H, W, 3]`` with straight alpha ``[H, W]``: the RMS of the
    colour gradient (central differences, each of R, G, B) over the interior pixels and the
    three channels; 0 with no interior pixel. Per channel, not of the luma: a texture of two
    colours of equal lightness (the tints a morph passes through) is still a texture.

    >>> img = np.zeros((8, 8, 3)); img[:, 4:] = 1.0   # a vertical step from black to white
    >>> round(interior_detail(img, np.ones((8, 8))), 6)  # 2 of the 4 interior columns see a step of 1/2
    0.353553
    """
    inner = interior_mask(alpha)
    if not inner.any():
        return 0.0
    c = np.asarray(rgb, dtype=np.float64)
    gx = np.zeros_like(c)
    gy = np.zeros_like(c)
    gx[:, 1:-1] = (c[:, 2:] - c[:, :-2]) / 2.0
    gy[1:-1, :] = (c[2:, :] - c[:-2, :]) / 2.0
    return float(np.sqrt(np.mean((gx * gx + gy * gy)[inner])))


def _ratio_score(value: float, expected: float) -> float:
    """min(r, 1 / r) of r = value / expected; 1 when both are 0, 0 when only one is."""
    if expected <= 0.0:
        return 1.0 if value <= 0.0 else 0.0
    r = value / expected
    return 0.0 if r <= 0.0 else float(min(r, 1.0 / r))


def _per_frame(view: ViewData) -> list[float]:
    rgb = view.frames_rgb
    d_a = interior_detail(view.ga_rgb, view.ga[..., 3])
    d_b = interior_detail(view.gb_rgb, view.gb[..., 3])
    return [
        _ratio_score(interior_detail(rgb[k], view.frames[k, ..., 3]), (1.0 - view.times[k]) * d_a + view.times[k] * d_b)
        for k in range(view.K)
    ]


def detail_retention(view: ViewData) -> dict[str, float]:
    """``detail_retention`` (mean over all K frames) and ``detail_retention_min`` (worst frame)
    of one view; higher is better, 1 is best.

        D(X)  = sqrt(mean over interior pixels and R, G, B of |grad c|^2)   (c: the composite)
        r_k   = D(F[k]) / ((1 - t_k) D(GA) + t_k D(GB))
        s_k   = min(r_k, 1 / r_k)

    A cross-dissolve of two uncorrelated textures keeps sqrt((1-t)^2 + t^2) of their contrast
    (0.71 at t = 0.5); a frame blurred to a flat mottle scores near 0; speckle added on top of
    the texture scores below 1 as well (r > 1). Needs both endpoints.
    """
    s = _per_frame(view)
    return {"detail_retention": float(np.mean(s)), "detail_retention_min": float(np.min(s))}


def detail_retention_series(view: ViewData) -> dict[str, dict]:
    """The per-frame scores s_k that ``detail_retention`` averages."""
    return {
        "detail_retention_per_t": {
            "x": [float(t) for t in view.times],
            "y": _per_frame(view),
            "ideal": [1.0] * view.K,
            "xlabel": "t",
            "ylabel": "detail retention",
        }
    }
