"""3D consistency across views: TSED (Yu et al. 2023), from the frames and the known cameras.

At every intermediate time t_k, the frames of two close evaluation cameras (a ring camera
and its companion, ``ring-00`` / ``ring-00b``; ``PairData.view_pairs``) must show one 3D
object. SIFT features are matched between the two frames and each match is measured against
the epipolar geometry of the known cameras: its symmetric epipolar distance (SED, pixels)

    SED = (d(x2, F x1) + d(x1, F^T x2)) / 2,   d(x, l) = |l . x~| / sqrt(l1^2 + l2^2)

where F is the fundamental matrix of the two cameras. A (view pair, t_k) is *consistent*
when it has at least ``MIN_MATCHES`` matches and their median SED is at most ``MAX_SED``
pixels; ``tsed`` is the share of consistent (view pair, t_k), over the checked frames of
every view pair of the pair: the intermediate frames (0 < t_k < 1), at most ``MAX_FRAMES``
of them evenly spaced (each costs two SIFT extractions). A frame with too few matches (empty, blurred,
noise) is not consistent: nothing in it can be checked.

Parameters (version 1; docs/metrics.md pins them, tests pin them with literal values):
composited over the split's background, 8-bit grayscale as the other metrics
(``_common.to_gray_u8``); cropped to the covered part (alpha > 0) plus ``CROP_MARGIN`` = 8
pixels (part of the definition: SIFT sees the crop's border); images smaller than 256 px on
their longer side upscaled by s = 256 / max(H, W), the crop's size rounded to whole pixels
(bicubic, ``cv2.INTER_CUBIC``; SIFT finds 2-5x more matches on the benchmark's 64-128 px
renders), keypoints mapped back to the frame's
pixels; ``cv2.SIFT_create(contrastThreshold=0.02)`` (OpenCV's other defaults); exact
nearest neighbours in L2, Lowe ratio test 0.8, kept only if mutual (the best match both
ways); ``MIN_MATCHES = 10``; ``MAX_SED = 2.0`` pixels of the frame at any resolution.

Also returned: ``tsed_sed``, the median SED over all matches of all intermediate frames
(pixels; lower is better), and ``tsed_matches``, the mean number of matches per
(view pair, t_k), which says how much the consistency figure rests on.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from texmorph.metric import PairData

from ._common import frames_gray

__all__ = [
    "tsed",
    "fundamental_matrix",
    "symmetric_epipolar_distance",
    "sift_matches",
    "tsed_frame_pairs",
    "upscale_factor",
    "is_consistent",
    "checked_frames",
    "MAX_FRAMES",
    "MIN_MATCHES",
    "MAX_SED",
    "RATIO",
    "CONTRAST_THRESHOLD",
    "UPSCALE_TO",
]

#: a (view pair, t) needs at least this many matches to be checked at all
MIN_MATCHES = 10
#: the largest median symmetric epipolar distance (pixels) of a consistent (view pair, t)
MAX_SED = 2.0
#: Lowe's ratio test: best / second-best descriptor distance below this
RATIO = 0.8
#: SIFT's contrast threshold (OpenCV's default is 0.04; the renders' smooth textures need less)
CONTRAST_THRESHOLD = 0.02
#: frames are upscaled (bicubic) by UPSCALE_TO / max(H, W) when their longer side is shorter than this
UPSCALE_TO = 256

_GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def fundamental_matrix(cam1: Any, cam2: Any) -> np.ndarray:
    """``F [3, 3]`` with ``x2~^T F x1~ = 0`` for image points x1 of ``cam1`` and x2 of ``cam2``.

    Image coordinates follow texmorph's convention (pixel centres at ``j + 0.5, i + 0.5``),
    from the cameras' intrinsics and OpenGL camera-to-world matrices.

    >>> from texmorph.types import Camera
    >>> a = Camera.look_at([2.7, 0, 1], width=64, height=64, fov_x_deg=45)
    >>> b = Camera.look_at([2.6, 0.7, 1], width=64, height=64, fov_x_deg=45)
    >>> x = np.array([[0.1, 0.2, 0.3]])
    >>> p1, p2 = np.c_[a.project(x), [1.0]], np.c_[b.project(x), [1.0]]
    >>> abs(float(p2[0] @ fundamental_matrix(a, b) @ p1[0])) < 1e-9
    True
    """
    w1 = np.linalg.inv(np.asarray(cam1.c2w, dtype=np.float64) @ _GL_TO_CV)  # world -> OpenCV camera 1
    w2 = np.linalg.inv(np.asarray(cam2.c2w, dtype=np.float64) @ _GL_TO_CV)
    R = w2[:3, :3] @ w1[:3, :3].T
    t = w2[:3, 3] - R @ w1[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    F = np.linalg.inv(cam2.K).T @ tx @ R @ np.linalg.inv(cam1.K)
    return F / np.linalg.norm(F)


def symmetric_epipolar_distance(F: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> np.ndarray:
    """SED ``[N]`` (pixels) of matches ``p1 [N, 2]`` (camera 1) <-> ``p2 [N, 2]`` (camera 2)."""
    h1 = np.c_[np.asarray(p1, dtype=np.float64), np.ones(len(p1))]
    h2 = np.c_[np.asarray(p2, dtype=np.float64), np.ones(len(p2))]
    l2 = h1 @ F.T  # epipolar lines of x1 in image 2
    l1 = h2 @ F  # epipolar lines of x2 in image 1
    d2 = np.abs((l2 * h2).sum(1)) / np.hypot(l2[:, 0], l2[:, 1])
    d1 = np.abs((l1 * h1).sum(1)) / np.hypot(l1[:, 0], l1[:, 1])
    return 0.5 * (d1 + d2)


def _sift() -> Any:
    import cv2

    return cv2.SIFT_create(contrastThreshold=CONTRAST_THRESHOLD)


def upscale_factor(height: int, width: int) -> float:
    """``UPSCALE_TO / max(height, width)``, at least 1."""
    return max(1.0, UPSCALE_TO / max(int(height), int(width)))


#: at most this many intermediate frames are checked, evenly spaced (K = 11: t = 0.1, 0.3, 0.5, 0.7, 0.9)
MAX_FRAMES = 5


def checked_frames(times: np.ndarray) -> np.ndarray:
    """Indices k of the frames tsed checks: the intermediate ones (0 < t_k < 1), at most
    ``MAX_FRAMES`` of them, evenly spaced among them (the first and the last included)."""
    ks = np.flatnonzero((np.asarray(times) > 0.0) & (np.asarray(times) < 1.0))
    if len(ks) <= MAX_FRAMES:
        return ks
    return ks[np.rint(np.linspace(0, len(ks) - 1, MAX_FRAMES)).astype(int)]


#: margin (pixels of the frame) kept around the foreground when frames are cropped before SIFT
CROP_MARGIN = 8


def _crop_box(alpha: np.ndarray | None, H: int, W: int) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1): the frame's covered part (alpha > 0) plus ``CROP_MARGIN``, or all of it.

    Outside it the composited frame is the flat background, where SIFT finds no keypoints;
    but its scale space sees the crop's border, so the margin changes the keypoints found
    near the object (it is part of tsed's definition, pinned by a test), and the crop saves
    the time of searching the background.
    """
    if alpha is None:
        return 0, H, 0, W
    ys, xs = np.nonzero(alpha > 0)
    if len(ys) == 0:
        return 0, H, 0, W
    m = CROP_MARGIN
    return max(0, ys.min() - m), min(H, ys.max() + 1 + m), max(0, xs.min() - m), min(W, xs.max() + 1 + m)


def _features(gray: np.ndarray, sift: Any, alpha: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Keypoints ``[N, 2]`` in texmorph image coordinates of ``gray [H, W]`` and descriptors ``[N, 128]``."""
    import cv2

    H, W = gray.shape[:2]
    s = upscale_factor(H, W)
    y0, y1, x0, x1 = _crop_box(alpha, H, W)
    crop = np.ascontiguousarray(gray[y0:y1, x0:x1])
    big = (
        crop
        if s == 1
        else cv2.resize(crop, (round(crop.shape[1] * s), round(crop.shape[0] * s)), interpolation=cv2.INTER_CUBIC)
    )
    kps, desc = sift.detectAndCompute(big, None)
    # OpenCV puts the centre of pixel 0 at 0, texmorph at 0.5; resize maps centres x + 0.5 -> s (x + 0.5)
    scale = np.array([big.shape[1] / crop.shape[1], big.shape[0] / crop.shape[0]])  # exact, after rounding
    pts = (np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2) + 0.5) / scale + np.array([x0, y0])
    return pts, desc


def _match(
    f1: tuple[np.ndarray, np.ndarray | None], f2: tuple[np.ndarray, np.ndarray | None]
) -> tuple[np.ndarray, np.ndarray]:
    """Mutual ratio-test matches between two feature sets: points ``[M, 2]``, ``[M, 2]``.

    The same matches as :func:`_match_reference` (OpenCV's exact matcher), from one distance
    matrix instead of two matcher runs: OpenCV's SIFT descriptors are integer-valued, so
    the squared L2 distances are exact integers in float32 whatever the summation order,
    and their square roots are the distances OpenCV compares (IEEE square roots
    are correctly rounded). Ties keep the lower index, as OpenCV does.
    """
    (p1, d1), (p2, d2) = f1, f2
    empty = np.zeros((0, 2))
    if d1 is None or d2 is None or len(p1) < 2 or len(p2) < 2:
        return empty, empty
    a, b = np.asarray(d1, dtype=np.float32), np.asarray(d2, dtype=np.float32)
    if not (np.array_equal(a, np.rint(a)) and np.array_equal(b, np.rint(b))):
        return _match_reference(f1, f2)  # not OpenCV SIFT's integer descriptors: no exactness argument
    # squared distances: integers below 2^24 (descriptors are scaled to norm 512), exact in float32
    sq = np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T), 0.0)  # [N1, N2]
    dist = np.sqrt(sq)
    rows = np.arange(len(a))
    first = np.argmin(dist, axis=1)  # best (the lower index on ties)
    best = dist[rows, first].astype(np.float64)
    dist[rows, first] = np.inf
    second = dist[rows, np.argmin(dist, axis=1)].astype(np.float64)
    dist[rows, first] = best
    back = np.argmin(dist, axis=0)  # best of image 1 for each feature of image 2 (the lower index on ties)
    keep = (best < RATIO * second) & (back[first] == rows)
    if not keep.any():
        return empty, empty
    return p1[rows[keep]], p2[first[keep]]


def _match_reference(
    f1: tuple[np.ndarray, np.ndarray | None], f2: tuple[np.ndarray, np.ndarray | None]
) -> tuple[np.ndarray, np.ndarray]:
    """The readable twin of :func:`_match`: OpenCV's brute-force matcher, twice."""
    import cv2

    (p1, d1), (p2, d2) = f1, f2
    empty = np.zeros((0, 2))
    if d1 is None or d2 is None or len(p1) < 2 or len(p2) < 2:
        return empty, empty
    bf = cv2.BFMatcher(cv2.NORM_L2)  # exact nearest neighbours
    fwd = bf.knnMatch(d1, d2, k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(d2, d1, k=1) if m}
    keep = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in fwd
        if len(m) == 2 and m[0].distance < RATIO * m[1].distance and back.get(m[0].trainIdx) == m[0].queryIdx
    ]
    if not keep:
        return empty, empty
    i, j = np.array(keep).T
    return p1[i], p2[j]


def sift_matches(gray1: np.ndarray, gray2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Matches ``([M, 2], [M, 2])`` between two 8-bit grayscale images (texmorph coordinates)."""
    sift = _sift()
    return _match(_features(gray1, sift), _features(gray2, sift))


def tsed_frame_pairs(
    gray1: np.ndarray,
    gray2: np.ndarray,
    F: np.ndarray,
    alpha1: np.ndarray | None = None,
    alpha2: np.ndarray | None = None,
) -> list[tuple[int, float, np.ndarray]]:
    """Per frame k of two views ``[N, H, W]`` uint8 (and their alphas ``[N, H, W]``, which only
    bound where features are looked for): (matches, median SED or inf, SEDs ``[M]``).

    The SIFT extractions run in the scorer's thread pool size (``TEXMORPH_SCORE_THREADS``;
    OpenCV releases the GIL; each thread has its own detector); the result does not depend on
    the order they finish in.
    """
    from concurrent.futures import ThreadPoolExecutor

    from texmorph.scoring import library_threads, score_threads

    local = threading.local()

    def feats(job: tuple[np.ndarray, np.ndarray | None]) -> tuple[np.ndarray, np.ndarray | None]:
        if not hasattr(local, "sift"):
            local.sift = _sift()
        return _features(job[0], local.sift, job[1])

    n = len(gray1)
    jobs = [(gray1[k], None if alpha1 is None else alpha1[k]) for k in range(n)] + [
        (gray2[k], None if alpha2 is None else alpha2[k]) for k in range(n)
    ]
    workers = score_threads()
    if workers > 1:
        with ThreadPoolExecutor(workers) as ex, library_threads(1):
            fs = list(ex.map(feats, jobs))
    else:
        fs = [feats(j) for j in jobs]
    out = []
    for k in range(n):
        p1, p2 = _match(fs[k], fs[n + k])
        d = symmetric_epipolar_distance(F, p1, p2) if len(p1) else np.zeros(0)
        out.append((len(p1), float(np.median(d)) if len(d) else float("inf"), d))
    return out


def is_consistent(n_matches: int, median_sed: float) -> bool:
    """Whether a (view pair, t) with ``n_matches`` matches of median SED ``median_sed`` (pixels) is consistent."""
    return n_matches >= MIN_MATCHES and median_sed <= MAX_SED


def tsed(pair: PairData) -> dict[str, float]:
    """``tsed`` (share of consistent (view pair, t_k); higher is better), ``tsed_sed`` (median SED
    of all matches, pixels) and ``tsed_matches`` (mean matches per (view pair, t_k))."""
    consistent, n_matches, seds = [], [], []
    have = {v.camera_id for v in pair.views}
    for a, b in pair.view_pairs:
        if a not in have or b not in have or a not in pair.cameras or b not in pair.cameras:
            continue
        va, vb = pair.view(a), pair.view(b)
        ks = checked_frames(va.times)
        if len(ks) == 0:
            continue
        F = fundamental_matrix(pair.cameras[a], pair.cameras[b])
        for n, med, d in tsed_frame_pairs(
            frames_gray(va)[ks], frames_gray(vb)[ks], F, va.frames[ks, ..., 3], vb.frames[ks, ..., 3]
        ):
            consistent.append(is_consistent(n, med))
            n_matches.append(n)
            seds.append(d)
        va.clear()
        vb.clear()
    if not consistent:
        return {}
    all_d = np.concatenate(seds) if seds else np.zeros(0)
    return {
        "tsed": float(np.mean(consistent)),
        "tsed_sed": float(np.median(all_d)) if len(all_d) else float("inf"),
        "tsed_matches": float(np.mean(n_matches)),
    }
