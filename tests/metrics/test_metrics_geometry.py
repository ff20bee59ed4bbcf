"""The 3D metrics (chamfer_endpoints, part_transfer) on tiny meshes with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from texmorph.errors import TexmorphError
from texmorph.metric import PairData
from texmorph.scoring import pair_data
from texmorph.surface import chamfer
from texmorph_metrics.geometry3d import chamfer_endpoints, part_transfer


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
    pd = PairData(
        "p",
        [],
        times=(0.0, 0.5, 1.0),
        geometry={0: tmp_path / "geometry" / "000.ply", 2: tmp_path / "geometry" / "002.ply"},
        source_mesh=tmp_path / "a.ply",
        target_mesh=tmp_path / "b.ply",
    )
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
    (tmp_path / f"{name}.json").write_text(json.dumps({"labels": ["head", "tail"], "face_labels": [0] * 12 + [1] * 12}))
    return m


def _corr(tmp_path, src, tgt):
    np.savez(tmp_path / "correspondence.npz", source_points=src, target_points=tgt)


def test_part_transfer_counts_matching_part_names(tmp_path):
    _labelled(tmp_path, "a", 0.0)
    _labelled(tmp_path, "b", 0.0)
    src = np.array([[-0.75, 0, 0.5], [0.75, 0, 0.5], [-0.75, 0.5, 0], [0.75, 0.5, 0]])
    pd = PairData(
        "p",
        [],
        correspondence=tmp_path / "correspondence.npz",
        source_mesh=tmp_path / "a.ply",
        target_mesh=tmp_path / "b.ply",
        source_parts=tmp_path / "a.json",
        target_parts=tmp_path / "b.json",
    )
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
    pd = PairData(
        "p",
        [],
        correspondence=tmp_path / "correspondence.npz",
        source_mesh=tmp_path / "a.ply",
        target_mesh=tmp_path / "b.ply",
        source_parts=tmp_path / "a.json",
        target_parts=tmp_path / "b.json",
    )
    out = part_transfer(pd)
    assert out["part_transfer"] == 1.0 and out["part_transfer_floor"] == 0.0


def test_part_transfer_refuses_a_malformed_file(tmp_path):
    _labelled(tmp_path, "a", 0.0)
    np.savez(tmp_path / "correspondence.npz", source_points=np.zeros((3, 3)))
    pd = PairData(
        "p",
        [],
        correspondence=tmp_path / "correspondence.npz",
        source_mesh=tmp_path / "a.ply",
        target_mesh=tmp_path / "a.ply",
        source_parts=tmp_path / "a.json",
        target_parts=tmp_path / "a.json",
    )
    with pytest.raises(TexmorphError, match=r"missing arrays \['target_points'\]"):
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


# --- known values against the documented definition (docs/metrics.md, "3D metrics"), with its
# literal parameters: 20 000 area-uniform samples (seed 0) per mesh, 50 000 for the part labels


def _mesh_file(path, vertices, faces):
    trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False).export(path)
    return path


def _fan_square(half: float = 0.4):
    """The square [-half, half]^2 at z = 0 as a fan of four triangles of unequal areas around an
    off-centre vertex (so that a sampler that is not area-uniform is not uniform on the square)."""
    v = [[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0], [0.25 * half, -0.4 * half, 0]]
    return v, [[4, 0, 1], [4, 1, 2], [4, 2, 3], [4, 3, 0]]


def _pd(tmp_path, geometry, source_mesh=None, target_mesh=None, K=3):
    return PairData(
        "p", [], times=tuple(np.linspace(0, 1, K)), geometry=geometry, source_mesh=source_mesh, target_mesh=target_mesh
    )


def test_chamfer_of_one_point_above_a_flat_square_by_integration(tmp_path):
    # GT: the square [-0.4, 0.4]^2 (area 0.64, radius 0.4 sqrt 2); the submission: the one point
    # p = (0, 0, 0.3). min_q |p - q| = 0.3 (the foot of p is on the square), and mean_q |p - q| over
    # area-uniform samples is the area mean of sqrt(0.09 + x^2 + y^2), integrated numerically.
    from scipy.integrate import dblquad

    h, half = 0.3, 0.4
    gt = _mesh_file(tmp_path / "gt.ply", *_fan_square(half))
    (tmp_path / "geometry").mkdir()
    trimesh.PointCloud(np.array([[0.0, 0.0, h]])).export(tmp_path / "geometry" / "000.ply")
    mean_dist = dblquad(lambda y, x: np.sqrt(h * h + x * x + y * y), -half, half, -half, half)[0] / (2 * half) ** 2
    r = half * np.sqrt(2.0)
    expected = 0.5 * (h + mean_dist) / r
    out = chamfer_endpoints(_pd(tmp_path, {0: tmp_path / "geometry" / "000.ply"}, source_mesh=gt))
    assert out["chamfer_t0"] == pytest.approx(expected, abs=1e-3)  # Monte Carlo error of 20 000 samples: ~3e-4
    # only t = 0 was submitted: no t = 1 value and no mean of the two
    assert set(out) == {"chamfer_t0"}


def test_chamfer_endpoints_are_the_documented_samples(tmp_path):
    # P and Q: 20 000 area-uniform samples with seed 0 each, so a mesh submitted as its own ground
    # truth scores exactly 0, and any other mesh scores the chamfer of those two sample sets / r
    from texmorph.surface import sample_surface as _sample

    _box(tmp_path / "a.ply")
    _box(tmp_path / "b.ply", extents=(0.8, 0.8, 0.8))
    (tmp_path / "geometry").mkdir()
    _box(tmp_path / "geometry" / "000.ply")  # A itself
    _box(tmp_path / "geometry" / "002.ply", centre=(0.05, 0.02, 0), extents=(0.7, 0.9, 0.8), subdivide=2)
    out = chamfer_endpoints(
        _pd(
            tmp_path,
            {0: tmp_path / "geometry" / "000.ply", 2: tmp_path / "geometry" / "002.ply"},
            tmp_path / "a.ply",
            tmp_path / "b.ply",
        )
    )
    assert out["chamfer_t0"] == 0.0
    sub, gt_b = (trimesh.load(tmp_path / n, force="mesh", process=False) for n in ("geometry/002.ply", "b.ply"))
    p = _sample(np.asarray(sub.vertices, float), np.asarray(sub.faces), 20_000, 0)[0]
    q = _sample(np.asarray(gt_b.vertices, float), np.asarray(gt_b.faces), 20_000, 0)[0]
    r_b = float(np.linalg.norm(gt_b.vertices, axis=1).max())
    assert out["chamfer_t1"] == pytest.approx(chamfer(p, q) / r_b, rel=1e-12)
    assert out["chamfer_endpoints"] == pytest.approx(0.5 * out["chamfer_t1"], rel=1e-12)
    # t = 1 alone: no mean; a geometry file whose ground truth is missing: no value
    only_t1 = chamfer_endpoints(
        _pd(tmp_path, {2: tmp_path / "geometry" / "002.ply"}, tmp_path / "a.ply", tmp_path / "b.ply")
    )
    assert set(only_t1) == {"chamfer_t1"}
    assert chamfer_endpoints(_pd(tmp_path, {0: tmp_path / "geometry" / "000.ply"}, None, tmp_path / "b.ply")) == {}


def test_unusable_geometry_is_refused(tmp_path):
    from texmorph.errors import TexmorphError

    _box(tmp_path / "a.ply")
    (tmp_path / "geometry").mkdir()
    empty = tmp_path / "geometry" / "000.ply"
    empty.write_text(
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    with pytest.raises(TexmorphError, match="no vertices found"):
        chamfer_endpoints(_pd(tmp_path, {0: empty}, tmp_path / "a.ply"))
    flat = _mesh_file(tmp_path / "geometry" / "001.ply", [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    with pytest.raises(TexmorphError, match="zero area"):
        chamfer_endpoints(_pd(tmp_path, {0: flat}, tmp_path / "a.ply"))


def _diagonal_square(tmp_path, name):
    """The unit square at z = 0 cut along its diagonal: face 0 (below y = x) 'head', face 1 'tail'."""
    v, f = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]]
    _mesh_file(tmp_path / f"{name}.ply", v, f)  # exact in float32 too
    (tmp_path / f"{name}.json").write_text(json.dumps({"labels": ["head", "tail"], "face_labels": [0, 1]}))
    return np.asarray(v, float), np.asarray(f)


def test_part_labels_are_those_of_the_nearest_of_50000_samples(tmp_path):
    # Source points on the part boundary (the diagonal): each takes the part of its nearest
    # labelled sample (50 000, seed 0), found here by brute force. All target points lie deep in
    # B's 'head', so part_transfer is the share of source points labelled 'head' on A.
    from texmorph.surface import sample_surface as _sample

    v, f = _diagonal_square(tmp_path, "a")
    _diagonal_square(tmp_path, "b")
    t = np.linspace(0.05, 0.95, 200)
    src = np.stack([t, t, np.zeros_like(t)], 1)
    _corr(tmp_path, src, np.tile([0.9, 0.1, 0.0], (len(src), 1)))
    pts, fi = _sample(v, f, 50_000, 0)
    nearest = np.argmin((pts * pts).sum(1)[None, :] - 2.0 * src @ pts.T, axis=1)  # |p - s|^2 - |s|^2
    share_head = float(np.mean(np.array([0, 1])[fi[nearest]] == 0))
    assert 0.2 < share_head < 0.8  # the boundary really is mixed
    pd = PairData(
        "p",
        [],
        correspondence=tmp_path / "correspondence.npz",
        source_mesh=tmp_path / "a.ply",
        target_mesh=tmp_path / "b.ply",
        source_parts=tmp_path / "a.json",
        target_parts=tmp_path / "b.json",
    )
    out = part_transfer(pd)
    assert out["part_transfer"] == share_head
    assert out["part_transfer_floor"] == 1.0  # B is the same labelled mesh: the identity agrees everywhere


def test_part_transfer_checks_the_shapes_and_takes_a_single_point(tmp_path):
    from texmorph.errors import TexmorphError

    _diagonal_square(tmp_path, "a")
    pd = PairData(
        "p",
        [],
        correspondence=tmp_path / "correspondence.npz",
        source_mesh=tmp_path / "a.ply",
        target_mesh=tmp_path / "a.ply",
        source_parts=tmp_path / "a.json",
        target_parts=tmp_path / "a.json",
    )
    _corr(tmp_path, np.array([[0.9, 0.1, 0.0]]), np.array([[0.1, 0.9, 0.0]]))  # head -> tail
    assert part_transfer(pd) == {"part_transfer": 0.0, "part_transfer_floor": 1.0, "part_transfer_margin": -1.0}
    for src, tgt in [
        (np.zeros((3, 3)), np.zeros((2, 3))),
        (np.zeros((3, 2)), np.zeros((3, 2))),
        (np.zeros((0, 3)), np.zeros((0, 3))),
        (np.zeros(3), np.zeros(3)),
    ]:
        _corr(tmp_path, src, tgt)
        with pytest.raises(TexmorphError, match=r"must both be \[N, 3\] with N > 0"):
            part_transfer(pd)
