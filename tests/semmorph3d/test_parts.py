"""SemMorph3D's parts on small real meshes: binding (Eq. 1 / 4), the networks (Eqs. 2, 3),
each loss against a hand-computed value, training determinism and convergence."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.surface import chamfer, sample_surface
from texmorph_gaussians.geometry.mesh import Mesh, unique_edges, vertex_normals
from texmorph_gaussians.model import quat_to_rotmat
from texmorph_methods.semmorph3d.arap import directed_edges
from texmorph_methods.semmorph3d.binding import bind, rotmat_to_quat
from texmorph_methods.semmorph3d.graph import geodesics, hybrid_graph
from texmorph_methods.semmorph3d.losses import SMOOTH_EPS, alignment, arap_path, geodesic_distortion, texture_smoothness
from texmorph_methods.semmorph3d.networks import (
    FeatureNet,
    FlowNet,
    column_softmax_product,
    normalized_adjacency,
    row_softmax_products,
    soft_correspondence,
    soft_correspondences,
)
from texmorph_methods.semmorph3d.scaffold import Scaffold
from texmorph_methods.semmorph3d.spec import SemMorphConfig
from texmorph_methods.semmorph3d.train import train_pair

from .helpers import box, icosphere, tetra


def _random_rotation(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=4)
    return quat_to_rotmat(torch.as_tensor(q[None], dtype=torch.float64))[0].numpy()


def test_binding_round_trip_reproduces_every_mean():
    m = icosphere(2, radius=0.7)
    rng = np.random.default_rng(0)
    means = rng.normal(size=(2000, 3))
    means = 0.7 * means / np.linalg.norm(means, axis=1, keepdims=True) * rng.uniform(0.9, 1.1, (2000, 1))
    b = bind(m, means)
    v = torch.as_tensor(m.vertices, dtype=torch.float32)
    back = b.positions(v).double().numpy()
    assert np.abs(back - means).max() < 2e-6
    assert torch.allclose(b.bary.sum(1), torch.ones(b.n), atol=1e-5)
    # the offsets are signed distances to the face planes (outside > 0 for points beyond the sphere)
    assert (b.offset[torch.as_tensor(np.linalg.norm(means, axis=1) > 0.75)] > 0).all()


def test_binding_follows_a_rigid_motion_of_the_mesh():
    m = box()
    rng = np.random.default_rng(1)
    means, _ = sample_surface(m.vertices, m.faces, 500, seed=2)
    means = means + 0.02 * rng.normal(size=means.shape)
    b = bind(m, means)
    R, tvec = _random_rotation(3), np.array([0.2, -0.1, 0.4])
    moved = torch.as_tensor(m.vertices @ R.T + tvec, dtype=torch.float32)
    np.testing.assert_allclose(b.positions(moved).double().numpy(), means @ R.T + tvec, atol=3e-6)


def test_closest_binding_reproduces_means_and_keeps_coordinates_on_the_face():
    m = box()
    rng = np.random.default_rng(3)
    means, _ = sample_surface(m.vertices, m.faces, 400, seed=4)
    means = means + 0.05 * rng.normal(size=means.shape)  # many beyond an edge or corner of their face
    b = bind(m, means, "closest")
    v = torch.as_tensor(m.vertices, dtype=torch.float32)
    assert np.abs(b.positions(v).double().numpy() - means).max() < 2e-6
    assert b.bary.min() >= 0 and torch.allclose(b.bary.sum(1), torch.ones(b.n), atol=1e-6)
    p = bind(m, means)  # the projection binding
    assert p.bary.min() < -0.01  # the projections of some fall outside their face
    inside = p.bary.min(1).values >= 0
    assert inside.any() and (~inside).any()
    # where the projection is inside its face, the two bindings are the same
    torch.testing.assert_close(b.bary[inside], p.bary[inside], atol=1e-5, rtol=0)
    torch.testing.assert_close(b.offset[inside], p.offset[inside], atol=1e-5, rtol=0)
    assert b.tangent[inside].abs().max() < 1e-5
    # both follow a rigid motion
    R, tvec = _random_rotation(5), np.array([0.1, 0.3, -0.2])
    moved = torch.as_tensor(m.vertices @ R.T + tvec, dtype=torch.float32)
    np.testing.assert_allclose(b.positions(moved).double().numpy(), means @ R.T + tvec, atol=3e-6)


def test_closest_binding_stays_near_a_sliver_that_opens():
    """A point beside a thin sliver projects far outside it: the projection binding throws it away
    when the sliver opens, the closest-point binding keeps it at its distance from the face."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.01, 0.0]])  # a sliver 0.01 high
    m = Mesh(v, np.array([[0, 1, 2]]))
    mu = np.array([[0.5, 0.3, 0.02]])  # 0.29 beyond the sliver's top vertex, in its plane's direction
    proj, close = bind(m, mu), bind(m, mu, "closest")
    assert proj.bary.max() > 20  # the projection lies 30 sliver heights beyond the face
    opened = torch.as_tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.5, 0.0]], dtype=torch.float32)
    far = (proj.positions(opened)[0] - opened[2]).norm()
    near = (close.positions(opened)[0] - opened[2]).norm()
    dist = float(np.linalg.norm(mu[0] - v[2]))  # the point's distance to the mesh (to the sliver's tip)
    assert far > 10 * dist
    assert near <= dist + 1e-6


def test_binding_rejects_bad_shapes():
    with pytest.raises(TexmorphError, match=r"means must be \[N, 3\]"):
        bind(icosphere(1), np.zeros((4, 2)))
    with pytest.raises(TexmorphError, match=r"unknown mode 'nearest'; expected one of projection, closest"):
        bind(icosphere(1), np.zeros((4, 3)), "nearest")


def test_rotmat_to_quat_round_trip():
    R = torch.stack([torch.as_tensor(_random_rotation(s)) for s in range(50)])
    q = rotmat_to_quat(R)
    assert torch.allclose(quat_to_rotmat(q), R, atol=1e-10)
    assert torch.allclose(q.norm(dim=1), torch.ones(50, dtype=q.dtype))


def test_flow_is_exactly_the_rest_shape_at_t0_and_continuous():
    torch.manual_seed(0)
    m = icosphere(2)
    v = torch.as_tensor(m.vertices, dtype=torch.float32)
    adj = normalized_adjacency(unique_edges(m.faces), m.n_vertices)
    flow = FlowNet(hidden=32, layers=5)
    disp = torch.randn_like(v)
    assert torch.equal(flow(v, disp, 0.0, adj), v)
    a, b = flow(v, disp, 0.5, adj), flow(v, disp, 0.5 + 1e-4, adj)
    assert (a - b).abs().max() < 1e-3 and not torch.equal(a, v)
    with pytest.raises(TexmorphError, match="scalar"):
        flow(v, disp, torch.tensor([0.1, 0.2]), adj)


def test_correspondence_rows_sum_to_one():
    torch.manual_seed(0)
    a, b = icosphere(2), box()
    net = FeatureNet(hidden=32)
    fa = net(
        torch.as_tensor(a.vertices, dtype=torch.float32),
        torch.as_tensor(vertex_normals(a.vertices, a.faces), dtype=torch.float32),
        normalized_adjacency(unique_edges(a.faces), a.n_vertices),
    )
    fb = net(
        torch.as_tensor(b.vertices, dtype=torch.float32),
        torch.as_tensor(vertex_normals(b.vertices, b.faces), dtype=torch.float32),
        normalized_adjacency(unique_edges(b.faces), b.n_vertices),
    )
    assert torch.allclose(fa.norm(dim=1), torch.ones(len(fa)), atol=1e-5)
    pi = soft_correspondence(fa, fb, 100.0)
    assert pi.shape == (a.n_vertices, b.n_vertices)
    assert torch.allclose(pi.sum(1), torch.ones(len(pi)), atol=1e-5) and (pi >= 0).all()


def test_both_correspondences_from_one_similarity_match_two_softmaxes():
    torch.manual_seed(1)
    fa = torch.nn.functional.normalize(torch.randn(40, 16), dim=1)
    fb = torch.nn.functional.normalize(torch.randn(30, 16), dim=1)
    pi, rev = soft_correspondences(fa, fb, 100.0)
    assert pi.shape == (40, 30) and rev.shape == (30, 40)
    torch.testing.assert_close(pi, soft_correspondence(fa, fb, 100.0), rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(rev, soft_correspondence(fb, fa, 100.0), rtol=1e-4, atol=1e-6)
    # the floor keeps every entry at or above exp(-60) of its row's largest
    pi, rev = soft_correspondences(fa * 3, fb, 100.0)
    assert (pi >= pi.amax(1, keepdim=True) * math.exp(-60.5)).all()
    assert (rev >= rev.amax(1, keepdim=True) * math.exp(-60.5)).all()


def test_softmax_products_match_autograd_and_finite_differences():
    """Training's fused Pi products: the values and gradients of softmax, product and gather."""
    gen = torch.Generator().manual_seed(4)
    z = (3 * torch.randn(6, 5, dtype=torch.float64, generator=gen)).requires_grad_()
    v = torch.randn(5, 3, dtype=torch.float64, generator=gen)
    x = torch.randn(6, 3, dtype=torch.float64, generator=gen).requires_grad_()
    rows = torch.tensor([4, 1])
    assert torch.autograd.gradcheck(lambda z: row_softmax_products(z, v, rows), (z,))
    assert torch.autograd.gradcheck(lambda z: row_softmax_products(z, v, rows)[1], (z,))  # only the rows used
    assert torch.autograd.gradcheck(lambda z, x: column_softmax_product(z, x), (z, x))
    out, p_rows = row_softmax_products(z, v, rows)
    torch.testing.assert_close(out, torch.softmax(z, 1) @ v)
    torch.testing.assert_close(p_rows, torch.softmax(z, 1)[rows])
    assert row_softmax_products(z, v)[1].shape == (0, 5)
    torch.testing.assert_close(column_softmax_product(z, x), torch.softmax(z, 0).T @ x)


def test_flow_states_at_many_times_equal_one_time_each():
    torch.manual_seed(2)
    m = icosphere(1)
    v = torch.as_tensor(m.vertices, dtype=torch.float32)
    adj = normalized_adjacency(unique_edges(m.faces), m.n_vertices)
    flow, disp = FlowNet(hidden=16, layers=3), torch.randn(m.n_vertices, 3)
    times = [0.2, 0.55, 1.0]
    batched = flow.states(v, disp, times, adj)
    assert batched.shape == (3, m.n_vertices, 3)
    for k, t in enumerate(times):
        torch.testing.assert_close(batched[k], flow(v, disp, t, adj), rtol=1e-5, atol=1e-6)


def test_geodesic_distortion_gradient_with_a_symmetric_target():
    """The symmetric target's own backward ((G + G^T) P D) against autograd's and finite differences."""
    gen = torch.Generator().manual_seed(3)
    pi = torch.rand(7, 9, dtype=torch.float64, generator=gen).requires_grad_()
    d_t = torch.rand(9, 9, dtype=torch.float64, generator=gen)
    d_t = d_t + d_t.T
    d_s = torch.rand(7, 7, dtype=torch.float64, generator=gen)
    rows = torch.tensor([0, 2, 5])
    for r in (None, rows):
        assert torch.autograd.gradcheck(lambda p, r=r: geodesic_distortion(p, d_s, d_t, r, symmetric=True), (pi,))
        fast = torch.autograd.grad(geodesic_distortion(pi, d_s, d_t, r, symmetric=True), pi)[0]
        plain = torch.autograd.grad(geodesic_distortion(pi, d_s, d_t, r, symmetric=False), pi)[0]
        torch.testing.assert_close(fast, plain)
    # an asymmetric target is never given the symmetric backward (checked when not told)
    d_a = d_t.clone()
    d_a[0, 1] += 1.0
    assert torch.autograd.gradcheck(lambda p: geodesic_distortion(p, d_s, d_a), (pi,))


def test_truncated_geodesic_term_is_its_dense_twin_on_each_rows_largest_entries():
    """``topk``: the sparse products (CSR, sampled gradient) against the dense sandwich of Pi with all but
    each row's k largest entries zeroed, values and gradients through a softmax; k >= m is the full term."""
    from texmorph_methods.semmorph3d.losses import _SymmetricSandwich

    gen = torch.Generator().manual_seed(5)
    for dtype in (torch.float32, torch.float64):
        z = (3 * torch.randn(12, 40, generator=gen)).to(dtype).requires_grad_()
        d_t = torch.rand(40, 40, generator=gen).to(dtype)
        d_t = d_t + d_t.T
        d_s = torch.rand(12, 12, generator=gen).to(dtype)
        pi = torch.softmax(z, 1)
        sparse = geodesic_distortion(pi, d_s, d_t, symmetric=True, topk=7)
        (g_sparse,) = torch.autograd.grad(sparse, z, retain_graph=True)
        vals, idx = pi.topk(7, 1)
        pk = torch.zeros_like(pi).scatter(1, idx, vals)
        dense = ((_SymmetricSandwich.apply(pk, d_t) - d_s) ** 2).mean()
        (g_dense,) = torch.autograd.grad(dense, z, retain_graph=True)
        tol = {"rtol": 1e-5, "atol": 1e-7} if dtype == torch.float32 else {}
        torch.testing.assert_close(sparse, dense, **tol)
        torch.testing.assert_close(g_sparse, g_dense, **tol)
        full = geodesic_distortion(pi, d_s, d_t, symmetric=True)
        torch.testing.assert_close(geodesic_distortion(pi, d_s, d_t, symmetric=True, topk=40), full)
        assert not torch.isclose(sparse, full)  # 7 of 40 entries is a different term
    pi = torch.rand(5, 9, dtype=torch.float64, generator=gen).requires_grad_()
    d_t = torch.rand(9, 9, dtype=torch.float64, generator=gen)
    d_t = d_t + d_t.T
    d_s = torch.rand(5, 5, dtype=torch.float64, generator=gen)
    assert torch.autograd.gradcheck(lambda p: geodesic_distortion(p, d_s, d_t, symmetric=True, topk=4), (pi,))
    with pytest.raises(TexmorphError, match="topk must be >= 0"):
        geodesic_distortion(pi, d_s, d_t, topk=-1)
    with pytest.raises(TexmorphError, match="geo_topk must be >= 0"):
        SemMorphConfig(geo_topk=-1)


def test_column_softmax_product_where_most_of_a_column_underflows():
    """Logits 90+ below their column's largest (a trained Pi's columns) are clamped before exp: the
    same product and gradient as softmax's, whose exp gives 0 for them."""
    gen = torch.Generator().manual_seed(6)
    fa = torch.nn.functional.normalize(torch.randn(300, 16, generator=gen), dim=1)
    fb = torch.nn.functional.normalize(torch.randn(200, 16, generator=gen), dim=1)
    z = (500 * fa @ fb.T).requires_grad_()
    assert ((z - z.amax(0)).detach() < -87).float().mean() > 0.5
    x = torch.randn(300, 3, generator=gen).requires_grad_()
    g = torch.randn(200, 3, generator=gen)
    out = column_softmax_product(z, x)
    ref = torch.softmax(z, 0).T @ x
    torch.testing.assert_close(out, ref)
    grads = torch.autograd.grad(out, (z, x), g)
    ref_grads = torch.autograd.grad(ref, (z, x), g)
    for a, b in zip(grads, ref_grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_normalized_adjacency_is_symmetric_with_self_loops():
    A = normalized_adjacency(np.array([[0, 1], [1, 2]]), 3).to_dense()
    expected = np.array(
        [[1 / 2, 1 / math.sqrt(6), 0], [1 / math.sqrt(6), 1 / 3, 1 / math.sqrt(6)], [0, 1 / math.sqrt(6), 1 / 2]]
    )
    np.testing.assert_allclose(A.numpy(), expected, rtol=1e-6)


def test_geodesic_distortion_hand_computed():
    pi = torch.tensor([[1.0, 0.0], [0.5, 0.5]])
    d_t = torch.tensor([[0.0, 2.0], [2.0, 0.0]])
    d_s = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    # Pi D_T Pi^T = [[0, 1], [1, 1]]; minus D_S = [[0, 0], [0, 1]]; mean of squares = 1/4
    assert float(geodesic_distortion(pi, d_s, d_t)) == pytest.approx(0.25)
    # on the row subset {1}: (1 - 0)^2
    assert float(geodesic_distortion(pi, d_s, d_t, torch.tensor([1]))) == pytest.approx(1.0)
    with pytest.raises(TexmorphError, match="D_S must be"):
        geodesic_distortion(pi, torch.zeros(3, 3), d_t)


def test_texture_smoothness_hand_computed_on_a_tetrahedron():
    m = tetra()
    e = torch.as_tensor(unique_edges(m.faces))
    c = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    d = torch.as_tensor(np.linalg.norm(m.vertices[e[:, 0]] - m.vertices[e[:, 1]], axis=1), dtype=torch.float32)
    # edges from vertex 0: |dC|^2 = 1 over length 1; the other three: |dC|^2 = 2 over length sqrt(2)
    expected = (3 * 1 / (1 + SMOOTH_EPS) + 3 * 2 / (math.sqrt(2) + SMOOTH_EPS)) / 6
    assert float(texture_smoothness(c, e, d)) == pytest.approx(expected, rel=1e-6)


def test_alignment_hand_computed():
    v_end = torch.tensor([[1.0, 0, 0], [0, 0, 0]])
    pi = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    v_t = torch.tensor([[0.0, 0, 0], [0, 2.0, 0]])
    # Pi V_T = [[0, 2, 0], [0, 0, 0]]: squared distances 1 + 4 and 0
    assert float(alignment(v_end, pi, v_t)) == pytest.approx(2.5)


def test_arap_path_of_a_uniform_scaling_hand_computed():
    m = tetra()
    e = torch.as_tensor(directed_edges(m.faces))
    x = torch.as_tensor(m.vertices, dtype=torch.float64)
    s = 2.0
    times = [0.0, 0.25, 1.0]
    states = [x * (1 + (s - 1) * t) for t in times]
    # step a -> b of a scaling: E = ((b - a) / a)^2, divided by the step's length
    a_ = [1 + (s - 1) * t for t in times]
    expected = sum(((a_[k + 1] - a_[k]) / a_[k]) ** 2 / (times[k + 1] - times[k]) for k in range(2))
    assert float(arap_path(states, times, e)) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(TexmorphError, match="increase"):
        arap_path(states, [0.0, 0.5, 0.5], e)


def _scaffold(mesh: Mesh) -> Scaffold:
    g = hybrid_graph(mesh.vertices, mesh.faces, k=6)
    return Scaffold(
        mesh.vertices, mesh.faces, vertex_normals(mesh.vertices, mesh.faces), unique_edges(mesh.faces), geodesics(g)
    )


_SMALL = dataclasses.replace(SemMorphConfig(), hidden=32, iterations=40, geo_rows=100, time_samples=2)


def test_training_is_deterministic():
    a, b = _scaffold(icosphere(2, 0.6)), _scaffold(box((1.2, 0.6, 0.5)))
    t1 = train_pair(a, b, _SMALL)
    t2 = train_pair(a, b, _SMALL)
    assert torch.equal(t1.pi, t2.pi)
    assert torch.equal(t1.vertices(0.37), t2.vertices(0.37))
    t3 = train_pair(a, b, dataclasses.replace(_SMALL, seed=1))
    assert not torch.equal(t1.pi, t3.pi)


def test_training_is_deterministic_at_two_threads_on_a_mesh_past_torchs_grain():
    """At two threads torch adds the backward of an index (``x[..., j, :]``, 32768 elements or
    more) with atomics in arrival order: two trainings from the same inputs ended apart until
    the training ran under torch's deterministic operators (gaussians.threads)."""
    sphere = icosphere(4, 0.6)  # 2562 vertices: 15360 face edges, their [E, 3] index past torch's grain
    order = np.random.default_rng(0).permutation(len(sphere.vertices))  # a vertex's edges all over the list, as
    sphere = Mesh(sphere.vertices[order], np.argsort(order)[sphere.faces])  # in an extracted mesh
    a = _scaffold(sphere)
    b = _scaffold(Mesh(sphere.vertices * np.array([1.3, 0.8, 0.7]), sphere.faces))
    cfg = dataclasses.replace(_SMALL, iterations=10)  # the warm-up's single state: both threads add into one batch
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        runs = [train_pair(a, b, cfg) for _ in range(3)]  # the race is not lost every time
    finally:
        torch.set_num_threads(before)
    for other in runs[1:]:
        assert torch.equal(runs[0].vertices(0.61), other.vertices(0.61))
        assert runs[0].history[-1]["loss"] == other.history[-1]["loss"]
    assert not torch.are_deterministic_algorithms_enabled()  # restored after the training


def test_training_moves_the_source_onto_the_target():
    """A sphere morphs into a box: at t = 1 the deformed sphere lies on the box, at t = 0 it is
    the sphere exactly, and the path in between is continuous."""
    sphere, target = icosphere(2, 0.6), box((1.4, 0.6, 0.5))
    a, b = _scaffold(sphere), _scaffold(target)
    cfg = dataclasses.replace(_SMALL, iterations=150)
    traj = train_pair(a, b, cfg)
    tb, _ = sample_surface(target.vertices, target.faces, 5000, 0)
    before = chamfer(sphere.vertices, tb)
    after = chamfer(traj.vertices(1.0).double().numpy(), tb)
    assert after < 0.4 * before, (before, after)
    assert torch.equal(traj.vertices(0.0), torch.as_tensor(sphere.vertices, dtype=torch.float32))
    steps = [traj.vertices(t) for t in np.linspace(0, 1, 21)]
    jumps = [float((q - p).norm(dim=1).max()) for p, q in zip(steps, steps[1:])]
    assert max(jumps) < 0.2
    assert traj.history[0]["loss"] > traj.history[-1]["loss"]


def test_vertex_colours_average_bound_gaussians_and_never_go_black():
    """Every vertex gets a colour from Gaussians with weight: a Gaussian off a face's corner
    has weight 0 there (it once produced black vertices that L_smooth spread as dark spots)."""
    from texmorph_methods.semmorph3d.appearance import ColourPath, vertex_weights_filled

    m = icosphere(2, 0.7)
    rng = np.random.default_rng(0)
    means, _ = sample_surface(m.vertices, m.faces, 3000, seed=1)
    means = means + 0.01 * rng.normal(size=means.shape)
    b = bind(m, means)
    op = torch.as_tensor(rng.uniform(0.05, 1.0, len(means)), dtype=torch.float32)
    w = vertex_weights_filled(b.vertex_weights(m.n_vertices, op), m.vertices, means)
    rows = torch.zeros(m.n_vertices).index_add_(0, w.indices()[0], w.values())
    assert torch.allclose(rows, torch.ones(m.n_vertices), atol=1e-5)  # every row averages, none is empty
    grey = torch.full((len(means), 3), 0.6)
    assert torch.allclose(torch.sparse.mm(w, grey), torch.full((m.n_vertices, 3), 0.6), atol=1e-5)

    c0 = torch.as_tensor(rng.uniform(0, 1, (len(means), 3)), dtype=torch.float32)
    c1 = torch.as_tensor(rng.uniform(0, 1, (len(means), 3)), dtype=torch.float32)
    path = ColourPath.linear(c0, c1)
    e = unique_edges(m.faces)
    d = np.linalg.norm(m.vertices[e[:, 0]] - m.vertices[e[:, 1]], axis=1)
    from texmorph_methods.semmorph3d.losses import texture_smoothness

    before = float(texture_smoothness(torch.sparse.mm(w, path.at(0.5)), torch.as_tensor(e), torch.as_tensor(d)))
    losses = path.optimise(w, e, d, lambda_smooth=1.0, fidelity=1.0, iterations=60, seed=0)
    after = float(texture_smoothness(torch.sparse.mm(w, path.at(0.5)), torch.as_tensor(e), torch.as_tensor(d)))
    assert after < before and losses[-1] < losses[0]
    assert torch.equal(path.at(0.0), c0.clamp(0, 1)) and torch.equal(path.at(1.0), c1.clamp(0, 1))
