"""Can the evaluation ring support an epipolar (TSED-style) consistency metric? Probe on ground truth.

For every pair of neighbouring evaluation cameras of a split, on the ground-truth endpoint
renders (which are 3D-consistent by construction), prints the number of SIFT matches
(Lowe ratio 0.75) and the median symmetric epipolar distance of the matches under the
known cameras, and, as a control, the same under the fundamental matrix of a wrong camera
pair (three cameras further). A ring that can carry the metric shows many matches and a
median of about a pixel on ground truth, clearly below the control.

    .venv/bin/python benchmarks/probe_tsed_ring.py mini [pair,pair]

Measured (2026-12-15, log in benchmarks/logs/tsed_ring.md): the 8-camera ring at 45
degrees does not: 0-35 matches per view pair at 128 px, medians of 5-20 px on half of the
ground-truth view pairs (periodic textures and wide baselines give wrong matches).
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from texmorph.imageio import read_rgba
from texmorph.splits import load_split


GL2CV = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera axes -> OpenCV's


def intrinsics(c) -> np.ndarray:
    return np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])


def fundamental(c1, c2) -> np.ndarray:
    """F with x2^T F x1 = 0 for pixel coordinates of camera c1 (x1) and c2 (x2)."""
    w1, w2 = np.linalg.inv(c1.c2w @ GL2CV), np.linalg.inv(c2.c2w @ GL2CV)
    R = w2[:3, :3] @ w1[:3, :3].T
    t = w2[:3, 3] - R @ w1[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    return np.linalg.inv(intrinsics(c2)).T @ tx @ R @ np.linalg.inv(intrinsics(c1))


def sed(F: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """Symmetric epipolar distance of matches (pixels): the mean of the two point-to-line distances."""
    h1, h2 = np.c_[p1, np.ones(len(p1))], np.c_[p2, np.ones(len(p2))]
    l2, l1 = h1 @ F.T, h2 @ F
    d2 = np.abs((l2 * h2).sum(1)) / np.hypot(l2[:, 0], l2[:, 1])
    d1 = np.abs((l1 * h1).sum(1)) / np.hypot(l1[:, 0], l1[:, 1])
    return 0.5 * (d1 + d2)


def u8(img: np.ndarray) -> np.ndarray:
    rgb = img[..., :3] * img[..., 3:] + (1 - img[..., 3:])  # over white
    return cv2.cvtColor(np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)


sift = cv2.SIFT_create()
bf = cv2.BFMatcher(cv2.NORM_L2)


def match(a, b):
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    m = [x[0] for x in bf.knnMatch(da, db, k=2) if len(x) == 2 and x[0].distance < 0.75 * x[1].distance]
    return (
        np.array([ka[x.queryIdx].pt for x in m]).reshape(-1, 2),
        np.array([kb[x.trainIdx].pt for x in m]).reshape(-1, 2),
    )


def main() -> None:
    split = load_split(sys.argv[1] if len(sys.argv) > 1 else "mini")
    pairs = sys.argv[2].split(",") if len(sys.argv) > 2 else [p.id for p in split.pairs]
    for pid in pairs:
        p = split.pair(pid)
        cams = list(p.cameras)
        for side, gts in (("A", p.gt_source), ("B", p.gt_target)):
            out = []
            for i in range(len(cams)):
                c1, c2 = cams[i], cams[(i + 1) % len(cams)]
                p1, p2 = match(u8(read_rgba(gts[c1])), u8(read_rgba(gts[c2])))
                d = sed(fundamental(p.cameras[c1], p.cameras[c2]), p1, p2) if len(p1) else np.array([np.inf])
                fw = fundamental(p.cameras[c1], p.cameras[cams[(i + 3) % len(cams)]])
                dw = sed(fw, p1, p2) if len(p1) else np.array([np.inf])
                out.append((len(p1), float(np.median(d)), float(np.median(dw))))
            print(
                f"{pid} {side} matches {[o[0] for o in out]} median SED (px) {[round(o[1], 2) for o in out]} "
                f"wrong-F control {[round(o[2], 1) for o in out]}",
                flush=True,
            )


if __name__ == "__main__":
    main()
