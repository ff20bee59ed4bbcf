"""Delta-E: colour consistency of corresponding surface points in consecutive frames (paper metric).

Correspondences come from dense optical flow (OpenCV DIS, preset MEDIUM) on the 8-bit
grayscale of the composited frames; colours are compared in CIELAB (D65).
"""

from __future__ import annotations

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.metric import ViewData

from ._common import colour_module, frames_gray, lab_images

__all__ = ["delta_e", "delta_e_series", "flow_matches", "MIN_FLOW_SIDE"]

#: DIS refuses images whose width and height are both below this.
MIN_FLOW_SIDE = 12


def flow_matches(flow: np.ndarray, src_mask: np.ndarray, dst_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels p of ``src_mask`` whose flow target lies inside the image and in ``dst_mask``.

    ``flow``: ``[H, W, 2]`` float, ``flow[..., 0]`` the x (column) and ``flow[..., 1]`` the y
    (row) displacement; ``src_mask``, ``dst_mask``: ``[H, W]`` bool. The target of p = (y, x)
    is q = (y + rint(flow_y), x + rint(flow_x)) (round half to even).
    Returns ``(p, q)``: two ``[n, 2]`` int arrays of (row, column), matched pairs only.
    """
    H, W = src_mask.shape
    ys, xs = np.nonzero(src_mask & np.isfinite(flow).all(axis=-1))
    qy = ys + np.rint(flow[ys, xs, 1]).astype(np.int64)
    qx = xs + np.rint(flow[ys, xs, 0]).astype(np.int64)
    ok = (qy >= 0) & (qy < H) & (qx >= 0) & (qx < W)
    ok[ok] = dst_mask[qy[ok], qx[ok]]
    return np.stack([ys[ok], xs[ok]], axis=1), np.stack([qy[ok], qx[ok]], axis=1)


def delta_e(view: ViewData) -> dict[str, float]:
    """``delta_e``, ``delta_e_max``, ``delta_e_2000`` and ``delta_e_unmatched`` of one view.

    For k = 0..K-2, DIS flow from gray(F[k]) to gray(F[k+1]) matches each foreground pixel p
    of F[k] to q (see :func:`flow_matches`); with d(p) = DeltaE(Lab(F[k](p)), Lab(F[k+1](q))):

        step_k = mean over matched p of d(p)   (0 when no pixel of step k is matched)
        delta_e = mean_k step_k (CIE 1976),  delta_e_max = max_k step_k (CIE 1976),
        delta_e_2000 = mean_k step_k (CIEDE2000),
        delta_e_unmatched = sum_k #unmatched fg(F[k]) / sum_k #fg(F[k])  (0 when no foreground)

    Frames: ``view.frames`` ``[K, H, W, 4]`` with K >= 2.
    """
    steps76, steps00, unmatched = view.memo("texmorph_metrics.delta_e_steps", lambda: _delta_e_steps(view))
    return {
        "delta_e": float(steps76.mean()),
        "delta_e_max": float(steps76.max()),
        "delta_e_2000": float(steps00.mean()),
        "delta_e_unmatched": float(unmatched),
    }


def delta_e_series(view: ViewData) -> dict[str, dict]:
    """The CIE76 step_k of ``delta_e`` over the step midpoints (t_k + t_k+1) / 2."""
    steps76, _, _ = view.memo("texmorph_metrics.delta_e_steps", lambda: _delta_e_steps(view))
    t = np.asarray(view.times, dtype=np.float64)
    return {
        "delta_e_steps": {
            "x": (0.5 * (t[:-1] + t[1:])).tolist(),
            "y": steps76.tolist(),
            "xlabel": "t",
            "ylabel": "ΔE of the step (CIE76)",
        }
    }


def _delta_e_steps(view: ViewData) -> tuple[np.ndarray, np.ndarray, float]:
    import cv2

    K, H, W, _ = view.frames.shape
    if K < 2:
        raise TexmorphError(f"delta_e: needs at least 2 frames, got {K}")
    if max(H, W) < MIN_FLOW_SIDE:
        raise TexmorphError(f"delta_e: DIS optical flow needs width or height >= {MIN_FLOW_SIDE}, got {H}x{W}")
    gray = frames_gray(view)
    lab, _, _ = lab_images(view)
    masks = view.frame_masks
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)

    p_lab, q_lab, counts = [], [], np.zeros(K - 1, dtype=np.int64)
    n_fg = 0
    for k in range(K - 1):
        fg = int(masks[k].sum())
        n_fg += fg
        if fg == 0:
            continue
        flow = dis.calc(gray[k], gray[k + 1], None)
        p, q = flow_matches(flow, masks[k], masks[k + 1])
        counts[k] = len(p)
        p_lab.append(lab[k][p[:, 0], p[:, 1]])
        q_lab.append(lab[k + 1][q[:, 0], q[:, 1]])

    steps76 = np.zeros(K - 1)
    steps00 = np.zeros(K - 1)
    if counts.sum() > 0:
        colour = colour_module()
        p_all, q_all = np.concatenate(p_lab), np.concatenate(q_lab)
        d76 = np.asarray(colour.delta_E(p_all, q_all, method="CIE 1976"), dtype=np.float64)
        d00 = np.asarray(colour.delta_E(p_all, q_all, method="CIE 2000"), dtype=np.float64)
        step_of = np.repeat(np.arange(K - 1), counts)
        matched = counts > 0
        steps76[matched] = np.bincount(step_of, d76, minlength=K - 1)[matched] / counts[matched]
        steps00[matched] = np.bincount(step_of, d00, minlength=K - 1)[matched] / counts[matched]
    unmatched = (n_fg - int(counts.sum())) / n_fg if n_fg else 0.0
    return steps76, steps00, float(unmatched)
