"""Small image numerics shared by every package, one implementation each: compositing
straight-alpha RGBA over a background, PSNR with its cap, and the premultiplied resize.

>>> import numpy as np
>>> img = np.array([[[1.0, 0.0, 0.0, 0.25]]])
>>> over_background(img, (0.0, 0.0, 1.0)).tolist()
[[[0.25, 0.0, 0.75]]]
>>> round(psnr(np.zeros((2, 2, 3)), np.full((2, 2, 3), 0.1)), 6), psnr(np.zeros(3), np.zeros(3))
(20.0, 100.0)
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["PSNR_CAP_DB", "over_background", "psnr", "psnr_from_mse", "resize_rgba"]

PSNR_CAP_DB = 100.0  # PSNR of identical images (and of any MSE below 1e-10)


def over_background(rgba: np.ndarray, background: Sequence[float] | np.ndarray) -> np.ndarray:
    """``rgb * alpha + background * (1 - alpha)`` ``[..., 3]`` in float64 of straight-alpha
    ``rgba`` ``[..., 4]``."""
    img = np.asarray(rgba, dtype=np.float64)
    a = img[..., 3:4]
    return img[..., :3] * a + np.asarray(background, dtype=np.float64) * (1.0 - a)


def psnr_from_mse(mse: float) -> float:
    """``min(100, 10 log10(1 / mse))`` dB for images in [0, 1]."""
    mse = float(mse)
    if mse <= 10.0 ** (-PSNR_CAP_DB / 10.0):
        return PSNR_CAP_DB
    return float(10.0 * np.log10(1.0 / mse))


def psnr(x: np.ndarray, y: np.ndarray) -> float:
    """PSNR (dB, capped at 100) of two images in [0, 1], the MSE over all pixels and channels
    in float64."""
    return psnr_from_mse(float(np.mean((np.asarray(x, dtype=np.float64) - np.asarray(y, dtype=np.float64)) ** 2)))


def resize_rgba(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize straight-alpha RGBA ``[H, W, 4]`` to ``[height, width, 4]`` float32: area
    averaging (OpenCV ``INTER_AREA``) of the premultiplied colour, then colour divided by
    alpha where alpha > 1e-6 (0 elsewhere), clipped to [0, 1]."""
    import cv2

    img = np.asarray(img, dtype=np.float32)
    if img.shape[1] == width and img.shape[0] == height:
        return img.copy()
    prem = np.concatenate([img[..., :3] * img[..., 3:], img[..., 3:]], -1)
    small = cv2.resize(prem, (int(width), int(height)), interpolation=cv2.INTER_AREA)
    a = small[..., 3:]
    rgb = np.divide(small[..., :3], a, out=np.zeros_like(small[..., :3]), where=a > 1e-6)
    return np.clip(np.concatenate([rgb, a], -1), 0, 1)
