"""Endpoint fidelity: how well F[0] reproduces GA and F[K-1] reproduces GB."""

from __future__ import annotations

import numpy as np

from texmorph.imageops import PSNR_CAP_DB, psnr  # one PSNR for every package, capped at 100 dB
from texmorph.metric import ViewData

from ._common import colour_module, lab_images, ssim_vs_endpoints

__all__ = ["endpoints", "psnr", "PSNR_CAP_DB"]

# (The tables' 20 dB bar is texmorph.report.ENDPOINT_PSNR_MIN_DB: one definition.)


def endpoints(view: ViewData) -> dict[str, float]:
    """``endpoint_psnr``, ``endpoint_ssim`` and ``endpoint_delta_e`` of one view.

    Each is the mean of the value for (F[0], GA) and for (F[K-1], GB), on composited images:
    PSNR (:func:`psnr`), SSIM (as in MSE-SSIM) and the mean over all pixels of the CIE 1976
    DeltaE between the two images' CIELAB colours. Frames: ``view.frames`` ``[K, H, W, 4]``.
    A view with the ground truth of one object only (a phone capture's own held-out photo)
    gives that object's value alone.
    """
    rgb = view.frames_rgb
    s = ssim_vs_endpoints(view)
    lab, lab_a, lab_b = lab_images(view)
    colour = colour_module()
    vals: dict[str, list[float]] = {"endpoint_psnr": [], "endpoint_ssim": [], "endpoint_delta_e": []}
    for k, g, lab_g, key in ((0, view.ga_rgb, lab_a, "a"), (-1, view.gb_rgb, lab_b, "b")):
        if g is None:
            continue
        vals["endpoint_psnr"].append(psnr(rgb[k], g))
        vals["endpoint_ssim"].append(float(s[key][k]))
        vals["endpoint_delta_e"].append(float(np.mean(colour.delta_E(lab[k], lab_g, method="CIE 1976"))))
    return {m: float(np.mean(v)) for m, v in vals.items()}
