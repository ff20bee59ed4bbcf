"""Validity: does a sequence show the object between its ends, and the right object at each end?

Two blind spots of the per-frame metrics, closed here (docs/metrics.md, "Validity"):

- ``coverage``: an empty (fully transparent) intermediate frame has nothing to be
  inconsistent with, so it scores 0 on Delta-E, EI and ghosting. Coverage compares how much
  of the image a frame covers with what the endpoints interpolate to.
- ``endpoint_margin``: ``endpoint_psnr`` averages t = 0 and t = 1, so a sequence frozen on
  the source (A at every t) keeps 100 dB at t = 0 and passes the 20 dB bar on the mean.
  The margin asks whether each end frame is nearer to its own ground truth than to the
  other object's.
"""

from __future__ import annotations

import numpy as np

from texmorph.metric import ViewData

from ._common import intermediate
from .fidelity import psnr

__all__ = ["coverage", "endpoint_margin", "covered_area"]


def covered_area(alpha: np.ndarray) -> float:
    """The area an image covers, in pixels: the sum of its straight alpha ``[H, W]``."""
    return float(np.asarray(alpha, dtype=np.float64).sum())


def _presence(area: float, expected: float) -> float:
    """min(r, 1 / r) of r = area / expected; 1 when both are 0, 0 when only one is."""
    if expected <= 0.0:
        return 1.0 if area <= 0.0 else 0.0
    r = area / expected
    return 0.0 if r <= 0.0 else float(min(r, 1.0 / r))


def coverage(view: ViewData) -> dict[str, float]:
    """``coverage`` and ``coverage_min`` of one view (higher is better, 1 is best).

        a(X)       = sum of the straight alpha of X over all pixels
        r_k        = a(F[k]) / ((1 - t_k) a(GA) + t_k a(GB))
        c_k        = min(r_k, 1 / r_k)        (0 for an empty frame)
        coverage   = mean_k c_k,  coverage_min = min_k c_k,   over 0 < t_k < 1

    1 for a cross-fade (its alpha is the interpolation itself) and for a solid morph whose
    silhouette area changes linearly; 0 for an empty frame; 1 / 4 for a frame that covers
    four times the expected area (a full-frame noise image, an opaque background). Both are
    1 when there is no intermediate frame. Needs both endpoints.
    """
    ks = intermediate(view)
    if len(ks) == 0:
        return {"coverage": 1.0, "coverage_min": 1.0}
    a_a, a_b = covered_area(view.ga[..., 3]), covered_area(view.gb[..., 3])
    c = [_presence(covered_area(view.frames[k, ..., 3]), (1.0 - view.times[k]) * a_a + view.times[k] * a_b) for k in ks]
    return {"coverage": float(np.mean(c)), "coverage_min": float(np.min(c))}


def endpoint_margin(view: ViewData) -> dict[str, float]:
    """``endpoint_margin`` of one view, in dB (higher is better):

        m0 = PSNR(F[0], GA)   - PSNR(F[0], GB)
        m1 = PSNR(F[K-1], GB) - PSNR(F[K-1], GA)
        endpoint_margin = min(m0, m1)

    on composited images, PSNR as in ``endpoint_psnr`` (capped at 100 dB). Positive when
    each end frame is nearer to its own object; negative for a sequence frozen on one
    object or with its ends swapped; near 0 for a static blend of both. Needs both endpoints.
    """
    rgb = view.frames_rgb
    m0 = psnr(rgb[0], view.ga_rgb) - psnr(rgb[0], view.gb_rgb)
    m1 = psnr(rgb[-1], view.gb_rgb) - psnr(rgb[-1], view.ga_rgb)
    return {"endpoint_margin": float(min(m0, m1))}
