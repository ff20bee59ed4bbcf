"""MSE-SSIM: structural stability of the morph against the ideal SSIM trajectory (paper metric).

Beside it: ``ssim_ab`` = SSIM(GA, GB), the figure of the pair that sets the floor of the paper's
scale, and the foreground readings (``mse_ssim_paper_fg``, ``ssim_ab_fg``), whose SSIM maps are
averaged over the objects (the union of the two images' alpha > 0.5) instead of the whole image,
most of which is the background both endpoints share.
"""

from __future__ import annotations

import numpy as np

from texmorph.metric import ViewData

from ._common import ssim_vs_endpoints, ssim_vs_endpoints_fg

__all__ = ["mse_ssim", "mse_ssim_fg", "mse_ssim_from_ssims", "mse_ssim_paper_from_ssims", "ssim_series"]


def mse_ssim_from_ssims(times: np.ndarray, ssim_a: np.ndarray, ssim_b: np.ndarray, s_ab: float) -> float:
    """MSE-SSIM from the SSIMs of the frames against the endpoints.

    ``times``: ``[K]`` t_k; ``ssim_a``, ``ssim_b``: ``[K]`` SSIM(F[k], GA), SSIM(F[k], GB);
    ``s_ab`` = SSIM(GA, GB). With ideal(k, A) = (1 - t_k) + t_k s_AB and
    ideal(k, B) = (1 - t_k) s_AB + t_k:

        MSE-SSIM = (1/K) sum_k [(ideal(k, A) - ssim_a[k])^2 + (ideal(k, B) - ssim_b[k])^2]

    >>> round(mse_ssim_from_ssims(np.array([0.0, 0.5, 1.0]), np.array([1.0, 1.0, 0.5]),
    ...                           np.array([0.5, 0.5, 1.0]), 0.5), 6)  # frozen middle: 2 * 0.25^2 / 3
    0.041667
    """
    t = np.asarray(times, dtype=np.float64)
    ideal_a = (1.0 - t) + t * s_ab
    ideal_b = (1.0 - t) * s_ab + t
    err = (ideal_a - np.asarray(ssim_a)) ** 2 + (ideal_b - np.asarray(ssim_b)) ** 2
    return float(err.mean())


def mse_ssim_paper_from_ssims(times: np.ndarray, ssim_a: np.ndarray, ssim_b: np.ndarray) -> float:
    """The paper-scale reading: SSIM to A should fall from 1 to 0 and SSIM to B rise from 0 to 1.

        MSE-SSIM (paper) = (1/K) sum_k [((1 - t_k) - ssim_a[k])^2 + (t_k - ssim_b[k])^2]

    Its floor is set by how alike A and B are (SSIM(GA, GB) > 0 keeps even exact endpoints
    away from the line), not by the method.

    >>> round(mse_ssim_paper_from_ssims(np.array([0.0, 1.0]), np.array([1.0, 0.5]), np.array([0.5, 1.0])), 6)
    0.25
    """
    t = np.asarray(times, dtype=np.float64)
    err = ((1.0 - t) - np.asarray(ssim_a)) ** 2 + (t - np.asarray(ssim_b)) ** 2
    return float(err.mean())


def mse_ssim(view: ViewData) -> dict[str, float]:
    """``{"mse_ssim": ..., "mse_ssim_paper": ..., "ssim_ab": SSIM(GA, GB)}`` for one view (frames
    ``[K, H, W, 4]``, composited over the background); one SSIM pass for all three."""
    s = ssim_vs_endpoints(view)
    return {
        "mse_ssim": mse_ssim_from_ssims(view.times, s["a"], s["b"], s["ab"]),
        "mse_ssim_paper": mse_ssim_paper_from_ssims(view.times, s["a"], s["b"]),
        "ssim_ab": s["ab"],
    }


def mse_ssim_fg(view: ViewData) -> dict[str, float]:
    """``{"mse_ssim_paper_fg": ..., "ssim_ab_fg": ...}``: the paper's scale and SSIM(GA, GB) with the
    foreground SSIM (each map averaged over the union of the two images' foregrounds)."""
    s = ssim_vs_endpoints_fg(view)
    return {"mse_ssim_paper_fg": mse_ssim_paper_from_ssims(view.times, s["a"], s["b"]), "ssim_ab_fg": s["ab"]}


def ssim_series(view: ViewData) -> dict[str, dict]:
    """SSIM(F[k], GA) and SSIM(F[k], GB) over t, with the ideal lines of ``mse_ssim``."""
    s = ssim_vs_endpoints(view)
    t = np.asarray(view.times, dtype=np.float64)
    return {
        "ssim_to_a": {
            "x": t.tolist(),
            "y": np.asarray(s["a"]).tolist(),
            "ideal": ((1.0 - t) + t * s["ab"]).tolist(),
            "xlabel": "t",
            "ylabel": "SSIM(F_t, GA)",
        },
        "ssim_to_b": {
            "x": t.tolist(),
            "y": np.asarray(s["b"]).tolist(),
            "ideal": ((1.0 - t) * s["ab"] + t).tolist(),
            "xlabel": "t",
            "ylabel": "SSIM(F_t, GB)",
        },
    }
