"""Procedural shapes: normalised, really textured, labelled per face, deterministic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from texmorph_datasets.shapes import GENERATORS, make

CATEGORIES = sorted(GENERATORS)


@pytest.fixture(scope="module", params=CATEGORIES)
def shape(request):
    return make(request.param, seed=0)


def test_normalised(shape):
    v = np.asarray(shape.mesh.vertices)
    assert np.linalg.norm(v, axis=1).max() <= 1.0
    assert np.allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-9)


def test_textured_with_uv_bitmap(shape):
    import trimesh

    vis = shape.mesh.visual
    assert isinstance(vis, trimesh.visual.TextureVisuals)
    assert vis.uv.shape == (len(shape.mesh.vertices), 2)
    assert vis.uv.min() >= 0.0 and vis.uv.max() <= 1.0
    img = np.asarray(vis.material.image)
    assert img.shape[0] >= 256 and img.shape[1] >= 256
    assert img.reshape(-1, img.shape[-1]).std(0).max() > 5  # not a flat colour


def test_part_labels(shape):
    fl = shape.face_labels
    assert fl.shape == (len(shape.mesh.faces),)
    assert fl.min() >= 0 and fl.max() < len(shape.labels)
    assert set(np.unique(fl)) == set(range(len(shape.labels)))  # every part is present
    doc = shape.parts_json()
    assert len(doc["face_labels"]) == len(shape.mesh.faces) and doc["labels"] == list(shape.labels)
    json.dumps(doc)


def test_outward_orientation(shape):
    m = shape.mesh.copy()
    m.merge_vertices(merge_tex=True, merge_norm=True)
    assert m.volume > 0  # faces wind outward (parts are closed surfaces)


def test_deterministic(shape):
    """The same category and seed give identical arrays (a fresh generation against the fixture's);
    test_ds_generators.py checks that another seed differs."""
    a, b = shape, make(shape.category, shape.seed)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert np.array_equal(a.mesh.faces, b.mesh.faces)
    assert np.array_equal(a.mesh.visual.uv, b.mesh.visual.uv)
    assert np.array_equal(np.asarray(a.mesh.visual.material.image), np.asarray(b.mesh.visual.material.image))
    assert np.array_equal(a.face_labels, b.face_labels)


def test_animals_face_plus_x():
    for cat in ("dog", "cow", "goose"):
        s = make(cat)
        v = np.asarray(s.mesh.vertices)
        head = s.labels.index("head")
        tail = s.labels.index("tail")
        head_x = v[s.mesh.faces[s.face_labels == head]].reshape(-1, 3)[:, 0].mean()
        tail_x = v[s.mesh.faces[s.face_labels == tail]].reshape(-1, 3)[:, 0].mean()
        legs = v[s.mesh.faces[s.face_labels == s.labels.index("leg")]].reshape(-1, 3)
        assert head_x > 0.3 > -0.3 > tail_x
        assert legs[:, 2].min() == pytest.approx(v[:, 2].min())  # feet at the bottom: +Z up


def test_unknown_category():
    from texmorph.errors import UnknownIdError

    with pytest.raises(UnknownIdError, match="Did you mean: plate"):
        make("plates")


def test_obj_roundtrip(tmp_path):
    import trimesh

    from texmorph_datasets.capture_io import write_obj

    s = make("apple")
    write_obj(tmp_path, s.mesh)
    back = trimesh.load(tmp_path / "mesh.obj", process=False)
    assert len(back.faces) == len(s.mesh.faces)
    # compare per face corner (the loader drops unreferenced pole duplicates)
    assert np.allclose(back.vertices[back.faces], s.mesh.vertices[s.mesh.faces], atol=1e-5)
    assert np.allclose(back.visual.uv[back.faces], s.mesh.visual.uv[s.mesh.faces], atol=1e-5)
    assert np.array_equal(
        np.asarray(back.visual.material.image.convert("RGB")), np.asarray(s.mesh.visual.material.image)
    )
