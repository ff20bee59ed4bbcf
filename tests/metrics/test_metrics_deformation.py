"""Geometry over t (arap_energy, edge_stretch_p95, flip_rate, tear_rate): hand-computed values on tiny
meshes, the slow twins against the fast paths, and the sequences that have no correspondence over t."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from texmorph.errors import TexmorphError
from texmorph.metric import PairData
from texmorph_metrics import deformation as D

#: The unit square cut along a diagonal (4 vertices, 2 faces, 5 edges), at z = 0.
SQUARE = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def _grid() -> tuple[np.ndarray, np.ndarray]:
    """A 3 x 3 grid of vertices at z = 0 (x, y in 0, 1, 2), each cell cut along its diagonal: 8 faces."""
    v = np.array([[x, y, 0.0] for y in range(3) for x in range(3)])
    f = []
    for y in range(2):
        for x in range(2):
            a = 3 * y + x
            f += [[a, a + 1, a + 4], [a, a + 4, a + 3]]
    return v, np.array(f)


def _write(tmp_path, frames, faces=None) -> PairData:
    """geometry/<k>.ply of ``frames`` (each [N, 3]) as meshes with ``faces``, or point clouds."""
    geo = tmp_path / "geometry"
    geo.mkdir(exist_ok=True)
    paths = {}
    for k, v in enumerate(frames):
        p = geo / f"{k:03d}.ply"
        m = trimesh.Trimesh(v, faces, process=False) if faces is not None else trimesh.PointCloud(v)
        m.export(p)
        paths[k] = p
    return PairData("p", [], times=tuple(np.linspace(0, 1, len(frames))), geometry=paths)


def _rotation(axis, angle):
    return trimesh.transformations.rotation_matrix(angle, axis)[:3, :3]


# --- hand-computed values --------------------------------------------------------------------------


def test_arap_energy_of_rigid_motion_and_scaling_by_hand(tmp_path):
    # t = 0.5: the square turned by 90 degrees about z and moved (rigid: energy 0); t = 1: scaled by 1.5
    # about the origin, so every rest edge e becomes 1.5 e and the best rotation is the identity:
    # E = sum |1.5 e - e|^2 / sum |e|^2 = 0.25. The mean over t > 0: 0.125.
    turned = SQUARE @ _rotation([0, 0, 1], np.pi / 2).T + [0.3, -0.2, 0.1]
    out = D.deformation(_write(tmp_path, [SQUARE, turned, 1.5 * SQUARE], SQUARE_FACES))
    assert out["arap_energy"] == pytest.approx(0.125, abs=1e-12)
    e = D.arap_energies(np.stack([SQUARE, turned, 1.5 * SQUARE]), D.edges_of(SQUARE_FACES))
    np.testing.assert_allclose(e, [0.0, 0.25], atol=1e-12)
    # scaling by 2: (2 - 1)^2 = 1
    assert D.deformation(_write(tmp_path, [SQUARE, 2 * SQUARE], SQUARE_FACES))["arap_energy"] == pytest.approx(1.0)


def test_edge_stretch_p95_by_hand(tmp_path):
    # Vertex 2 of the square moved from (1, 1) to (0.5, 0.5): the five edges 01, 12, 02, 23, 03 go from
    # lengths 1, 1, sqrt 2, 1, 1 to 1, sqrt .5, sqrt .5, sqrt .5, 1: stretches max(l/l0, l0/l) = 1, sqrt 2,
    # 2, sqrt 2, 1. Sorted: 1, 1, sqrt 2, sqrt 2, 2; the linear 95th percentile sits at 0.95 * 4 = 3.8:
    # sqrt 2 + 0.8 (2 - sqrt 2) = 1.6 + 0.2 sqrt 2.
    moved = SQUARE.copy()
    moved[2] = [0.5, 0.5, 0]
    out = D.deformation(_write(tmp_path, [SQUARE, moved], SQUARE_FACES))
    assert out["edge_stretch_p95"] == pytest.approx(1.6 + 0.2 * np.sqrt(2), abs=1e-12)
    # an unchanged mesh: every edge 1
    assert D.deformation(_write(tmp_path, [SQUARE, SQUARE], SQUARE_FACES))["edge_stretch_p95"] == 1.0


def test_flip_rate_counts_folded_faces_by_hand(tmp_path):
    # The grid's centre vertex (1, 1) pushed to (2.6, 1), beyond the right column: of its six faces, the
    # two right of it, [1, 5, 4] and [4, 5, 8], turn over (their signed areas in the plane go from +1 to
    # -0.6); the other four keep their orientation and the four faces away from it do not move. 2 / 8.
    v, f = _grid()
    moved = v.copy()
    moved[4] = [2.6, 1.0, 0.0]
    out = D.deformation(_write(tmp_path, [v, moved], f))
    assert out["flip_rate"] == pytest.approx(0.25)

    def signed(p):
        return np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])[:, 2]

    assert np.flatnonzero(np.sign(signed(v)) != np.sign(signed(moved))).tolist() == [3, 6]  # [1, 5, 4], [4, 5, 8]


def test_flip_rate_does_not_count_a_rigid_turn(tmp_path):
    # Turned upside down (180 degrees about x): every normal points against its t = 0 direction, but the
    # surface did not fold; the best rotation of each face's neighbourhood turns the normal with it.
    v, f = _grid()
    upside = v @ _rotation([1, 0, 0], np.pi).T
    out = D.deformation(_write(tmp_path, [v, upside, v], f))
    assert out["flip_rate"] == 0.0 and out["arap_energy"] == pytest.approx(0.0, abs=1e-12)
    assert out["tear_rate"] == 0.0 and out["edge_stretch_p95"] == pytest.approx(1.0)


def test_tear_rate_by_hand(tmp_path):
    # Four points: every other point is among a point's 8 nearest (k is capped at N - 1 = 3), so the six
    # pairs are followed. Vertex 2 of the square moved from (1, 1) to (2.5, 2.5): pair 02 goes from sqrt 2
    # to 2.5 sqrt 2 (more than double: torn), 12 from 1 to sqrt(1.5^2 + 2.5^2) = 2.92 (torn), 23 likewise
    # (torn); 01, 03, 13 do not move. 3 / 6.
    moved = SQUARE.copy()
    moved[2] = [2.5, 2.5, 0]
    assert D.deformation(_write(tmp_path, [SQUARE, moved], SQUARE_FACES))["tear_rate"] == pytest.approx(0.5)
    # as a point cloud (no faces): the tear rate alone
    out = D.deformation(_write(tmp_path, [SQUARE, moved, SQUARE]))
    assert out == {"tear_rate": pytest.approx(0.5)}


def test_tear_rate_follows_the_nearest_neighbours_and_is_strict(tmp_path):
    # Points on a line at 0, 1, 10, 11 with k = 1: the pairs (0, 1) and (2, 3) only. Point 3 moves to 13
    # (pair 23: 1 -> 3, torn); point 1 moves to exactly 2 (pair 01: 1 -> 2, doubled but not more: kept).
    line = np.array([[0.0, 0, 0], [1, 0, 0], [10, 0, 0], [11, 0, 0]])
    moved = line.copy()
    moved[3, 0], moved[1, 0] = 13.0, 2.0
    pts = np.stack([line, moved])
    assert D.tear_rate(pts, k=1) == 0.5 and D.tear_rate_reference(pts, k=1) == 0.5


# --- the slow twins ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_paths_agree_with_their_twins_on_a_deformed_sphere(seed):
    m = trimesh.creation.icosphere(subdivisions=1)
    rng = np.random.default_rng(seed)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    v = v + 0.01 * rng.standard_normal(v.shape)  # no exact ties between neighbour distances
    frames = [v] + [
        v @ _rotation(rng.standard_normal(3), 0.4 * k).T * (1 + 0.2 * k) + 0.15 * k * rng.standard_normal(v.shape)
        for k in range(1, 4)
    ]
    pts = np.stack(frames)
    edges = D.edges_of(f)
    np.testing.assert_allclose(D.arap_energies(pts, edges), D.arap_energies_reference(pts, f), rtol=1e-10)
    assert D.edge_stretch(pts, edges) == pytest.approx(D.edge_stretch_reference(pts, f), rel=1e-12)
    assert D.flips(pts, f, edges) == D.flips_reference(pts, f)
    assert 0 < D.flips(pts, f, edges) < 1  # the noise folds some faces
    assert D.tear_rate(pts) == D.tear_rate_reference(pts)
    assert 0 < D.tear_rate(pts) < 1


def test_tear_rate_twin_on_random_points():
    rng = np.random.default_rng(3)
    p0 = rng.random((200, 3))
    pts = np.stack([p0] + [p0 + 0.04 * k * rng.standard_normal(p0.shape) for k in range(1, 5)])
    assert D.tear_rate(pts) == D.tear_rate_reference(pts)


# --- what is and is not one sequence -----------------------------------------------------------------


def test_sequences_without_a_correspondence_over_t_have_no_value(tmp_path):
    v, f = _grid()
    # one file missing
    pd = _write(tmp_path, [v, v, v], f)
    del pd.geometry[1]
    assert D.deformation(pd) == {}
    # the faces differ at one t (another connectivity): nothing, not even the tear rate
    other = f.copy()
    other[0] = [0, 4, 1]
    (tmp_path / "faces").mkdir()
    pd = _write(tmp_path / "faces", [v, v], f)
    trimesh.Trimesh(v, other, process=False).export(pd.geometry[1])
    assert D.deformation(pd) == {}
    # point clouds of different sizes
    (tmp_path / "pts").mkdir()
    pd = _write(tmp_path / "pts", [v, v[:-1]])
    assert D.deformation(pd) == {}
    # a mesh at t = 0 and points at t = 1
    (tmp_path / "mixed").mkdir()
    pd = _write(tmp_path / "mixed", [v, v], f)
    trimesh.PointCloud(v).export(pd.geometry[1])
    assert D.deformation(pd) == {}


def test_a_broken_geometry_file_fails_with_its_name(tmp_path):
    pd = _write(tmp_path, [SQUARE, SQUARE], SQUARE_FACES)
    pd.geometry[1].write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    with pytest.raises(TexmorphError, match="001.ply"):
        D.deformation(pd)


def test_the_registered_specs_score_a_mesh_sequence_through_the_scorer(tmp_path):
    # The family's records name this function, need the geometry only, and are in the registry.
    from texmorph.registry import registry

    specs = registry.metric_specs(["arap_energy", "edge_stretch_p95", "flip_rate", "tear_rate"])
    assert {s.compute for s in specs} == {"texmorph_metrics.deformation:deformation"}
    assert all(s.scope == "pair" and s.needs == ("geometry",) and s.higher_is_better is False for s in specs)
    moved = SQUARE.copy()
    moved[2] = [0.5, 0.5, 0]
    pd = _write(tmp_path, [SQUARE, moved], SQUARE_FACES)
    assert pd.provides(specs[0].needs)
    out = specs[0].load()(pd)
    assert set(out) == {s.id for s in specs}
