"""The geometry library under SemMorph3D: closest points, the hybrid graph and its
geodesics, the ARAP energy and the mesh extractors, each against a slow twin, a closed
form or a hand-computed value."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.surface import chamfer, sample_surface
from texmorph.types import Camera
from texmorph_gaussians.geometry.extract import density_mesh, extract_mesh
from texmorph_gaussians.geometry.mesh import Mesh, closest_points, closest_points_brute, decimate
from texmorph_methods.semmorph3d.arap import (
    arap_energy,
    arap_reference,
    best_rotations,
    cotangent_weights,
    directed_edges,
)
from texmorph_methods.semmorph3d.graph import HybridGraph, dijkstra_reference, geodesics, hybrid_graph, mesh_graph

from .helpers import box, horseshoe, icosphere, surface_gaussians


@pytest.mark.parametrize("mesh", [icosphere(2), box()], ids=["icosphere", "box"])
def test_closest_points_match_the_brute_force_twin(mesh):
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)) * 0.8
    p, d, f = closest_points(mesh, pts)
    pb, db, fb = closest_points_brute(mesh, pts)
    np.testing.assert_allclose(d, db, atol=1e-12)
    np.testing.assert_allclose(p, pb, atol=1e-9)


def test_closest_point_of_a_point_on_the_surface_is_itself():
    m = icosphere(2)
    pts, fi = sample_surface(m.vertices, m.faces, 200, seed=3)
    p, d, f = closest_points(m, pts)
    assert d.max() < 1e-12 and np.array_equal(f, fi)


def test_sample_surface_is_seeded_and_on_the_mesh():
    m = box()
    a, _ = sample_surface(m.vertices, m.faces, 500, seed=7)
    b, _ = sample_surface(m.vertices, m.faces, 500, seed=7)
    assert np.array_equal(a, b)
    half = np.array([0.5, 0.3, 0.2])
    assert np.abs(np.abs(a) - half).min(1).max() < 1e-12  # every sample lies on one of the faces
    assert (np.abs(a) <= half + 1e-12).all()


def test_chamfer_known_values():
    a = np.zeros((1, 3))
    b = np.array([[3.0, 4.0, 0.0]])
    assert chamfer(a, b) == pytest.approx(5.0)
    c = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    # c -> a: 0 and 1 (mean 0.5); a -> c: 0  => (0.5 + 0) / 2
    assert chamfer(c, a) == pytest.approx(0.25)


def test_geodesics_match_the_heap_dijkstra_twin():
    m = icosphere(2)
    g = hybrid_graph(m.vertices, m.faces, k=6)
    D = geodesics(g, dtype=np.float64)
    for s in (0, 17, 101):
        np.testing.assert_allclose(D[s], dijkstra_reference(g, s), rtol=1e-12)
    assert np.allclose(D, D.T) and np.all(np.diag(D) == 0)


def test_sphere_geodesics_approximate_great_circles():
    m = icosphere(3)
    v = m.vertices
    D = geodesics(hybrid_graph(v, m.faces, k=8), dtype=np.float64)
    great = np.arccos(np.clip(v @ v.T, -1, 1))
    far = great > 0.5
    ratio = D[far] / great[far]
    assert 0.99 < np.median(ratio) < 1.08  # k-NN edges remove most of the mesh-path zig-zag
    Dm = geodesics(mesh_graph(v, m.faces), dtype=np.float64)
    assert np.median(Dm[far] / great[far]) > np.median(ratio)  # mesh-only paths are longer


def test_hybrid_graph_rejects_shortcuts_across_a_gap():
    m = horseshoe(gap_angle_deg=3.0)
    n = m.n_vertices
    ends = (n - 2, n - 1)  # the centres of the two end caps, 0.037 apart in space
    kept = hybrid_graph(m.vertices, m.faces, k=8)
    leaky = hybrid_graph(m.vertices, m.faces, k=8, reject_shortcuts=False)
    assert kept.n_knn_rejected > 0 and leaky.n_knn_rejected == 0
    along = (0.7 - 0.12) * (2 * math.pi - math.radians(3.0))  # the tube's inner side, the shortest way round
    assert geodesics(kept)[ends] > 0.95 * along
    assert geodesics(leaky)[ends] < 0.1  # the k-NN edge across the gap short-cuts the whole tube
    assert geodesics(mesh_graph(m.vertices, m.faces))[ends] > 0.95 * along


def test_disconnected_graph_is_refused_with_the_count():
    g = HybridGraph(4, np.array([[0, 1], [2, 3]]), np.ones(2), 2, 0, 0)
    with pytest.raises(TexmorphError, match="disconnected.*2 vertices unreachable"):
        geodesics(g)


def _tensor(a):
    return torch.as_tensor(np.asarray(a), dtype=torch.float64)


def test_arap_is_zero_for_rigid_motions_and_known_for_scaling():
    m = icosphere(2)
    e = torch.as_tensor(directed_edges(m.faces))
    x = _tensor(m.vertices)
    a = 0.7
    R = _tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    y = x @ R.T + _tensor([0.3, -1.0, 2.0])
    assert float(arap_energy(x, y, e)) < 1e-20
    # y = s x: the best rotation is I and every edge is off by (s - 1) of itself -> E = (s - 1)^2
    assert float(arap_energy(x, 1.3 * x, e)) == pytest.approx(0.09, rel=1e-12)


def test_arap_matches_the_per_vertex_twin_with_and_without_weights():
    m = box()
    rng = np.random.default_rng(0)
    x = m.vertices
    y = x * [1.2, 0.9, 1.0] + 0.03 * rng.normal(size=x.shape)
    e = directed_edges(m.faces)
    w = cotangent_weights(x, m.faces, e)
    assert (w > 0).all()
    for weights in (None, w):
        w_t = None if weights is None else _tensor(weights)
        fast = float(arap_energy(_tensor(x), _tensor(y), torch.as_tensor(e), w_t))
        assert fast == pytest.approx(arap_reference(x, y, e, weights), rel=1e-10)


def test_arap_batch_equals_one_by_one():
    m = icosphere(1)
    e = torch.as_tensor(directed_edges(m.faces))
    x = _tensor(m.vertices)
    ys = torch.stack(
        [x * 1.1, x + 0.01 * torch.randn(x.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)]
    )
    batch = arap_energy(torch.stack([x, x]), ys, e)
    assert torch.allclose(batch, torch.stack([arap_energy(x, y, e) for y in ys]), rtol=1e-12)


def test_arap_gradient_with_detached_rotations_equals_the_full_gradient():
    """Envelope theorem: the rotations are optimal, so differentiating through them adds nothing."""
    m = icosphere(1)
    e = torch.as_tensor(directed_edges(m.faces))
    x = _tensor(m.vertices)
    g = torch.Generator().manual_seed(1)
    y = (x * _tensor([1.3, 1.0, 0.8]) + 0.05 * torch.randn(x.shape, generator=g, dtype=torch.float64)).requires_grad_()
    arap_energy(x, y, e).backward()
    g_detached = y.grad.clone()

    y2 = y.detach().clone().requires_grad_()
    i, j = e[:, 0], e[:, 1]
    ex, ey = x[j] - x[i], y2[j] - y2[i]
    cov = torch.zeros(x.shape[0], 3, 3, dtype=x.dtype).index_add(0, i, ex[:, :, None] * ey[:, None, :])
    U, _, Vh = torch.linalg.svd(cov)
    R = Vh.transpose(-1, -2) @ U.transpose(-1, -2)  # no reflections for this mild deformation
    assert torch.allclose(R, best_rotations(x, y2.detach(), e, torch.ones(len(e), dtype=x.dtype)), atol=1e-10)
    E = ((ey - (R[i] @ ex[:, :, None])[..., 0]) ** 2).sum() / (ex**2).sum()
    E.backward()
    assert torch.allclose(g_detached, y2.grad, atol=1e-9)


def test_arap_refuses_mismatched_shapes():
    with pytest.raises(TexmorphError, match="must both be"):
        arap_energy(torch.zeros(4, 3), torch.zeros(5, 3), torch.zeros(2, 2, dtype=torch.int64))


def _ring_cameras(n: int = 12, size: int = 64) -> list[Camera]:
    cams = []
    for k in range(n):
        a = 2 * math.pi * k / n
        el = 0.5 if k % 2 else -0.4
        eye = [2.7 * math.cos(a) * math.cos(el), 2.7 * math.sin(a) * math.cos(el), 2.7 * math.sin(el)]
        cams.append(Camera.look_at(eye, width=size, height=size, fov_x_deg=45))
    return cams


@pytest.fixture(scope="module")
def sphere_gaussians():
    return icosphere(3, radius=0.6), surface_gaussians(icosphere(3, radius=0.6), n=6000, scale=0.02)


def _surface_error(mesh: Mesh, truth: Mesh) -> float:
    a, _ = sample_surface(mesh.vertices, mesh.faces, 5000, 1)
    b, _ = sample_surface(truth.vertices, truth.faces, 5000, 2)
    return chamfer(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["density", "tsdf", "poisson"])
def test_extractors_recover_a_sphere_closed_and_in_one_piece(sphere_gaussians, method):
    truth, g = sphere_gaussians
    cams = _ring_cameras()
    res = extract_mesh(g, method, n_vertices=800, resolution=64, cameras=cams)
    m = res.mesh
    assert m.is_watertight() and m.euler_number() == 2, (m.is_watertight(), m.euler_number())
    assert abs(m.n_vertices - 800) < 80
    voxel = 1.2 / 58
    assert _surface_error(m, truth) < 1.5 * voxel, _surface_error(m, truth)


def test_density_mesh_fills_a_shell_with_a_gap_when_given_cameras(sphere_gaussians):
    """A shell of Gaussians with a small hole: fill-holes alone leaves an inner surface all
    round; the rendered depth maps show that the inside is not empty."""
    truth, g = sphere_gaussians
    from texmorph_gaussians.geometry.mesh import vertex_normals

    hollow = g.index(g.means[:, 2] < 0.57)  # a cap 0.2 across is missing

    def inner(m):  # share of the surface below the hole that faces the centre: an inner shell
        low = m.vertices[:, 2] < 0.3
        return float(((vertex_normals(m.vertices, m.faces) * m.vertices).sum(1) < 0)[low].mean())

    without = density_mesh(hollow, None, resolution=64)
    assert inner(without) > 0.2  # the inner face of the shell
    m = density_mesh(hollow, _ring_cameras(), resolution=64)
    assert m.is_watertight() and inner(m) < 0.01


def test_decimate_hits_the_vertex_count_and_stays_closed():
    m = icosphere(4)  # 2562 vertices
    d = decimate(m, 500)
    assert abs(d.n_vertices - 500) <= 10 and d.is_watertight() and d.euler_number() == 2
