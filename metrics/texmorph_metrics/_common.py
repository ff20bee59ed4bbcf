"""Intermediates shared by several metric families, cached per view with ``ViewData.memo``.

Conventions (metrics.md; docs/metrics.md repeats them):

- composited image: ``rgb * alpha + bg * (1 - alpha)`` in float64 (``ViewData.frames_rgb``);
- 8-bit grayscale: ``u8 = clip(rint(rgb * 255), 0, 255)`` (round half to even), then
  ``cv2.cvtColor(u8, cv2.COLOR_RGB2GRAY)`` (0.299 R + 0.587 G + 0.114 B, rounded);
- CIELAB: ``colour.sRGB_to_XYZ`` (IEC 61966-2-1 decoding, D65) then ``colour.XYZ_to_Lab``
  with the CIE 1931 2 degree D65 white passed explicitly; L in [0, 100].
"""

from __future__ import annotations

import threading
import warnings
from types import ModuleType
from typing import Any

import numpy as np

from texmorph.metric import ViewData

__all__ = [
    "colour_module",
    "d65_white",
    "srgb_to_lab",
    "srgb_to_lab_reference",
    "to_gray_u8",
    "frames_gray",
    "lab_images",
    "ssim_vs_endpoints",
    "ssim_vs_endpoints_fg",
    "mask_u8",
    "intermediate",
]

_PREFIX = "texmorph_metrics."
_IMPORT_LOCK = threading.Lock()


def colour_module() -> ModuleType:
    """``colour``, imported without its warning that matplotlib is missing (plots are not used).

    colour-science imports OpenImageIO for its image I/O when it is installed; the metrics
    use none of that, and OpenImageIO's bindings print a nanobind leak report when the
    interpreter exits, burying the last lines of every scoring run (and of pytest). So
    OpenImageIO is hidden while colour is first imported, unless something imported it
    already; a later ``import OpenImageIO`` works as usual.
    """
    with _IMPORT_LOCK:  # the scorer runs views in threads: one import, one sys.modules edit
        return _import_colour()


def _import_colour() -> ModuleType:
    import sys

    hide = "colour" not in sys.modules and "OpenImageIO" not in sys.modules
    if hide:
        sys.modules["OpenImageIO"] = None  # type: ignore[assignment]  # makes the import fail cleanly
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import colour
    finally:
        if hide:
            del sys.modules["OpenImageIO"]
    return colour


def d65_white() -> np.ndarray:
    """CIE 1931 2 degree D65 white point, xy chromaticity."""
    return np.asarray(colour_module().CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])


def srgb_to_lab_reference(rgb: np.ndarray) -> np.ndarray:
    """The slow, readable twin of :func:`srgb_to_lab`: colour-science's own calls."""
    colour = colour_module()
    white = d65_white()
    xyz = colour.sRGB_to_XYZ(np.asarray(rgb, dtype=np.float64), illuminant=white)
    return np.asarray(colour.XYZ_to_Lab(xyz, illuminant=white), dtype=np.float64)


_LAB_CONSTANTS: tuple[np.ndarray, np.ndarray, float] | None = None


def _lab_constants() -> tuple[np.ndarray, np.ndarray, float]:
    """(M [3, 3], white XYZ [3], decoding knee) exactly as colour-science uses them: M is read
    off ``colour.sRGB_to_XYZ`` on the linear basis vectors (so any chromatic adaptation it
    applies is in it), the white from ``colour.xy_to_XYZ``, the knee (values at or below it
    decode linearly) is colour's ``eotf_inverse_sRGB(0.0031308)``."""
    global _LAB_CONSTANTS
    if _LAB_CONSTANTS is None:
        colour = colour_module()
        white = d65_white()
        M = np.asarray(
            colour.sRGB_to_XYZ(np.eye(3), illuminant=white, apply_cctf_decoding=False), dtype=np.float64
        ).T  # column j = XYZ of linear primary j
        knee = float(colour.models.eotf_inverse_sRGB(0.0031308))
        _LAB_CONSTANTS = (M, np.asarray(colour.xy_to_XYZ(white), dtype=np.float64), knee)
    return _LAB_CONSTANTS


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB-encoded ``[..., 3]`` in [0, 1] -> CIELAB ``[..., 3]`` (D65, L in [0, 100]), float64.

    The formulas of colour-science's ``sRGB_to_XYZ`` then ``XYZ_to_Lab`` (IEC 61966-2-1
    decoding, CIE 1976 L*a*b* with its linear segment below (6/29)^3), vectorised in NumPy:
    about 4x faster than the colour-science calls on the scorer's image stacks, and equal to
    them to 1e-12 (``srgb_to_lab_reference``; a test compares the two).
    """
    M, white, knee = _lab_constants()
    v = np.asarray(rgb, dtype=np.float64)
    lin = np.where(v <= knee, v / 12.92, np.power(np.maximum(v + 0.055, 0.0) / 1.055, 2.4))
    xyz = lin @ (M.T / white)  # X / Xn, Y / Yn, Z / Zn
    f = np.where(xyz > (24.0 / 116.0) ** 3, np.cbrt(xyz), (841.0 / 108.0) * xyz + 16.0 / 116.0)
    out = np.empty_like(f)
    out[..., 0] = 116.0 * f[..., 1] - 16.0
    out[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    out[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return out


def to_gray_u8(rgb: np.ndarray) -> np.ndarray:
    """Composited RGB ``[N, H, W, 3]`` float -> 8-bit grayscale ``[N, H, W]`` uint8."""
    import cv2

    u8 = np.clip(np.rint(np.asarray(rgb, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
    return np.stack([cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) for img in u8])


def mask_u8(masks: np.ndarray) -> np.ndarray:
    """Boolean masks ``[N, H, W]`` -> uint8 0/255, the image Canny sees for silhouettes."""
    return np.where(masks, np.uint8(255), np.uint8(0))


def frames_gray(view: ViewData) -> np.ndarray:
    """``[K, H, W]`` uint8: 8-bit grayscale of the composited frames (DIS flow, EI and tsed use
    it; kept through ``ViewData.clear`` for tsed, which runs after the view metrics)."""
    return view.memo(_PREFIX + "frames_gray", lambda: to_gray_u8(view.frames_rgb), keep=True)


def lab_images(view: ViewData) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """CIELAB of the composited frames ``[K, H, W, 3]``, of GA ``[H, W, 3]`` and GB ``[H, W, 3]``
    (None for an endpoint the view does not have).

    One conversion of all K + 2 images, of their covered pixels only: where alpha is 0 the
    composited image is the background colour exactly, whose CIELAB is converted once
    (the renders are 60-80 % background, so this is 2-4x less work; ``srgb_to_lab`` is
    elementwise, so the values are those of converting every pixel).
    """

    def compute() -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        ends = [(g, rgb) for g, rgb in ((view.ga, view.ga_rgb), (view.gb, view.gb_rgb)) if g is not None]
        rgb = np.concatenate([view.frames_rgb] + [e[1][None] for e in ends])
        covered = np.concatenate([view.frames[..., 3]] + [e[0][None, ..., 3] for e in ends]) != 0
        lab = np.empty_like(rgb)
        lab[...] = srgb_to_lab(np.asarray(view.background, dtype=np.float64))
        lab[covered] = srgb_to_lab(rgb[covered])
        rest = iter(lab[view.K :])
        lab_a = next(rest) if view.ga_rgb is not None else None
        lab_b = next(rest) if view.gb_rgb is not None else None
        return lab[: view.K], lab_a, lab_b

    return view.memo(_PREFIX + "lab", compute)


def ssim_vs_endpoints(view: ViewData) -> dict[str, Any]:
    """SSIM of every composited frame against GA and GB, and of GA against GB.

    Returns ``{"a": [K], "b": [K], "ab": float}`` with ``a[k] = SSIM(F[k], GA)``,
    ``b[k] = SSIM(F[k], GB)`` and ``ab = SSIM(GA, GB)``; keys whose endpoint the view lacks
    are absent.
    """

    def compute() -> dict[str, Any]:
        from ._ssim import ssim_table

        if view.ga_rgb is not None and view.gb_rgb is not None:
            xs = np.concatenate([view.frames_rgb, view.ga_rgb[None]])
            table = ssim_table(xs, np.stack([view.ga_rgb, view.gb_rgb]))  # [K + 1, 2]
            return {"a": table[:-1, 0], "b": table[:-1, 1], "ab": float(table[-1, 1])}
        out: dict[str, Any] = {}
        for key, g in (("a", view.ga_rgb), ("b", view.gb_rgb)):
            if g is not None:
                out[key] = ssim_table(view.frames_rgb, g[None])[:, 0]
        return out

    return view.memo(_PREFIX + "ssim_vs_endpoints", compute)


def ssim_vs_endpoints_fg(view: ViewData) -> dict[str, Any]:
    """Foreground SSIM (``_ssim.ssim_table_fg``: the SSIM map averaged over the union of the two images'
    ``alpha > 0.5``) of every composited frame against GA and GB, and of GA against GB; the view must
    have both endpoints.

    Returns ``{"a": [K], "b": [K], "ab": float}`` as :func:`ssim_vs_endpoints` does.
    """

    def compute() -> dict[str, Any]:
        from ._ssim import ssim_table_fg

        xs = np.concatenate([view.frames_rgb, view.ga_rgb[None]])
        masks = np.concatenate([view.frame_masks, (view.ga[..., 3] > 0.5)[None]])
        refs = np.stack([view.ga_rgb, view.gb_rgb])
        _, fg = ssim_table_fg(xs, refs, masks, np.stack([view.ga[..., 3] > 0.5, view.gb[..., 3] > 0.5]))
        return {"a": fg[:-1, 0], "b": fg[:-1, 1], "ab": float(fg[-1, 1])}

    return view.memo(_PREFIX + "ssim_vs_endpoints_fg", compute)


def intermediate(view: ViewData) -> np.ndarray:
    """Indices k of the intermediate frames, ``0 < t_k < 1``."""
    return np.flatnonzero((view.times > 0.0) & (view.times < 1.0))
