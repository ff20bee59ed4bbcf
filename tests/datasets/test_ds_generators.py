"""Every category generates, is normalised, labelled from the vocabulary, and varies with the seed."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from texmorph_datasets.shapes import GENERATORS, GROUPS, PART_VOCABULARY, group_of, make


@functools.lru_cache(maxsize=None)
def _shape(category: str, seed: int):
    return make(category, seed)


def test_twelve_categories_in_four_groups():
    assert len(GENERATORS) >= 12 and len(GROUPS) >= 4
    assert sorted(c for cats in GROUPS.values() for c in cats) == sorted(GENERATORS)
    for needed in (
        "dog",
        "lion",
        "cow",
        "giraffe",
        "horse",
        "goose",
        "apple",
        "pear",
        "orange",
        "banana",
        "plate",
        "bowl",
        "cup",
        "vase",
        "chair",
        "table",
        "stool",
    ):
        assert needed in GENERATORS
    assert group_of("goose") == "animals" and group_of("stool") == "furniture"


@pytest.mark.parametrize("category", sorted(GENERATORS))
def test_category_normalised_labelled_and_seeded(category):
    a, b = _shape(category, 0), _shape(category, 1)
    for s in (a, b):
        v = np.asarray(s.mesh.vertices)
        assert np.linalg.norm(v, axis=1).max() == pytest.approx(0.95, abs=1e-9)  # inside the unit sphere
        assert np.allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-9)  # centred
        assert set(s.labels) <= set(PART_VOCABULARY), set(s.labels) - set(PART_VOCABULARY)
        assert s.face_labels.shape == (len(s.mesh.faces),)  # every face labelled
        assert set(np.unique(s.face_labels)) == set(range(len(s.labels)))
        tex = np.asarray(s.mesh.visual.material.image)
        assert tex.shape[0] * tex.shape[1] >= 4 * len(s.mesh.faces) or tex.shape[0] >= 512  # finer than the mesh
    # seeds differ in shape, not only in scale: compare the normalised extents, which do not
    # depend on the vertex count, and the surfaces themselves (chamfer of normalised samples)
    va, vb = np.asarray(a.mesh.vertices), np.asarray(b.mesh.vertices)
    ext_a, ext_b = np.ptp(va, 0), np.ptp(vb, 0)
    shape_differs = not np.allclose(ext_a / ext_a.max(), ext_b / ext_b.max(), atol=5e-3)
    if not shape_differs:
        from scipy.spatial import cKDTree

        pa = a.mesh.sample(4000, seed=0) / ext_a.max() if hasattr(a.mesh, "sample") else va / ext_a.max()
        pb = b.mesh.sample(4000, seed=0) / ext_b.max() if hasattr(b.mesh, "sample") else vb / ext_b.max()
        shape_differs = cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean() > 2e-3
    assert shape_differs, f"{category}: seeds 0 and 1 give the same shape up to scale"
    # and in texture: a different pattern, compared at a common size (never skipped)
    import cv2

    ta, tb = (np.asarray(x.mesh.visual.material.image.convert("RGB"), dtype=np.float32) for x in (a, b))
    tb = cv2.resize(tb, (ta.shape[1], ta.shape[0]), interpolation=cv2.INTER_AREA) if tb.shape != ta.shape else tb
    assert (np.abs(ta - tb).max(-1) > 8).mean() > 0.05, f"{category}: seeds 0 and 1 give the same texture"


@pytest.mark.parametrize("category", GROUPS["animals"])
def test_animals_face_plus_x_and_stand_on_legs(category):
    s = _shape(category, 0)
    v = np.asarray(s.mesh.vertices)
    centre = {
        lab: v[s.mesh.faces[s.face_labels == s.labels.index(lab)]].reshape(-1, 3).mean(0)
        for lab in ("head", "tail", "leg")
    }
    assert centre["head"][0] > 0.2 and centre["tail"][0] < -0.2  # head toward +X, tail toward -X
    legs = v[s.mesh.faces[s.face_labels == s.labels.index("leg")]].reshape(-1, 3)
    assert legs[:, 2].min() == pytest.approx(v[:, 2].min(), abs=0.02)  # feet at the bottom: +Z up
    assert centre["head"][2] > centre["leg"][2]


def test_parts_json_vocabulary_documented():
    text = (__import__("pathlib").Path(__file__).resolve().parents[2] / "docs" / "datasets.md").read_text()
    for lab in PART_VOCABULARY:
        assert f"`{lab}`" in text, f"part label {lab!r} is not documented in docs/datasets.md"
