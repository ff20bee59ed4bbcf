"""The 3D metrics (chamfer_endpoints, part_transfer) on tiny meshes with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from texmorph.metric import PairData
from texmorph.scoring import pair_data
from texmorph_metrics.geometry3d import chamfer, chamfer_endpoints, part_transfer


def _box(path, centre=(0.0, 0.0, 0.0), extents=(1.0, 1.0, 1.0), subdivide=3):
    m = trimesh.creation.box(extents=extents)
    for _ in range(subdivide):
        m = m.subdivide()
    m.apply_translation(centre)
    m.export(path)
    return m


def test_chamfer_of_point_sets_by_hand():
    a = np.array([[0.0, 0, 0], [1, 0, 0]])
    b = np.array([[0.0, 0, 0]])
    assert chamfer(a, b) == pytest.approx(0.25)  # (mean(0, 1) + mean(0)) / 2
    assert chamfer(b, a) == pytest.approx(0.25)


def test_chamfer_endpoints_of_a_shifted_box(tmp_path):
    gt_a = _box(tmp_path / "a.ply")
    gt_b = _box(tmp_path / "b.ply", extents=(0.8, 0.8, 0.8))
    (tmp_path / "geometry").mkdir()
    _box(tmp_path / "geometry" / "000.ply")  # exactly A
    shifted = _box(tmp_path / "geometry" / "002.ply", centre=(0.05, 0, 0), extents=(0.8, 0.8, 0.8))
    pd = PairData("p", [], times=(0.0, 0.5, 1.0), geometry={0: tmp_path / "geometry" / "000.ply",
                                                               2: tmp_path / "geometry" / "002.ply"},
                  source_mesh=tmp_path / "a.ply", target_mesh=tmp_path / "b.ply")
    out = chamfer_endpoints(pd)
    r_a = float(np.linalg.norm(gt_a.vertices, axis=1).max())
    r_b = float(np.linalg.norm(gt_b.vertices, axis=1).max())
    assert out["chamfer_t0"] * r_a < 0.01  # the same surface, sampled twice: about the sample spacing
    # a shift of 0.05 along x: the +-x faces are 0.05 away, points on the other faces mostly near 0
    assert 0.003 < out["chamfer_t1"] * r_b < 0.05
    assert out["chamfer_endpoints"] == pytest.approx((out["chamfer_t0"] + out["chamfer_t1"]) / 2)
    pts = trimesh.PointCloud(np.asarray(shifted.vertices))
    pts.export(tmp_path / "geometry" / "002.ply")  # a point cloud is used as it is
    assert chamfer_endpoints(pd)["chamfer_t1"] > 0


def _labelled(tmp_path, name, centre):
    """Two boxes side by side as one mesh: faces of the left box 'head', of the right 'tail'."""
    left = trimesh.creation.box(extents=(1, 1, 1))
    left.apply_translation([centre - 0.75, 0, 0])
    right = trimesh.creation.box(extents=(1, 1, 1))
    right.apply_translation([centre + 0.75, 0, 0])
    m = trimesh.util.concatenate([left, right])
    m.export(tmp_path / f"{name}.ply")
    (tmp_path / f"{name}.json").write_text(json.dumps({"labels": ["head", "tail"],
                                                       "face_labels": [0] * 12 + [1] * 12}))
    return m


def _corr(tmp_path, src, tgt):
    np.savez(tmp_path / "correspondence.npz", source_points=src, target_points=tgt)


def test_part_transfer_counts_matching_part_names(tmp_path):
    _labelled(tmp_path, "a", 0.0)
    _labelled(tmp_path, "b", 0.0)
    src = np.array([[-0.75, 0, 0.5], [0.75, 0, 0.5], [-0.75, 0.5, 0], [0.75, 0.5, 0]])
    pd = PairData("p", [], correspondence=tmp_path / "correspondence.npz", source_mesh=tmp_path / "a.ply",
                  target_mesh=tmp_path / "b.ply", source_parts=tmp_path / "a.json", target_parts=tmp_path / "b.json")
    _corr(tmp_path, src, src)  # the identity: every part to itself
    assert part_transfer(pd) == {"part_transfer": 1.0, "part_transfer_floor": 1.0, "part_transfer_margin": 0.0}
    swapped = src * [-1, 1, 1]  # head -> tail and tail -> head
    _corr(tmp_path, src, swapped)
    out = part_transfer(pd)
    assert out["part_transfer"] == 0.0 and out["part_transfer_floor"] == 1.0 and out["part_transfer_margin"] == -1.0
    _corr(tmp_path, src, np.concatenate([src[:3], swapped[3:]]))  # three of four right
    assert part_transfer(pd)["part_transfer"] == pytest.approx(0.75)


def test_part_transfer_floor_drops_when_the_target_is_turned(tmp_path):
    _labelled(tmp_path, "a", 0.0)
    b = _labelled(tmp_path, "b", 0.0)
    b.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [0, 0, 1]))  # turned by 180 degrees
    b.export(tmp_path / "b.ply")
    src = np.array([[-0.75, 0, 0.5], [0.75, 0, 0.5]])
    _corr(tmp_path, src, src * [-1, -1, 1])  # a correspondence that knows about the turn
    pd = PairData("p", [], correspondence=tmp_path / "correspondence.npz", source_mesh=tmp_path / "a.ply",
                  target_mesh=tmp_path / "b.ply", source_parts=tmp_path / "a.json", target_parts=tmp_path / "b.json")
    out = part_transfer(pd)
    assert out["part_transfer"] == 1.0 and out["part_transfer_floor"] == 0.0


def test_part_transfer_refuses_a_malformed_file(tmp_path):
    _labelled(tmp_path, "a", 0.0)
    np.savez(tmp_path / "correspondence.npz", source_points=np.zeros((3, 3)))
    pd = PairData("p", [], correspondence=tmp_path / "correspondence.npz", source_mesh=tmp_path / "a.ply",
                  target_mesh=tmp_path / "a.ply", source_parts=tmp_path / "a.json", target_parts=tmp_path / "a.json")
    with pytest.raises(Exception, match=r"missing arrays \['target_points'\]"):
        part_transfer(pd)


def test_pair_data_finds_the_submitted_outputs(tiny_split, tmp_path):
    pair = tiny_split.pairs[0]
    pred = tmp_path / "pred"
    (pred / pair.id / "geometry").mkdir(parents=True)
    (pred / pair.id / "geometry" / "000.ply").write_bytes(b"ply")
    pd = pair_data(pred, tiny_split, pair, [])
    assert list(pd.geometry) == [0] and pd.correspondence is None
    assert pd.provides(("geometry",)) and not pd.provides(("correspondence",))
    assert not pd.provides(("cost",))
