"""The 3D-consistency metric (tsed): epipolar geometry against an independent computation,
its parameters pinned with literal values, and its calibration on real renders.

The geometry is checked against OpenCV's own eight-point estimate from exact projections
(not this module's formula). The decision thresholds are pinned by images whose answer
follows from the documented literal values: a rectified camera pair (the second camera
translated along the first one's x axis) has horizontal epipolar lines, so a frame shifted
vertically by d pixels has a median symmetric epipolar distance of about d.
"""

from __future__ import annotations

import numpy as np
import pytest

from texmorph.errors import TexmorphError
from texmorph.metric import PairData, ViewData
from texmorph.types import Camera
from texmorph_metrics import consistency as C


def _cams(w: int = 128):
    a = Camera.look_at([2.7, 0.0, 1.0], (0, 0, 0), (0, 0, 1), width=w, height=w, fov_x_deg=45.0, id="a")
    b = Camera.look_at([2.5, 1.0, 1.1], (0, 0, 0), (0, 0, 1), width=w, height=w, fov_x_deg=45.0, id="b")
    return a, b


def _rectified(w: int = 128):
    """Two cameras with the same orientation, the second 0.3 along the first's +x axis."""
    a = Camera.look_at([2.7, 0.0, 0.0], (0, 0, 0), (0, 0, 1), width=w, height=w, fov_x_deg=45.0, id="a")
    c2w = np.array(a.c2w)
    c2w[:3, 3] += 0.3 * c2w[:3, 0]
    b = Camera(a.width, a.height, a.fx, a.fy, a.cx, a.cy, c2w, "b")
    return a, b


def test_fundamental_matrix_agrees_with_opencv_eight_point():
    import cv2

    a, b = _cams()
    pts = np.random.default_rng(0).uniform(-0.6, 0.6, (60, 3))
    p1, p2 = a.project(pts), b.project(pts)
    F_cv, _ = cv2.findFundamentalMat(p1, p2, cv2.FM_8POINT)
    F = C.fundamental_matrix(a, b)
    F_cv = F_cv / np.linalg.norm(F_cv)
    assert min(np.abs(F - F_cv).max(), np.abs(F + F_cv).max()) < 1e-5
    assert np.abs(C.symmetric_epipolar_distance(F, p1, p2)).max() < 1e-8


def test_symmetric_epipolar_distance_by_hand():
    # rectified pair: epipolar lines are the image rows, both point-to-line distances are |dy|
    a, b = _rectified()
    F = C.fundamental_matrix(a, b)
    d = C.symmetric_epipolar_distance(F, np.array([[10.0, 20.0], [50.0, 60.0]]), np.array([[15.0, 23.0], [2.0, 60.0]]))
    assert d == pytest.approx([3.0, 0.0], abs=1e-9)


def test_parameters_are_the_documented_literals():
    assert (C.MIN_MATCHES, C.MAX_SED, C.RATIO, C.CONTRAST_THRESHOLD, C.UPSCALE_TO) == (10, 2.0, 0.8, 0.02, 256)
    assert [C.upscale_factor(s, s) for s in (64, 128, 256, 512)] == [4.0, 2.0, 1.0, 1.0]
    assert C.MAX_FRAMES == 5
    assert C.checked_frames(np.linspace(0, 1, 11)).tolist() == [1, 3, 5, 7, 9]
    assert C.checked_frames(np.linspace(0, 1, 5)).tolist() == [1, 2, 3]
    assert C.checked_frames(np.linspace(0, 1, 2)).tolist() == []


def _texture(w: int = 128) -> np.ndarray:
    """An opaque textured RGBA image (smooth random blobs, what SIFT finds many features on)."""
    import cv2

    rng = np.random.default_rng(3)
    img = cv2.resize(rng.random((16, 16, 3)).astype(np.float32), (w, w), interpolation=cv2.INTER_CUBIC)
    return np.concatenate([np.clip(img, 0, 1), np.ones((w, w, 1), np.float32)], -1)


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    import cv2

    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, img.shape[1::-1], flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def _pair(frames_a: np.ndarray, frames_b: np.ndarray, cams) -> PairData:
    times = tuple(np.linspace(0, 1, len(frames_a)))
    views = [ViewData(frames_a, None, None, times, camera_id="a"), ViewData(frames_b, None, None, times, camera_id="b")]
    return PairData("p", views, times=times, cameras={"a": cams[0], "b": cams[1]}, view_pairs=(("a", "b"),))


@pytest.mark.parametrize("dy, consistent", [(0.0, True), (1.6, True), (2.4, False), (4.0, False)])
def test_max_sed_is_two_pixels(dy, consistent):
    # along the epipolar lines (dx) any disparity is consistent; across them (dy) the median SED is dy
    img = _texture()
    shifted = _shift(img, 5.0, dy)
    v = C.tsed(_pair(np.stack([img] * 3), np.stack([shifted] * 3), _rectified()))
    assert v["tsed_matches"] >= 30
    assert v["tsed_sed"] == pytest.approx(dy, abs=0.25)
    assert v["tsed"] == (1.0 if consistent else 0.0)


def test_too_few_matches_is_not_consistent():
    # a flat frame has no features: nothing can be checked, so the frame is not consistent
    img = _texture()
    flat = np.concatenate([np.full((128, 128, 3), 0.5, np.float32), np.ones((128, 128, 1), np.float32)], -1)
    v = C.tsed(_pair(np.stack([img, flat, img]), np.stack([img, flat, img]), _rectified()))
    assert v["tsed"] == 0.0 and v["tsed_matches"] == 0.0
    assert v["tsed_sed"] == float("inf")  # no match anywhere: no median to report
    assert C.is_consistent(10, 2.0) and not C.is_consistent(9, 0.0) and not C.is_consistent(10, 2.01)


def test_only_intermediate_frames_count():
    img = _texture()
    bad = _shift(img, 0.0, 4.0)
    good = np.stack([img, img, img])
    # the endpoints of view b disagree, the intermediate one agrees: consistent
    v = C.tsed(_pair(good, np.stack([bad, img, bad]), _rectified()))
    assert v["tsed"] == 1.0


def test_pair_without_view_pairs_does_not_provide_it():
    img = np.stack([_texture()] * 3)
    p = _pair(img, img, _rectified())
    assert p.provides(("view_pairs",))
    p.view_pairs = ()
    assert not p.provides(("view_pairs",))
    p.view_pairs = (("a", "zz"),)
    assert not p.provides(("view_pairs",))
    with pytest.raises(TexmorphError, match="no view 'zz'"):
        p.view("zz")


@pytest.mark.slow
def test_ground_truth_is_consistent_and_per_view_warps_are_not(test_split):
    """Calibration on real renders: each view's ground truth at every t is 3D-consistent; the
    same frames warped by a different smooth field in each view are not."""
    import cv2

    from texmorph.imageio import read_rgba

    pair = test_split.pair("plate-bowl")
    assert pair.view_pairs == (("ring-00", "ring-00b"), ("ring-01", "ring-01b"), ("ring-02", "ring-02b"))
    K = test_split.K
    gt = {c: np.stack([read_rgba(pair.gt_source[c])] * K) for c in pair.cameras}

    def warped(c: str, seed: int) -> np.ndarray:
        H, W = gt[c].shape[1:3]
        d = cv2.resize(
            np.random.default_rng(seed).standard_normal((4, 4, 2)).astype(np.float32),
            (W, H),
            interpolation=cv2.INTER_CUBIC,
        )
        d *= 0.10 * W / np.abs(d).max()
        xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        return np.stack(
            [
                cv2.remap(f, xs + d[..., 0], ys + d[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                for f in gt[c]
            ]
        )

    def score(frames) -> dict[str, float]:
        views = [ViewData(frames[c], None, None, test_split.times, camera_id=c) for c in pair.cameras]
        return C.tsed(
            PairData(pair.id, views, times=test_split.times, cameras=dict(pair.cameras), view_pairs=pair.view_pairs)
        )

    good = score(gt)
    bad = score({c: warped(c, i) for i, c in enumerate(sorted(pair.cameras))})
    assert good["tsed"] == 1.0 and good["tsed_sed"] < 1.0
    assert bad["tsed"] <= 0.7 and bad["tsed_sed"] > 1.5 * good["tsed_sed"]


@pytest.mark.slow
def test_fast_matcher_equals_opencv_brute_force_on_real_renders(test_split):
    """The one-distance-matrix matcher against its twin (OpenCV's BFMatcher, run both ways):
    the same matches, in the same order, on every ground-truth view pair of the `test` split
    and on frames that share few features (A's render at one view, B's at its companion)."""
    from texmorph.imageio import read_rgba
    from texmorph_metrics._common import to_gray_u8

    sift = C._sift()
    compared = 0
    for pair in test_split.pairs:
        for a, b in pair.view_pairs:
            for src_a, src_b in ((pair.gt_source, pair.gt_source), (pair.gt_source, pair.gt_target)):
                fa, fb = (read_rgba(src[c]) for src, c in ((src_a, a), (src_b, b)))
                ga, gb = (to_gray_u8((f[..., :3] * f[..., 3:] + (1 - f[..., 3:]))[None])[0] for f in (fa, fb))
                f1, f2 = C._features(ga, sift, fa[..., 3]), C._features(gb, sift, fb[..., 3])
                assert f1[1] is not None and np.array_equal(f1[1], np.rint(f1[1]))  # integer-valued descriptors
                fast, ref = C._match(f1, f2), C._match_reference(f1, f2)
                np.testing.assert_array_equal(fast[0], ref[0])
                np.testing.assert_array_equal(fast[1], ref[1])
                compared += len(ref[0])
    assert compared > 200


def test_fast_matcher_handles_ties_and_tiny_sets_as_opencv_does():
    # duplicated descriptors make exact ties for the best and for the second best; a set of
    # one feature has no second best (no match at all, as OpenCV's knnMatch gives one neighbour)
    rng = np.random.default_rng(3)
    d1 = np.rint(rng.random((40, 128)) * 60).astype(np.float32)
    d2 = np.concatenate([d1[:10] + 1, d1[:5] + 1, np.rint(rng.random((20, 128)) * 60)]).astype(np.float32)
    p1, p2 = rng.random((40, 2)) * 100, rng.random((35, 2)) * 100
    for f1, f2 in (((p1, d1), (p2, d2)), ((p2, d2), (p1, d1)), ((p1[:1], d1[:1]), (p2, d2))):
        fast, ref = C._match(f1, f2), C._match_reference(f1, f2)
        np.testing.assert_array_equal(fast[0], ref[0])
        np.testing.assert_array_equal(fast[1], ref[1])
    # features 0-4 of image 1 have two identical candidates: the ratio test rejects them all
    got = C._match((p1, d1), (p2, d2))[0]
    assert not any((got == p1[i]).all(axis=1).any() for i in range(5))
    assert any((got == p1[i]).all(axis=1).any() for i in range(5, 10))


def _opencv_features(gray: np.ndarray, alpha: np.ndarray | None = None):
    """docs/metrics.md's steps 1-2 as direct OpenCV calls with the literal parameters: crop to the
    covered part (alpha > 0) plus 8 px (clipped to the frame), upscale by 256 / max(H, W) when below
    256 (cv2.INTER_CUBIC), cv2.SIFT_create(contrastThreshold=0.02), keypoints mapped back to the
    frame's pixels with pixel centres at j + 0.5."""
    import cv2

    H, W = gray.shape
    y0, y1, x0, x1 = 0, H, 0, W
    if alpha is not None and (alpha > 0).any():
        ys, xs = np.nonzero(alpha > 0)
        y0, y1, x0, x1 = max(0, ys.min() - 8), min(H, ys.max() + 9), max(0, xs.min() - 8), min(W, xs.max() + 9)
    crop = np.ascontiguousarray(gray[y0:y1, x0:x1])
    s = max(1.0, 256 / max(H, W))
    big = (
        crop
        if s == 1.0
        else cv2.resize(crop, (round(crop.shape[1] * s), round(crop.shape[0] * s)), interpolation=cv2.INTER_CUBIC)
    )
    kps, desc = cv2.SIFT_create(contrastThreshold=0.02).detectAndCompute(big, None)
    pts = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2) + 0.5
    pts = pts * [crop.shape[1] / big.shape[1], crop.shape[0] / big.shape[0]] + [x0, y0]
    return pts, desc


def test_features_are_opencv_sift_of_the_cropped_upscaled_frame():
    # the crop does change SIFT's output next to the silhouette (a coarse octave sees the crop's
    # border), so the 8 px margin is part of the definition, checked here with the other parameters
    import _metric_views as mv

    from texmorph_metrics._common import to_gray_u8

    cases = []
    # the last one cropped at the frame's edge
    for size, cx, cy in [(64, 0.45, 0.5), (128, 0.45, 0.5), (128, 0.2, 0.8)]:
        d = mv.disc(size, cx * size, cy * size, 0.3 * size)
        cases.append((to_gray_u8(mv.view(np.stack([d, d]), d, d).frames_rgb)[0], d[..., 3]))
    tex = to_gray_u8(_texture(128)[None, ..., :3])[0]
    cases += [
        (tex, None),
        (tex[:96], None),
        (tex[:, :100], None),  # s = 2 (both sides), 2.56 (not an integer)
        (to_gray_u8(_texture(256)[None, ..., :3])[0], None),  # no upscale
        (tex, np.zeros((128, 128))),
        (tex, np.ones((128, 128))),
    ]  # nothing covered / everything: no crop
    for i, (gray, alpha) in enumerate(cases):
        pts, desc = C._features(gray, C._sift(), alpha)
        ref_pts, ref_desc = _opencv_features(gray, alpha)
        assert pts.shape == ref_pts.shape and len(pts) > 0, i
        np.testing.assert_allclose(pts, ref_pts, rtol=0, atol=1e-9, err_msg=str(i))
        np.testing.assert_array_equal(desc, ref_desc, err_msg=str(i))


def test_each_frame_is_matched_with_the_same_frame_of_the_other_view():
    # a different texture at every t, the companion view its copy shifted along the epipolar
    # lines: every (view pair, t) is consistent only if frame k of one view meets frame k of the other
    import cv2

    def texture(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        img = cv2.resize(rng.random((16, 16, 3)).astype(np.float32), (128, 128), interpolation=cv2.INTER_CUBIC)
        return np.concatenate([np.clip(img, 0, 1), np.ones((128, 128, 1), np.float32)], -1)

    frames = np.stack([texture(10 + k) for k in range(5)])
    shifted = np.stack([_shift(f, 5.0, 0.0) for f in frames])
    v = C.tsed(_pair(frames, shifted, _rectified()))
    assert v["tsed"] == 1.0 and v["tsed_matches"] >= 30 and v["tsed_sed"] < 0.5


def test_a_view_pair_naming_a_missing_view_is_skipped():
    img = _texture()
    p = _pair(np.stack([img] * 3), np.stack([_shift(img, 5.0, 0.0)] * 3), _rectified())
    alone = C.tsed(p)
    p.view_pairs = (("a", "b"), ("a", "zz"), ("zz", "b"))
    assert C.tsed(p) == alone and alone["tsed"] == 1.0


def test_the_ratio_test_is_strict_and_two_features_are_enough():
    # descriptor distances of exactly 4 and 5 put the best at exactly 0.8 of the second best:
    # OpenCV's `distance < 0.8 * distance` rejects it, and so must the fast matcher
    d1 = np.zeros((2, 128), np.float32)
    d1[1, 1] = 60.0
    d2 = np.zeros((2, 128), np.float32)
    d2[0, 0], d2[1, 0] = 4.0, 5.0
    p1, p2 = np.array([[1.0, 1.0], [2.0, 2.0]]), np.array([[3.0, 3.0], [4.0, 4.0]])
    for f1, f2 in (((p1, d1), (p2, d2)), ((p2, d2), (p1, d1))):
        ref, fast = C._match_reference(f1, f2), C._match(f1, f2)
        np.testing.assert_array_equal(fast[0], ref[0])
        np.testing.assert_array_equal(fast[1], ref[1])
    assert len(C._match((p1, d1), (p2, d2))[0]) == 0
    # two features on each side, each far nearer one of the other side's: both match
    d2 = np.zeros((2, 128), np.float32)
    d2[0, 2], d2[1, 1] = 1.0, 59.0
    got, ref = C._match((p1, d1), (p2, d2)), C._match_reference((p1, d1), (p2, d2))
    assert len(got[0]) == 2 and np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    # one feature on a side: no second best, no match (OpenCV's knnMatch has one neighbour)
    assert len(C._match((p1[:1], d1[:1]), (p2, d2))[0]) == 0 == len(C._match_reference((p1[:1], d1[:1]), (p2, d2))[0])


def test_fast_matcher_equals_opencv_on_sift_features_of_a_texture():
    # hundreds of real SIFT descriptors, many near the ratio bar: the fast matcher's distances
    # must be OpenCV's exactly (the same matches), not only its nearest neighbours
    import cv2

    from texmorph_metrics._common import to_gray_u8

    img = _texture(192)
    M = cv2.getRotationMatrix2D((96, 96), 7.0, 1.05)
    other = cv2.warpAffine(img, M, (192, 192), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    sift = C._sift()
    f1, f2 = (C._features(to_gray_u8(x[None, ..., :3])[0], sift) for x in (img, other))
    assert len(f1[0]) > 60 and len(f2[0]) > 60
    fast, ref = C._match(f1, f2), C._match_reference(f1, f2)
    assert len(ref[0]) > 20
    np.testing.assert_array_equal(fast[0], ref[0])
    np.testing.assert_array_equal(fast[1], ref[1])


def test_the_ratio_test_sees_true_distances_of_unit_norm_descriptors():
    # SIFT descriptors have norm about 512; a best match at 0.82 of the second best (246 against
    # 300) must be rejected. Distances computed with any other weight on the dot product (which
    # keeps the nearest neighbours of equal-norm vectors) move it across the 0.8 bar
    def at(distance: float, axis: int) -> np.ndarray:
        theta = 2 * np.arcsin(distance / 1024.0)
        v = np.zeros(128)
        v[0], v[axis] = 512 * np.cos(theta), 512 * np.sin(theta)
        return np.rint(v)

    d1 = np.zeros((2, 128), np.float32)
    d1[0, 0], d1[1, 3] = 512.0, 512.0
    for best, second, matched in ((246.0, 300.0, False), (230.0, 300.0, True)):
        d2 = np.stack([at(best, 1), at(second, 2)]).astype(np.float32)
        f1, f2 = (np.array([[1.0, 1.0], [2.0, 2.0]]), d1), (np.array([[3.0, 3.0], [4.0, 4.0]]), d2)
        ref, fast = C._match_reference(f1, f2), C._match(f1, f2)
        assert len(ref[0]) == len(fast[0]) == (1 if matched else 0), (best, second)
        np.testing.assert_array_equal(fast[0], ref[0])
