"""Plane-sweep stereo for the initialisation, on a tray rendered by Mitsuba: the fast cost
volume matches its slow twin, the depths agree with Mitsuba's where there is texture, and
the free space they prove opens the concavity."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from texmorph_gaussians.fitting import prepare_views
from texmorph_gaussians.fitting.init import stereo_carve, visual_hull
from texmorph_gaussians.fitting.stereo import (
    consistent_depths,
    features,
    neighbours,
    plane_sweep_depths,
    sweep_costs,
    sweep_costs_reference,
)

from .helpers import fresh_seed, mask_coverage, mitsuba_tray, top_centre

GRID = 40


@pytest.fixture(scope="module")
def tray():
    return mitsuba_tray()


def test_sweep_costs_match_the_reference_twin(tray):
    cams, imgs, _ = tray
    seed = fresh_seed()
    gen = torch.Generator().manual_seed(seed)
    cams, imgs = prepare_views(cams, imgs, 20)  # the twin loops over every pixel
    feats = torch.as_tensor(np.stack([features(i) for i in imgs]), dtype=torch.float32)
    alphas = torch.as_tensor(imgs[..., 3], dtype=torch.float32)
    ref = int(torch.randint(0, len(cams), (1,), generator=gen))
    nbrs = neighbours(cams, ref, 2)
    depths = 2.0 + torch.rand(5, generator=gen) * 1.4
    fast = sweep_costs(cams, feats, alphas, ref, nbrs, depths, window=2).double()
    slow = sweep_costs_reference(cams, feats, alphas, ref, nbrs, depths, window=2)
    assert fast.shape == slow.shape == (2, 5, 20, 20)
    # box-filtered moments in float32 against explicit float64 patches; flat patches (var ~ 0)
    # make ZNCC ill-conditioned, so compare where both patches have some texture
    err = (fast - slow).abs()
    assert float(err.median()) < 1e-4, f"seed {seed}"
    assert float((err < 1e-2).double().mean()) > 0.97, f"seed {seed}"


def test_neighbours_are_the_closest_views(tray):
    cams, _, _ = tray
    nb = neighbours(cams, 0, 3)
    assert 0 not in nb and len(set(nb)) == 3
    d = lambda k: float(np.dot(cams[k].position, cams[0].position))  # noqa: E731
    others = sorted((k for k in range(len(cams)) if k != 0), key=d, reverse=True)
    assert [d(k) for k in nb] == [d(k) for k in others[:3]]


def test_plane_sweep_depths_agree_with_mitsuba_on_the_textured_floor(tray):
    cams, imgs, truth = tray
    P, hull = visual_hull(cams, imgs, GRID)
    depths = consistent_depths(cams, plane_sweep_depths(cams, imgs, P, hull, GRID, planes=64), tol=0.6 * 2 / GRID)
    e = np.concatenate([np.abs(d - t)[(d > 0) & (t > 0)] for d, t in zip(depths, truth)])
    cover = np.mean([((d > 0) & (t > 0)).sum() / (t > 0).sum() for d, t in zip(depths, truth)])
    # a voxel is 0.05 wide; the outliers are at the rim, where a patch spans a depth edge
    assert np.median(e) < 0.03, np.median(e)
    assert np.mean(e < 0.05) > 0.7, np.mean(e < 0.05)
    assert 0.15 < cover < 0.9, cover  # the cells' edges are matched; the flat cells and the plain wall are not
    for d, img in zip(depths, imgs):
        assert not (d[img[..., 3] < 0.5] > 0).any()  # no depth outside the mask


def test_patches_across_the_silhouette_add_depths_at_the_mask_edge_only(tray):
    cams, imgs, truth = tray
    P, hull = visual_hull(cams, imgs, GRID)
    inner = plane_sweep_depths(cams, imgs, P, hull, GRID, planes=64)
    edge = plane_sweep_depths(cams, imgs, P, hull, GRID, planes=64, patch_in_mask=False)
    from scipy.ndimage import binary_erosion

    added = 0
    for a, b, img in zip(inner, edge, imgs):
        m = img[..., 3] > 0.5
        assert not (b[~m] > 0).any()  # still nothing outside the mask
        inside = binary_erosion(m, np.ones((5, 5), bool))
        np.testing.assert_array_equal(a[inside], b[inside])  # the same depths away from the edge
        assert not (a[m & ~inside] > 0).any()
        added += int((b[m & ~inside] > 0).sum())
    assert added > 0
    # the patches across the tray's rim span a depth edge: less accurate, but within a voxel (0.05)
    edge = consistent_depths(cams, edge, tol=0.6 * 2 / GRID)
    e = np.concatenate([np.abs(d - t)[(d > 0) & (t > 0)] for d, t in zip(edge, truth)])
    assert np.median(e) < 0.04, np.median(e)


@pytest.mark.parametrize("patch_in_mask", [True, False])
def test_stereo_carving_opens_the_concavity_and_keeps_the_silhouettes(tray, patch_in_mask):
    cams, imgs, _ = tray
    grid = GRID
    P, hull = visual_hull(cams, imgs, grid)
    carved = stereo_carve(cams, imgs, P, hull, grid, planes=64, patch_in_mask=patch_in_mask)
    assert carved.sum() < hull.sum() and not (carved & ~hull).any()

    assert top_centre(P, hull, grid) > 0.1, top_centre(P, hull, grid)
    assert top_centre(P, carved, grid) < -0.15, top_centre(P, carved, grid)
    for cam, img in zip(cams, imgs):
        assert mask_coverage(P, carved, grid, cam, img) > 0.98


def test_one_view_gives_no_depths(tray):
    cams, imgs, _ = tray
    P, hull = visual_hull(cams[:1], imgs[:1], GRID)
    (d,) = plane_sweep_depths(cams[:1], imgs[:1], P, hull, GRID, planes=8)
    assert d.shape == imgs.shape[1:3] and not d.any()
