"""The pyrender mesh renderer against the camera model and against Mitsuba.

The same textured object of the real `test` split, at the same evaluation camera:
Mitsuba under the `ambient` lighting (a constant environment of radiance 1, so a diffuse
convex surface shows exactly its albedo) and pyrender's flat colours must agree on the
silhouette (IoU >= 0.99) and on the colour of pixels both cover fully.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from texmorph.errors import TexmorphError
from texmorph.types import Camera

from texmorph import raster


def _renders_or_skip():
    try:
        raster.render_mesh(
            trimesh.creation.icosphere(radius=0.5), Camera.look_at([3.0, 0, 0], width=8, height=8, fov_x_deg=40)
        )
    except TexmorphError as e:
        pytest.skip(f"no headless OpenGL here: {e}")


def test_a_small_sphere_lands_where_the_camera_projects_its_centre():
    _renders_or_skip()
    cam = Camera.look_at([3.0, 0.4, 0.7], width=64, height=48, fov_x_deg=40)
    for p in ([0.3, -0.2, 0.25], [-0.4, 0.3, -0.1]):
        img = raster.render_mesh(trimesh.creation.icosphere(radius=0.04).apply_translation(p), cam)
        ys, xs = np.nonzero(img[..., 3] > 0)
        w = img[ys, xs, 3]
        centroid = np.array([(xs * w).sum() / w.sum() + 0.5, (ys * w).sum() / w.sum() + 0.5])
        np.testing.assert_allclose(centroid, cam.project(np.array([p]))[0], atol=0.1)


def test_vertex_colours_are_shown_flat_and_coverage_is_box_filtered():
    _renders_or_skip()
    cam = Camera.look_at([3.0, 0.0, 0.0], width=32, height=32, fov_x_deg=40)
    sphere = trimesh.creation.icosphere(radius=0.6, subdivisions=4)
    for c in (0.1, 0.4, 0.8):
        img = raster.render_mesh(sphere, cam, vertex_colors=np.full((len(sphere.vertices), 3), c))
        assert img.dtype == np.float32 and img.shape == (32, 32, 4)
        np.testing.assert_allclose(img[16, 16], [c, c, c, 1.0], atol=1.0 / 255)
    alpha = img[..., 3]
    assert ((alpha > 0) & (alpha < 1)).sum() > 20  # antialiased rim: fractional coverage
    # area: a sphere of radius 0.6 at distance 3 covers pi r'^2 pixels, r' = f 0.6 / sqrt(3^2 - 0.6^2)
    f = cam.fx
    r = f * 0.6 / np.sqrt(9 - 0.36)
    assert alpha.sum() == pytest.approx(np.pi * r * r, rel=0.02)


def test_bad_meshes_are_refused_with_the_reason(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], dtype=float)
    with pytest.raises(TexmorphError, match="NaN or infinite vertices"):
        raster.as_trimesh(trimesh.Trimesh(v, [[0, 1, 2]], process=False))
    with pytest.raises(TexmorphError, match=r"vertex_colors must have shape \[V, 3\] or \[V, 4\] with V = 3"):
        raster.as_trimesh(trimesh.Trimesh(np.eye(3), [[0, 1, 2]], process=False), np.zeros((2, 3)))
    (tmp_path / "points.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
        "property float y\nproperty float z\nend_header\n0 0 0\n"
    )
    with pytest.raises(TexmorphError, match="not a triangle mesh"):
        raster.as_trimesh(tmp_path / "points.ply")


@pytest.mark.slow
def test_pyrender_and_mitsuba_agree_on_the_split_objects(test_split):
    """Silhouettes of all four objects of `test`; colours on the convex ones (the fruit), where
    Mitsuba's ambient light shows the albedo exactly. (On the bowl's inside, occlusion darkens
    Mitsuba's render by about 10/255, as it should; on the plate's thin rings the two texture
    filters differ at the lines: median 2/255, 95th percentile 18/255.)"""
    import cv2

    _renders_or_skip()
    from texmorph_datasets.render.mitsuba_renderer import ObjectRenderer
    from texmorph_datasets.render.settings import AMBIENT, RenderSettings

    checked = coloured = 0
    for pair in test_split.pairs:
        for cap in (pair.source_truth, pair.target_truth):
            mitsuba = ObjectRenderer(
                trimesh.load(cap.mesh_path, process=False), RenderSettings(spp=64, lighting=AMBIENT)
            )
            for cid in list(pair.cameras)[:2]:
                c = pair.cameras[cid]
                cam = Camera(128, 128, c.fx * 128 / c.width, c.fy * 128 / c.height, 64.0, 64.0, c.c2w, cid)
                ref = mitsuba.render(cam).rgba
                got = raster.render_mesh(cap.mesh_path, cam)
                a, b = ref[..., 3] > 0.5, got[..., 3] > 0.5
                iou = (a & b).sum() / (a | b).sum()
                assert iou >= 0.99, (pair.id, cap.root.name, cid, iou)
                checked += 1
                if pair.id != "apple-orange":
                    continue
                inner = cv2.erode(((ref[..., 3] > 0.999) & (got[..., 3] > 0.999)).astype(np.uint8), np.ones((5, 5)))
                diff = np.abs(ref[..., :3] - got[..., :3])[inner > 0]
                assert len(diff) > 2000
                assert np.median(diff) < 2 / 255 and np.percentile(diff, 95) < 8 / 255, (
                    cap.root.name,
                    cid,
                    np.median(diff) * 255,
                    np.percentile(diff, 95) * 255,
                )
                coloured += 1
    assert checked == 4 * len(test_split.pairs) and coloured == 4


def test_contact_sheets_add_a_row_for_submitted_meshes(tiny_split, tmp_path):
    """A method that submits geometry/<k>.ply gets its meshes drawn, one column per t, in a
    last row of its contact sheet; without meshes (or with a point cloud) the sheet is as before."""
    _renders_or_skip()
    from texmorph.imageio import write_rgba
    from texmorph.sheets import morph_sheet

    pair = tiny_split.pairs[0]
    W, H = tiny_split.resolution
    pred = tmp_path / "pred"
    for cid in pair.cameras:
        for k in range(tiny_split.K):
            write_rgba(pred / pair.id / cid / f"{k:03d}.png", np.zeros((H, W, 4), np.float32))
    rows = min(3, len(pair.cameras))
    plain = morph_sheet(pred, tiny_split, pair.id)
    assert plain.shape[0] == 12 + rows * (H + 2)
    (pred / pair.id / "geometry").mkdir()
    for k in range(tiny_split.K):  # a red sphere growing with t
        s = trimesh.creation.icosphere(radius=0.2 + 0.1 * k)
        s.visual.vertex_colors = np.tile([255, 0, 0, 255], (len(s.vertices), 1)).astype(np.uint8)
        s.export(pred / pair.id / "geometry" / f"{k:03d}.ply")
    sheet = morph_sheet(pred, tiny_split, pair.id)
    assert sheet.shape[0] == 12 + (rows + 1) * (H + 2)
    last = sheet[12 + rows * (H + 2) : 12 + rows * (H + 2) + H]
    red = (last[..., 0] > 200) & (last[..., 1] < 60)
    cols = [red[:, (k + 1) * (W + 2) : (k + 1) * (W + 2) + W].sum() for k in range(tiny_split.K)]
    assert cols[0] > 0 and all(b >= a for a, b in zip(cols, cols[1:])) and cols[-1] > cols[0], cols
    trimesh.PointCloud(np.zeros((3, 3))).export(pred / pair.id / "geometry" / "000.ply")  # not a mesh: skipped
    assert morph_sheet(pred, tiny_split, pair.id).shape == sheet.shape
