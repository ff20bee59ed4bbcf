"""Object masks: matched from a user folder, or computed with GrabCut from the sparse points."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError

__all__ = ["match_masks", "read_mask", "grabcut_mask", "compute_masks", "mask_iou", "MASK_PATTERNS"]

log = logging.getLogger(__name__)

#: Mask file names tried for a photo ``IMG_1.JPG``, in this order, in the mask folder:
#: ``IMG_1.png`` (same stem), ``IMG_1_mask.png``, ``IMG_1.JPG.png`` (COLMAP's naming), and
#: the same with ``.jpg``/``.jpeg`` masks (thresholded at 128).
MASK_PATTERNS = (
    "{stem}.png",
    "{stem}_mask.png",
    "{name}.png",
    "{stem}.jpg",
    "{stem}_mask.jpg",
    "{stem}.jpeg",
    "{stem}_mask.jpeg",
    "{stem}.JPG",
    "{stem}_mask.JPG",
)


def match_masks(masks_dir: str | Path, names: Sequence[str]) -> dict[str, Path]:
    """The mask file of every photo in ``names``; a photo without one is an error that
    lists the names tried."""
    masks_dir = Path(masks_dir)
    if not masks_dir.is_dir():
        raise TexmorphError(f"mask folder {masks_dir} does not exist or is not a folder")
    out: dict[str, Path] = {}
    missing = []
    for n in names:
        stem = Path(n).stem
        hit = next(
            (
                masks_dir / p.format(stem=stem, name=n)
                for p in MASK_PATTERNS
                if (masks_dir / p.format(stem=stem, name=n)).is_file()
            ),
            None,
        )
        if hit is None:
            missing.append(n)
        else:
            out[n] = hit
    if missing:
        example = Path(missing[0]).stem
        raise TexmorphError(
            f"{len(missing)} of {len(names)} photos have no mask in {masks_dir}: {missing[:10]}"
            f"{' ...' if len(missing) > 10 else ''}; for {missing[0]} expected one of "
            f"{[p.format(stem=example, name=missing[0]) for p in MASK_PATTERNS[:3]]}"
        )
    return out


def read_mask(path: str | Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """A mask image as bool ``[H, W]`` (white = object: grey value >= 128, alpha ignored);
    ``size`` = (width, height) it must have."""
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        arr = np.asarray(im.convert("L")) >= 128
    if size is not None and (arr.shape[1], arr.shape[0]) != tuple(size):
        raise TexmorphError(f"mask {path} is {arr.shape[1]}x{arr.shape[0]}, its photo is {size[0]}x{size[1]}")
    return arr


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks (1 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def grabcut_mask(
    rgb: np.ndarray,
    seeds_xy: np.ndarray,
    *,
    work_size: int = 640,
    hull_dilation: float = 0.12,
    white_level: int = 235,
    iterations: int = 5,
) -> np.ndarray:
    """Object mask of one photo by GrabCut, seeded from the projections of its object points.

    ``rgb`` uint8 ``[H, W, 3]``; ``seeds_xy`` ``[N, 2]`` pixel coordinates (x right, y down,
    pixel centres at +0.5) of sparse object points seen in this photo. Seeds: the points
    themselves (small discs) are sure foreground, their convex hull probable foreground,
    the hull dilated by ``hull_dilation`` of its size probable background, and everything
    beyond it, as well as near-white pixels (all channels >= ``white_level``) more than
    that margin away, sure background. GrabCut runs at ``work_size`` on the long side and
    the result is scaled back. Returns bool ``[H, W]``.
    """
    import cv2

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise TexmorphError(f"grabcut_mask: rgb must be uint8 [H, W, 3], got {rgb.dtype} {list(rgb.shape)}")
    seeds_xy = np.asarray(seeds_xy, dtype=np.float64).reshape(-1, 2)
    H, W = rgb.shape[:2]
    s = min(1.0, work_size / max(H, W))
    w, h = max(1, round(W * s)), max(1, round(H * s))
    small = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA) if s < 1 else rgb.copy()
    pts = seeds_xy * np.array([w / W, h / H]) - 0.5
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)]
    if len(pts) < 3:
        return np.zeros((H, W), bool)
    hull = cv2.convexHull(np.round(pts).astype(np.int32))
    fg_prob = np.zeros((h, w), np.uint8)
    cv2.fillConvexPoly(fg_prob, hull, 1)
    x0, y0, bw, bh = cv2.boundingRect(hull)
    r = max(2, int(round(hull_dilation * max(bw, bh))))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    near = cv2.dilate(fg_prob, kernel)
    gc = np.full((h, w), cv2.GC_BGD, np.uint8)
    gc[near == 1] = cv2.GC_PR_BGD
    gc[fg_prob == 1] = cv2.GC_PR_FGD
    sure = np.zeros((h, w), np.uint8)
    for x, y in np.round(pts).astype(int):
        cv2.circle(sure, (int(x), int(y)), 1, 1, -1)
    gc[(sure == 1) & (fg_prob == 1)] = cv2.GC_FGD
    white = (small >= white_level).all(axis=2)
    gc[white & (fg_prob == 0)] = cv2.GC_BGD
    fg = grabcut_from_seeds(small, gc, sure == 1, iterations)
    if s < 1:
        fg = cv2.resize(fg.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR) >= 0.5
    return fg.astype(bool)


def grabcut_from_seeds(rgb: np.ndarray, gc: np.ndarray, keep: np.ndarray, iterations: int) -> np.ndarray:
    """GrabCut of ``rgb`` uint8 ``[h, w, 3]`` from the seed labels ``gc`` ``[h, w]`` (OpenCV's
    GC_BGD / GC_PR_BGD / GC_PR_FGD / GC_FGD, updated in place); of the foreground, the
    connected components that overlap ``keep`` (bool ``[h, w]``) are kept (GrabCut leaves
    specks of look-alike background), closed with a 5 px ellipse. Returns uint8 ``[h, w]``."""
    import cv2

    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), gc, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    fg = np.isin(gc, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.uint8)
    n, lab = cv2.connectedComponents(fg, connectivity=8)
    if n > 2:
        labels = np.unique(lab[keep])
        fg = np.isin(lab, labels[labels > 0]).astype(np.uint8)
    return cv2.morphologyEx(fg, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))


def compute_masks(
    images_dir: Path,
    names: Sequence[str],
    seeds: Mapping[str, np.ndarray],
    progress: Callable[[int, int, str], None] | None = None,
    **kw,
) -> dict[str, np.ndarray]:
    """:func:`grabcut_mask` for every photo in ``names``; ``seeds[name]`` ``[N, 2]`` pixels."""
    from PIL import Image

    out = {}
    for k, n in enumerate(names):
        with Image.open(Path(images_dir) / n) as im:
            rgb = np.asarray(im.convert("RGB"))
        out[n] = grabcut_mask(rgb, seeds.get(n, np.zeros((0, 2))), **kw)
        if progress:
            progress(k + 1, len(names), f"GrabCut mask {n}")
    return out
