"""Scanned / textured meshes from ../shared/assets: loading, up axis, normalisation, attribution."""

from __future__ import annotations

import numpy as np
import pytest

from texmorph.errors import TexmorphError
from texmorph_datasets.recipes import shared_assets_dir
from texmorph_datasets.scan import find_mesh, load_textured_mesh, up_rotation

ASSETS = shared_assets_dir()
needs_assets = pytest.mark.skipif(
    ASSETS is None, reason="../shared/assets (or $TEXMORPH_SHARED_ASSETS) is absent: no real scans to test on"
)


def test_up_rotation():
    for up, axis in (("z", [0, 0, 1]), ("y", [0, 1, 0]), ("-y", [0, -1, 0]), ("x", [1, 0, 0])):
        R = up_rotation(up)
        assert np.allclose(R @ axis, [0, 0, 1]) and np.isclose(np.linalg.det(R), 1)
    with pytest.raises(TexmorphError, match="up axis"):
        up_rotation("w")


@needs_assets
@pytest.mark.parametrize("name,up", [("gso_horse", "z"), ("gso_plate", "z"), ("spot", "y")])
def test_load_and_normalise(name, up):
    obj = load_textured_mesh(ASSETS / name, up=up)
    v = np.asarray(obj.mesh.vertices)
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(0.95)
    assert np.allclose(0.5 * (v.min(0) + v.max(0)), 0, atol=1e-9)
    assert obj.mesh.visual.uv.shape == (len(v), 2)
    assert np.asarray(obj.mesh.visual.material.image).std() > 5
    assert any("Licence" in ln or "licence" in ln.lower() for ln in obj.attribution)
    if name == "gso_plate":  # a plate lies flat: thinnest along +Z once z-up is respected
        assert np.ptp(v[:, 2]) < 0.3 * np.ptp(v[:, 0])
    if name == "spot":  # y-up file: after the fix the cow stands along +Z (height > width)
        assert np.ptp(v[:, 2]) > np.ptp(v[:, 0])


def test_gso_layouts_and_errors(tmp_path):
    import trimesh
    from PIL import Image

    # nested GSO layout: meshes/model.obj + materials/textures/texture.png, no .mtl
    box = trimesh.creation.box()
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    (tmp_path / "gso" / "meshes").mkdir(parents=True)
    (tmp_path / "gso" / "materials" / "textures").mkdir(parents=True)
    lines = [f"v {x} {y} {z}" for x, y, z in box.vertices] + [f"vt {a} {b}" for a, b in uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in box.faces + 1]
    (tmp_path / "gso" / "meshes" / "model.obj").write_text("\n".join(lines) + "\n")
    Image.fromarray((np.random.default_rng(1).random((16, 16, 3)) * 255).astype(np.uint8)).save(
        tmp_path / "gso" / "materials" / "textures" / "texture.png"
    )
    assert find_mesh(tmp_path / "gso").name == "model.obj"
    obj = load_textured_mesh(tmp_path / "gso")
    assert obj.texture is not None and obj.texture.name == "texture.png"
    # untextured mesh: a clear error naming the file
    (tmp_path / "plain").mkdir()
    box.export(tmp_path / "plain" / "box.ply")
    with pytest.raises(TexmorphError, match="untextured"):
        load_textured_mesh(tmp_path / "plain" / "box.ply")
    with pytest.raises(TexmorphError, match="no such file"):
        load_textured_mesh(tmp_path / "missing")


def test_a_mesh_with_non_finite_vertices_is_refused_with_the_file_named(tmp_path):
    import trimesh
    from PIL import Image

    box = trimesh.creation.box()
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    verts = box.vertices.astype(object)
    verts[3] = ["nan", 0.5, 0.5]
    verts[5] = [0.5, "inf", 0.5]
    (tmp_path / "m").mkdir()
    lines = [f"v {x} {y} {z}" for x, y, z in verts] + [f"vt {a} {b}" for a, b in uv]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in box.faces + 1]
    (tmp_path / "m" / "model.obj").write_text("\n".join(lines) + "\n")
    Image.fromarray(np.full((8, 8, 3), 128, np.uint8)).save(tmp_path / "m" / "texture.png")
    with pytest.raises(
        TexmorphError, match=r"model.obj: 2 of 8 vertices are NaN or infinite \(vertex indices \[3, 5\]"
    ):
        load_textured_mesh(tmp_path / "m")


def test_full_scan_group_objects_face_plus_x_and_its_pairs_are_listed():
    """The scan group of `full` v3 (needs ../shared/assets): 14 pairs over 13 scans, each animal
    turned to face +X like the procedural ones. Checked on the geometry: an animal is longest
    along X, and its upper part (head, neck, frill, fin) lies in front (x > 0); a turn of 90
    or 180 degrees fails one of the two (the yaws were chosen on renders from -Y, +Z and +X)."""
    from texmorph_datasets.recipes import (
        FULL,
        FULL_RECIPE,
        HARD_SCAN_PAIRS,
        SCAN_ASSETS,
        _scan_objects,
        shared_assets_dir,
    )

    root = shared_assets_dir()
    if root is None or not all((root / n).is_dir() for n in SCAN_ASSETS):
        pytest.skip("../shared/assets (or one of its 13 scans) is not here: full is built without scan pairs")
    scan_pairs = [p for p in FULL_RECIPE.pairs if p.group == "scan"]
    from texmorph_datasets.recipes import PHONE_ASSETS

    phone = all((root / n / "images").is_dir() for n in PHONE_ASSETS)  # v4: and the real photo pair
    assert (FULL.version, FULL.pairs) == (("5", 56) if phone else ("5-nophone", 55)) and len(scan_pairs) == 14
    assert ("phone" in FULL.groups) == phone and ({"axe", "skull"} <= set(FULL.categories)) == phone
    ids = {p.id for p in scan_pairs}
    assert (
        set(HARD_SCAN_PAIRS) <= ids
        and {"gso-unicorn-gso-horse", "gso-spinosaurus-gso-therizinosaurus", "gso-trex-gso-styracosaurus"} <= ids
    )
    objects = _scan_objects(root)
    assert {o.id for p in scan_pairs for o in (p.source, p.target) if o.kind == "scan"} == set(objects)
    for oid, r in objects.items():
        if r.category not in ("horse", "cow", "dinosaur", "dragon", "orca"):
            continue
        v = load_textured_mesh(r.path, r.up, r.yaw_deg).mesh.vertices
        ext = np.ptp(v, axis=0)
        upper = v[v[:, 2] > np.percentile(v[:, 2], 80)]
        assert ext[0] > 1.5 * ext[1], (oid, ext)
        assert upper[:, 0].mean() > 0.1, (oid, upper[:, 0].mean())
