"""Masks made consistent across views (phone/hull.py) on a scene whose answer is known: a
sphere seen by a ring of pycolmap cameras, photographed as a lit disc on a dark ground;
one view's first mask loses half the object, another keeps a blob of background."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image


def _look_at(centre: np.ndarray) -> np.ndarray:
    """[4, 4] camera-to-world (OpenCV: x right, y down, z forward) looking at the origin."""
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c2w = np.eye(4)
    c2w[:3, :3] = np.stack([x, y, z], 1)
    c2w[:3, 3] = centre
    return c2w


@pytest.fixture(scope="module")
def sphere_scene(tmp_path_factory):
    import pycolmap

    from texmorph_datasets.phone.model import Reconstruction, View

    root = tmp_path_factory.mktemp("sphere")
    W, H, R = 160, 120, 0.5
    rng = np.random.default_rng(0)
    views, truth = [], {}
    for k in range(16):
        a = 2 * np.pi * k / 16
        centre = 3.0 * np.array([np.cos(a), np.sin(a), 0.35])
        cam = pycolmap.Camera(model="PINHOLE", width=W, height=H, params=[150, 150, W / 2, H / 2])
        c2w = _look_at(centre)
        name = f"{k:02d}.png"
        views.append(View(name, "PINHOLE", np.array([150, 150, W / 2, H / 2.0]), W, H, c2w, cam))
        # the sphere's silhouette: pixels whose ray passes within R of the origin
        yy, xx = np.mgrid[0:H, 0:W] + 0.5
        d = np.stack([(xx - W / 2) / 150, (yy - H / 2) / 150, np.ones_like(xx)], -1) @ c2w[:3, :3].T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        t = -(d @ centre)
        miss = np.linalg.norm(centre + t[..., None] * d, axis=-1)
        truth[name] = miss < R
        img = np.full((H, W, 3), 25, np.uint8) + rng.integers(0, 12, (H, W, 3)).astype(np.uint8)
        shade = (200 - 60 * (miss / R) ** 2).clip(0, 255).astype(np.uint8)
        img[truth[name]] = np.stack([shade, (shade * 0.8).astype(np.uint8), (shade * 0.5).astype(np.uint8)], -1)[
            truth[name]
        ]
        Image.fromarray(img).save(root / name)
    u = rng.normal(size=(400, 3))
    pts = R * u / np.linalg.norm(u, axis=1, keepdims=True)
    rec = Reconstruction(tuple(v.name for v in views), tuple(views), pts, np.zeros((400, 3), np.uint8), (), {})
    return rec, root, truth, pts


def test_voted_hull_repairs_a_view_that_lost_half_the_object_and_one_that_kept_background(sphere_scene):
    from texmorph_datasets.phone import mask_iou
    from texmorph_datasets.phone.hull import hull_masks, hull_silhouette, voted_hull

    rec, root, truth, pts = sphere_scene
    first = {n: m.copy() for n, m in truth.items()}
    first["03.png"][:, 80:] = False  # half the object lost
    first["11.png"][5:40, 5:40] = True  # a blob of background kept
    assert mask_iou(first["03.png"], truth["03.png"]) < 0.6
    assert mask_iou(first["11.png"], truth["11.png"]) < 0.8
    centres, size = voted_hull(rec, first, pts, vote=0.9, cells=64)
    # the same as the strict visual hull of the true masks (a ring of views leaves bulges at
    # the poles, so not quite the sphere): the two damaged views changed nothing
    exact, _ = voted_hull(rec, truth, pts, vote=1.0, cells=64)
    a, b = ({tuple(v) for v in np.round(c / size).astype(int)} for c in (centres, exact))
    assert len(a & b) / len(a | b) > 0.97
    r = np.linalg.norm(centres, axis=1)
    assert np.mean(r <= 0.5 + size) > 0.9 and r.max() < 0.6
    damaged, _ = voted_hull(rec, first, pts, vote=1.0, cells=64)  # the strict hull of the damaged masks loses half
    assert len(damaged) < 0.8 * len(exact)
    for n in ("03.png", "11.png"):
        assert mask_iou(hull_silhouette(rec.views[int(n[:2])], centres, size, 1.0), truth[n]) > 0.85
    seeds = {}
    for v in rec.views:  # the sparse points' pixels where they face the camera
        w2c = np.linalg.inv(v.c2w_cv)
        front = pts @ w2c[:3, :3].T + w2c[:3, 3]
        vis = (pts @ (v.centre / np.linalg.norm(v.centre))) > 0.2
        seeds[v.name] = np.asarray(v.camera.img_from_cam(front[vis]))
    out = hull_masks(rec, root, first, pts, seeds, vote=0.9, cells=64)
    for n in ("03.png", "11.png"):
        assert mask_iou(out[n], truth[n]) > 0.9, n
    assert np.mean([mask_iou(out[n], truth[n]) for n in truth]) > 0.9
    assert out.stats["rounds"] == 2 and out.stats["voxels"][0] == len(centres)


def test_hull_masks_refuse_missing_first_masks(sphere_scene):
    from texmorph.errors import TexmorphError
    from texmorph_datasets.phone.hull import hull_masks

    rec, root, truth, pts = sphere_scene
    partial = {n: m for n, m in truth.items() if n != "05.png"}
    with pytest.raises(TexmorphError, match=r"no first mask for 1 views \(\['05.png'\]\)"):
        hull_masks(rec, root, partial, pts)
