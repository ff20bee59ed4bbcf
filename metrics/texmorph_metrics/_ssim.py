"""SSIM (Wang et al. 2004) as metrics.md fixes it: a fast batched version and its slow twin.

Definition: 11x11 Gaussian window (sigma 1.5, truncated at 3.5 sigma, i.e. radius 5),
K1 = 0.01, K2 = 0.03, data range 1, population covariance, filters with 'reflect'
borders (``d c b a | a b c d``), the SSIM map cropped by the window radius (5 pixels)
on each side, then averaged over the remaining pixels and the three channels.
This is exactly ``skimage.metrics.structural_similarity(x, y, gaussian_weights=True,
sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=-1)``, which
:func:`ssim_reference` calls; :func:`ssim_table` reproduces it within 1e-6 with
separable filtering over a whole batch of images at once.
"""

from __future__ import annotations

from typing import Iterator

import cv2
import numpy as np

from texmorph.errors import TexmorphError

__all__ = [
    "ssim",
    "ssim_table",
    "ssim_table_fg",
    "ssim_reference",
    "ssim_fg_reference",
    "SIGMA",
    "TRUNCATE",
    "RADIUS",
    "K1",
    "K2",
]

SIGMA = 1.5
TRUNCATE = 3.5
RADIUS = int(TRUNCATE * SIGMA + 0.5)  # 5, as scipy.ndimage computes it: an 11-tap window
K1 = 0.01
K2 = 0.03
_C1 = (K1 * 1.0) ** 2  # data range 1
_C2 = (K2 * 1.0) ** 2


def _kernel() -> np.ndarray:
    """The normalised 1D Gaussian that scipy.ndimage.gaussian_filter builds for these settings."""
    x = np.arange(-RADIUS, RADIUS + 1, dtype=np.float64)
    w = np.exp(-0.5 / SIGMA**2 * x * x)
    return w / w.sum()


_WEIGHTS = _kernel()


def _blur(img: np.ndarray) -> np.ndarray:
    """Separable Gaussian over the H and W axes of ``[N, H, W, C]`` float64.

    OpenCV's BORDER_REFLECT (``fedcba|abcdef``) is scipy.ndimage's 'reflect', the mode
    scikit-image uses; one call per image is several times faster than ndimage here.
    """
    out = np.empty_like(img)
    for i in range(img.shape[0]):
        out[i] = cv2.sepFilter2D(img[i], cv2.CV_64F, _WEIGHTS, _WEIGHTS, borderType=cv2.BORDER_REFLECT)
    return out


def _check(name: str, arr: np.ndarray) -> np.ndarray:
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise TexmorphError(f"SSIM: {name} must have shape [N, H, W, 3], got {list(arr.shape)}")
    if min(arr.shape[1:3]) < 2 * RADIUS + 1:
        raise TexmorphError(
            f"SSIM: images must be at least {2 * RADIUS + 1}x{2 * RADIUS + 1} pixels (the window), "
            f"got {arr.shape[1]}x{arr.shape[2]}"
        )
    return arr


def _ssim_maps(xs: np.ndarray, refs: np.ndarray) -> Iterator[np.ndarray]:
    """For each ref j: the SSIM maps ``[N, H - 10, W - 10, 3]`` of every x against it, cropped by the window
    radius (means and second moments of each image filtered once, shared by every pair)."""
    xs, refs = _check("xs", xs), _check("refs", refs)
    if xs.shape[1:] != refs.shape[1:]:
        raise TexmorphError(f"SSIM: image sizes differ: xs {list(xs.shape)}, refs {list(refs.shape)}")
    mu_x, mu_r = _blur(xs), _blur(refs)
    var_x = _blur(xs * xs) - mu_x * mu_x  # population variance: filters are normalised
    var_r = _blur(refs * refs) - mu_r * mu_r
    r = RADIUS
    inner = (slice(None), slice(r, -r), slice(r, -r))
    for j in range(refs.shape[0]):
        ref = refs[j : j + 1]
        mr, vr = mu_r[j : j + 1], var_r[j : j + 1]
        cov = _blur(xs * ref) - mu_x * mr
        s = ((2 * mu_x * mr + _C1) * (2 * cov + _C2)) / ((mu_x**2 + mr**2 + _C1) * (var_x + vr + _C2))
        yield s[inner]


def ssim_table(xs: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """SSIM of every image in ``xs`` against every image in ``refs``.

    ``xs``: ``[N, H, W, 3]``, ``refs``: ``[M, H, W, 3]``, float in [0, 1] (composited RGB).
    Returns ``[N, M]`` float64 with ``out[i, j] = SSIM(xs[i], refs[j])``, where per pixel

        S = (2 mu_x mu_y + C1)(2 s_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(s_x^2 + s_y^2 + C2))

    with Gaussian-weighted means, population (co)variances, C1 = (0.01)^2, C2 = (0.03)^2,
    averaged over the map cropped by 5 pixels on each side and over the channels.
    Means and second moments of each image are filtered once and shared across pairs.

    >>> import numpy as np
    >>> a = np.full((1, 16, 16, 3), 0.2); b = np.full((1, 16, 16, 3), 0.8)
    >>> round(float(ssim_table(a, b)[0, 0]), 6) == round((2 * .2 * .8 + 1e-4) / (.04 + .64 + 1e-4), 6)
    True
    """
    out = np.empty((np.shape(xs)[0], np.shape(refs)[0]), dtype=np.float64)
    for j, maps in enumerate(_ssim_maps(xs, refs)):
        out[:, j] = maps.reshape(maps.shape[0], -1).mean(axis=1, dtype=np.float64)
    return out


def ssim_table_fg(
    xs: np.ndarray, refs: np.ndarray, masks_x: np.ndarray, masks_r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """SSIM and foreground SSIM of every image in ``xs`` against every image in ``refs``.

    ``xs`` ``[N, H, W, 3]``, ``refs`` ``[M, H, W, 3]`` as in :func:`ssim_table`; ``masks_x`` ``[N, H, W]``
    and ``masks_r`` ``[M, H, W]`` bool, each image's foreground (alpha > 0.5). Returns ``(full, fg)``, both
    ``[N, M]``: ``full`` is :func:`ssim_table`; ``fg[i, j]`` is the mean of the same SSIM map (channel
    mean, cropped by 5 pixels) over the pixels of the crop in the foreground of ``xs[i]`` or of
    ``refs[j]`` (their union), and 1.0 where that union is empty (both images are the plain background
    there, so they agree).

    >>> import numpy as np
    >>> a = np.full((1, 16, 16, 3), 0.2); b = np.full((1, 16, 16, 3), 0.8)
    >>> m = np.zeros((1, 16, 16), bool); m[0, 6:9, 6:9] = True
    >>> [round(float(v[0, 0]), 6) for v in ssim_table_fg(a, b, m, m)] == [round(float(ssim_table(a, b)[0, 0]), 6)] * 2
    True
    """
    masks_x, masks_r = np.asarray(masks_x, dtype=bool), np.asarray(masks_r, dtype=bool)
    n, m = np.shape(xs)[0], np.shape(refs)[0]
    if masks_x.shape != tuple(np.shape(xs)[:3]) or masks_r.shape != tuple(np.shape(refs)[:3]):
        raise TexmorphError(
            f"SSIM: masks must have shapes {list(np.shape(xs)[:3])} and {list(np.shape(refs)[:3])}, "
            f"got {list(masks_x.shape)} and {list(masks_r.shape)}"
        )
    r = RADIUS
    mx = masks_x[:, r:-r, r:-r]
    full, fg = np.empty((n, m), dtype=np.float64), np.empty((n, m), dtype=np.float64)
    for j, maps in enumerate(_ssim_maps(xs, refs)):
        full[:, j] = maps.reshape(n, -1).mean(axis=1, dtype=np.float64)
        union = (mx | masks_r[j, r:-r, r:-r][None]).reshape(n, -1)
        count = union.sum(axis=1)
        total = np.where(union, maps.mean(axis=-1).reshape(n, -1), 0.0).sum(axis=1, dtype=np.float64)
        fg[:, j] = np.where(count > 0, total / np.maximum(count, 1), 1.0)
    return full, fg


def ssim(x: np.ndarray, y: np.ndarray) -> float:
    """SSIM of two composited RGB images ``x``, ``y``: ``[H, W, 3]`` float in [0, 1]."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return float(ssim_table(x[None], y[None])[0, 0])


def ssim_reference(x: np.ndarray, y: np.ndarray) -> float:
    """The slow, readable twin of :func:`ssim`: scikit-image's implementation, float64.

    ``x``, ``y``: ``[H, W, 3]`` float in [0, 1].
    """
    from skimage.metrics import structural_similarity

    return float(
        structural_similarity(
            np.asarray(x, dtype=np.float64),
            np.asarray(y, dtype=np.float64),
            gaussian_weights=True,
            sigma=SIGMA,
            use_sample_covariance=False,
            data_range=1.0,
            channel_axis=-1,
        )
    )


def ssim_fg_reference(x: np.ndarray, y: np.ndarray, mask: np.ndarray) -> float:
    """The slow twin of :func:`ssim_table_fg`'s foreground SSIM: scikit-image's full SSIM map of
    ``x``, ``y`` (``[H, W, 3]``), averaged over the channels, cropped by the window radius, then
    averaged over the pixels where ``mask`` (``[H, W]`` bool, the union of the two foregrounds) holds;
    1.0 when it holds nowhere in the crop."""
    from skimage.metrics import structural_similarity

    _, smap = structural_similarity(
        np.asarray(x, dtype=np.float64),
        np.asarray(y, dtype=np.float64),
        gaussian_weights=True,
        sigma=SIGMA,
        use_sample_covariance=False,
        data_range=1.0,
        channel_axis=-1,
        full=True,
    )
    r = RADIUS
    inner = smap[r:-r, r:-r].mean(axis=-1)
    keep = np.asarray(mask, dtype=bool)[r:-r, r:-r]
    return float(inner[keep].mean()) if keep.any() else 1.0
