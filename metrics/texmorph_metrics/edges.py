"""EI: edge integrity, the fragmentation of Canny edges per frame (paper metric)."""

from __future__ import annotations

import numpy as np

from texmorph.metric import ViewData

from ._common import frames_gray, mask_u8

__all__ = ["ei", "edge_fragments", "CANNY_LOW", "CANNY_HIGH"]

CANNY_LOW = 100
CANNY_HIGH = 200


def edge_fragments(gray: np.ndarray) -> int:
    """EI of one 8-bit image ``[H, W]`` uint8: n - 1 for n >= 1 edge components, else 0.

    Edges: ``cv2.Canny(gray, 100, 200, apertureSize=3, L2gradient=False)``, no blur;
    n = number of 8-connected components of the edge pixels (background not counted).
    """
    import cv2

    edges = cv2.Canny(np.ascontiguousarray(gray), CANNY_LOW, CANNY_HIGH, apertureSize=3, L2gradient=False)
    n_labels, _ = cv2.connectedComponents(edges, connectivity=8)
    return max(int(n_labels) - 2, 0)  # label 0 is the background; EI = n - 1 = n_labels - 2


def ei(view: ViewData) -> dict[str, float]:
    """``ei`` and ``ei_silhouette`` of one view: mean over all K frames of :func:`edge_fragments`.

    ``ei`` uses the 8-bit grayscale of the composited frames; ``ei_silhouette`` uses the
    foreground mask (alpha > 0.5) as a 0/255 image. Frames: ``view.frames`` ``[K, H, W, 4]``.
    """
    gray = frames_gray(view)
    masks = mask_u8(view.frame_masks)
    return {
        "ei": float(np.mean([edge_fragments(g) for g in gray])),
        "ei_silhouette": float(np.mean([edge_fragments(m) for m in masks])),
    }
