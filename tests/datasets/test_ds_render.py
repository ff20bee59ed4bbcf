"""The Mitsuba traps: alpha, colour space, UV orientation, camera convention, variant probe."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from texmorph.types import Camera
from texmorph_datasets.render import AMBIENT, RenderSettings, linear_to_srgb, srgb_to_linear

AMBIENT_SETTINGS = RenderSettings(spp=64, seed=1, max_depth=3, lighting=AMBIENT)


def _top_camera(size: int = 64) -> Camera:
    # above the quad looking down, image up = world +Y, image right = world +X
    return Camera.look_at([0, 0, 3], (0, 0, 0), (0, 1, 0), width=size, height=size, fov_x_deg=45)


@pytest.fixture(scope="module")
def quad_render(quadrant_texture, quad_mesh):
    from texmorph_datasets.render import ObjectRenderer

    r = ObjectRenderer(quad_mesh(quadrant_texture, size=0.8), AMBIENT_SETTINGS)
    return r.render(_top_camera(), index=0)


def test_srgb_roundtrip():
    x = np.linspace(0, 1, 101)
    assert np.allclose(srgb_to_linear(linear_to_srgb(x)), x, atol=1e-9)
    assert linear_to_srgb(np.array(0.0031308)) == pytest.approx(0.0031308 * 12.92)


def test_uv_orientation_and_srgb_known_pixels(quad_render, quadrant_texture):
    """Under a constant environment of radiance 1 a diffuse, unoccluded surface reflects
    exactly its albedo, so each rendered quadrant must show the texture's sRGB value
    there: this checks the sRGB decode/encode and the v flip at once (a missing v flip
    swaps top and bottom; a missing sRGB encode gives much darker pixels)."""
    rgba = quad_render.rgba
    tex = quadrant_texture.astype(float) / 255
    # the quad spans +-0.8 at distance 3: the image centres of its quadrants
    cam = _top_camera()
    for (x, y), (ti, tj) in {
        (-0.4, 0.4): (16, 16),
        (0.4, 0.4): (16, 48),
        (-0.4, -0.4): (48, 16),
        (0.4, -0.4): (48, 48),
    }.items():
        px, py = cam.project(np.array([[x, y, 0.0]]))[0]
        i, j = int(py), int(px)
        patch = rgba[i - 3 : i + 4, j - 3 : j + 4, :3].reshape(-1, 3).mean(0)
        assert np.allclose(patch, tex[ti, tj], atol=3 / 255), ((x, y), patch * 255, tex[ti, tj] * 255)


def test_alpha_is_coverage_and_straight(quad_render):
    a = quad_render.rgba[..., 3]
    assert a[0, 0] == 0.0 and a[32, 2] == 0.0  # background outside the quad
    assert np.all(a[16:48, 16:48] == 1.0)  # quad interior fully covered
    edge = (a > 0) & (a < 1)
    assert edge.sum() > 0
    # straight alpha: a partly covered pixel keeps the full surface colour (grey quadrant edge)
    grey = np.array([128, 128, 128]) / 255
    rows, cols = np.nonzero(edge)
    sel = (rows > 40) & (cols > 40)  # edge pixels of the bottom-right (grey) quadrant
    assert sel.any()
    vals = quad_render.rgba[rows[sel], cols[sel], :3]
    w = a[rows[sel], cols[sel]][:, None]  # few samples hit a barely covered pixel: weight by coverage
    straight = (vals * w).sum(0) / w.sum()
    assert np.abs(straight - grey).max() < 8 / 255, straight * 255
    premultiplied = (vals * w).mean(0)  # what a premultiplied (halo) image would hold there
    assert np.abs(premultiplied - grey).min() > 30 / 255
    assert np.all(quad_render.rgba[a == 0][:, :3] == 0)


def test_depth_and_normals(quad_render):
    cam = _top_camera()
    d, n, a = quad_render.depth, quad_render.normals, quad_render.rgba[..., 3]
    inside = a == 1
    assert np.allclose(d[inside], 3.0, atol=4e-3)  # z-depth of the plane z = 0 seen from z = 3
    assert np.all(d[a == 0] == 0)
    assert np.allclose(n[inside], [0, 0, 1], atol=1e-3)
    assert cam.width == d.shape[1]


def test_camera_convention_projects_points(quadrant_texture):
    """A small square at a known 3D point shows up where Camera.project puts it, from an
    oblique camera (checks to_world = c2w @ diag(-1, 1, -1, 1) and the fov axis)."""
    import trimesh
    from PIL import Image

    from texmorph_datasets.render import ObjectRenderer

    p = np.array([0.5, -0.3, 0.2])
    cam = Camera.look_at([2.0, 1.5, 1.2], (0, 0, 0), (0, 0, 1), width=96, height=64, fov_x_deg=50)
    n = cam.position - p
    n /= np.linalg.norm(n)
    box = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    box.apply_translation(p)
    uv = np.zeros((len(box.vertices), 2)) + 0.5
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(quadrant_texture))
    res = ObjectRenderer(box, RenderSettings(spp=16, lighting=AMBIENT)).render(cam)
    a = res.rgba[..., 3]
    ii, jj = np.nonzero(a > 0.5)
    centroid = np.array([jj.mean() + 0.5, ii.mean() + 0.5])  # pixel centres at +0.5
    expected = cam.project(p[None])[0]
    assert np.linalg.norm(centroid - expected) < 0.75, (centroid, expected)
    depth = res.depth[int(expected[1]), int(expected[0])]
    z_expected = (cam.opencv_w2c() @ np.append(p, 1))[2]  # OpenCV camera z = distance along the view axis
    assert abs(depth - z_expected) < 0.05


def test_same_seed_same_pixels(quadrant_texture, quad_mesh):
    from texmorph_datasets.render import ObjectRenderer

    mesh = quad_mesh(quadrant_texture)
    cam = Camera.look_at([1, -2, 2], width=32, height=32, fov_x_deg=45)
    s = RenderSettings(spp=8, seed=3)
    a = ObjectRenderer(mesh, s).render(cam, index=5).rgba
    b = ObjectRenderer(mesh, s).render(cam, index=5).rgba
    c = ObjectRenderer(mesh, s).render(cam, index=6).rgba
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rejects_untextured_mesh():
    import trimesh

    from texmorph.errors import TexmorphError
    from texmorph_datasets.render import ObjectRenderer

    with pytest.raises(TexmorphError, match="UV texture"):
        ObjectRenderer(trimesh.creation.box(), RenderSettings(spp=1))


def test_rejects_off_centre_principal_point(quadrant_texture, quad_mesh):
    from texmorph.errors import TexmorphError
    from texmorph_datasets.render import ObjectRenderer

    cam = Camera(32, 32, 30.0, 30.0, 10.0, 16.0, np.eye(4))
    with pytest.raises(TexmorphError, match="principal point"):
        ObjectRenderer(quad_mesh(quadrant_texture), RenderSettings(spp=1)).render(cam)


@pytest.mark.slow
def test_variant_probe_in_subprocess(tmp_path):
    """The probe returns a variant that renders, and the probing process survives."""
    code = (
        "import os\n"
        "from texmorph_datasets.render.variant import choose_variant, activate, llvm_candidates\n"
        "c = choose_variant(refresh=True)\n"
        "v = activate()\n"
        "import mitsuba as mi\n"
        "s = mi.load_dict({'type': 'scene', 'a': {'type': 'sphere'}, 'e': {'type': 'constant'},\n"
        "   'integrator': {'type': 'path', 'hide_emitters': True},\n"
        "   'sensor': {'type': 'perspective', 'film': {'type': 'hdrfilm', 'width': 4, 'height': 4}}})\n"
        "mi.render(s, spp=1)\n"
        "print('VARIANT', v, c.variant, os.environ.get('DRJIT_LIBLLVM_PATH'))\n"
    )
    env = {**__import__("os").environ, "TEXMORPH_HOME": str(tmp_path)}
    env.pop("TEXMORPH_MITSUBA_VARIANT", None)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("VARIANT")][0].split()
    assert line[1] == line[2] and line[1] in ("llvm_ad_rgb", "scalar_rgb")
    assert (tmp_path / "cache" / "mitsuba-variant.json").is_file()


def test_probe_of_a_bad_library_does_not_kill_us(tmp_path):
    from texmorph_datasets.render.variant import probe_llvm

    bad = tmp_path / "libLLVM-99.so"
    bad.write_bytes(b"not a library")
    ok, detail = probe_llvm(str(bad))
    assert ok is False and detail  # the child failed, we are still here


def test_forced_scalar_variant(tmp_path):
    code = "from texmorph_datasets.render.variant import choose_variant\nprint('CHOICE', choose_variant().variant)\n"
    env = {**__import__("os").environ, "TEXMORPH_MITSUBA_VARIANT": "scalar_rgb", "TEXMORPH_HOME": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert "CHOICE scalar_rgb" in r.stdout, r.stderr[-2000:]
