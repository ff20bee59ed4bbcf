"""The parts of ``semmorph3d-plus`` and of the faithful row's Sec. 3.1 refinement, on small real
meshes: Sinkhorn's marginals, rotation-invariant descriptors, the rotation search, the
aligned trajectory, NeuroMorph's ARAP, the detail colour path and the refined binding."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from texmorph.types import Camera
from texmorph_gaussians.geometry.mesh import Mesh, unique_edges, vertex_normals
from texmorph_methods.semmorph3d.arap import arap_energy_edges, face_edges
from texmorph_methods.semmorph3d.correspondence import (
    pi_stats,
    rotation_angle_deg,
    rotation_search,
    sharp_correspondence,
    sinkhorn_log,
)
from texmorph_methods.semmorph3d.graph import geodesics, hybrid_graph
from texmorph_methods.semmorph3d.networks import soft_correspondence
from texmorph_methods.semmorph3d.scaffold import Scaffold
from texmorph_methods.semmorph3d.spectral import (
    cotangent_laplacian,
    heat_kernel_signature,
    laplacian_eigen,
    spectral_descriptors,
)
from texmorph_methods.semmorph3d.train import Alignment

from .helpers import box, horseshoe, icosphere, surface_gaussians


def _rotation(seed: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=seed).as_matrix()


def _bumpy(seed: int = 0) -> Mesh:
    """A sphere with a few bumps of different sizes: no symmetry, so descriptors and rotations are well posed."""
    m = icosphere(3, 0.6)
    v = m.vertices.copy()
    rng = np.random.default_rng(seed)
    for c, h, w in zip(rng.normal(size=(4, 3)), (0.35, 0.25, 0.15, 0.1), (0.3, 0.4, 0.25, 0.5)):
        c = c / np.linalg.norm(c)
        u = v / np.linalg.norm(v, axis=1, keepdims=True)
        v = v + h * np.exp(-np.sum((u - c) ** 2, 1) / w**2)[:, None] * u
    return Mesh(v, m.faces)


# --- Sinkhorn -------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(40, 40), (30, 50)])
def test_sinkhorn_rows_and_columns_sum_to_their_marginals(shape):
    n, m = shape
    g = torch.Generator().manual_seed(0)
    s = torch.randn(n, m, generator=g, dtype=torch.float64)
    a = torch.rand(n, generator=g, dtype=torch.float64) + 0.5
    b = torch.rand(m, generator=g, dtype=torch.float64) + 0.5
    a, b = a / a.sum(), b / b.sum()
    for log_a, log_b in ((None, None), (a.log(), b.log())):
        f, gg = sinkhorn_log(s, 0.5, 500, log_a, log_b)
        p = torch.exp((s + f[:, None] + gg[None, :]) / 0.5)
        ra = torch.full((n,), 1 / n, dtype=torch.float64) if log_a is None else a
        rb = torch.full((m,), 1 / m, dtype=torch.float64) if log_b is None else b
        torch.testing.assert_close(p.sum(1), ra, rtol=1e-9, atol=0)  # the last update is the rows'
        torch.testing.assert_close(p.sum(0), rb, rtol=1e-6, atol=0)


def test_sinkhorn_is_stable_at_a_tiny_temperature_and_refuses_bad_arguments():
    s = torch.randn(20, 20, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    f, g = sinkhorn_log(s, 1e-4, 50)  # exp(s / eps) alone would overflow
    assert torch.isfinite(f).all() and torch.isfinite(g).all()
    from texmorph.errors import TexmorphError

    with pytest.raises(TexmorphError, match="eps > 0"):
        sinkhorn_log(s, 0.0, 10)
    with pytest.raises(TexmorphError, match=r"\[n, m\]"):
        sinkhorn_log(s[0], 0.1, 10)


def _unbalanced_twin(s: np.ndarray, eps: float, rho: float, iterations: int) -> np.ndarray:
    """The plan of KL-relaxed columns (Chizat et al. 2018) by plain scaling in the probability domain:
    v = (b / K^T u)^(rho / (rho + eps)), u = a / (K v), P = diag(u) K diag(v), K = exp(S / eps)."""
    n, m = s.shape
    a, b = np.full(n, 1 / n), np.full(m, 1 / m)
    k = np.exp(s / eps)
    u, v = np.ones(n), np.ones(m)
    for _ in range(iterations):
        v = (b / (k.T @ u)) ** (rho / (rho + eps))
        u = a / (k @ v)
    return u[:, None] * k * v[None, :]


@pytest.mark.parametrize("rho", [0.02, 0.3, 5.0])
def test_unbalanced_sinkhorn_matches_its_slow_twin(rho):
    g = torch.Generator().manual_seed(3)
    s = torch.randn(30, 45, generator=g, dtype=torch.float64)
    f, gg = sinkhorn_log(s, 0.4, 300, column_kl=rho)
    p = torch.exp((s + f[:, None] + gg[None, :]) / 0.4)
    np.testing.assert_allclose(p.numpy(), _unbalanced_twin(s.numpy(), 0.4, rho, 300), rtol=1e-9, atol=1e-15)
    torch.testing.assert_close(p.sum(1), torch.full((30,), 1 / 30, dtype=torch.float64), rtol=1e-12, atol=0)


def test_the_column_penalty_moves_the_plan_from_the_row_softmax_to_the_balanced_plan():
    g = torch.Generator().manual_seed(4)
    s = torch.randn(30, 45, generator=g, dtype=torch.float64)
    eps = 0.4

    def plan(rho):
        f, gg = sinkhorn_log(s, eps, 400, column_kl=rho)
        return torch.exp((s + f[:, None] + gg[None, :]) / eps)

    def spread(p):  # the columns' largest relative distance from their share 1/45
        return float((p.sum(0) * 45 - 1).abs().max())

    spreads = [spread(plan(r)) for r in (0.001, 0.03, 0.3, 5.0, 500.0)]
    assert all(x > y for x, y in zip(spreads, spreads[1:])), spreads  # heavier penalty, columns nearer b
    soft, balanced = torch.softmax(s / eps, 1) / 30, plan(0.0)
    assert spread(balanced) < 1e-9
    assert float((plan(500.0) - balanced).abs().max()) < 0.01 * float(balanced.max())
    assert float((plan(0.001) - soft).abs().max()) < 0.01 * float(soft.max())
    with pytest.raises(Exception, match="column_kl >= 0"):
        sinkhorn_log(s, eps, 10, column_kl=-1.0)


def test_a_relaxed_column_marginal_enters_the_training_key_only_when_set():
    from texmorph.errors import TexmorphError
    from texmorph_methods.semmorph3d.spec import SemMorphConfig
    from texmorph_methods.semmorph3d.train import TRAIN_FIELDS, training_fields

    cfg = SemMorphConfig(correspondence="sinkhorn")
    assert set(training_fields(cfg)) == set(TRAIN_FIELDS)  # trainings from before the field keep their key
    relaxed = training_fields(dataclasses.replace(cfg, sinkhorn_column_kl=0.1))
    assert relaxed["sinkhorn_column_kl"] == 0.1 and set(relaxed) == set(TRAIN_FIELDS) | {"sinkhorn_column_kl"}
    with pytest.raises(TexmorphError, match="sinkhorn_column_kl >= 0"):
        SemMorphConfig(sinkhorn_column_kl=-0.5)


def test_sharp_correspondence_is_near_bijective_where_the_softmax_is_not():
    """Descriptors of the target are a permutation of the source's plus noise, with a hub: one
    target descriptor near many sources. The row softmax sends those sources to the hub; the
    annealed Sinkhorn spreads them so that nearly every target vertex is someone's best match."""
    g = torch.Generator().manual_seed(0)
    n = 200
    fa = torch.nn.functional.normalize(torch.randn(n, 16, generator=g), dim=1)
    perm = torch.randperm(n, generator=g)
    fb = torch.nn.functional.normalize(fa[perm] + 0.35 * torch.randn(n, 16, generator=g), dim=1)
    soft = soft_correspondence(fa, fb, 100.0)
    sharp, pot = sharp_correspondence(fa, fb, eps_end=0.01)
    from texmorph_methods.semmorph3d.correspondence import pi_from_potentials

    torch.testing.assert_close(pi_from_potentials(fa, fb, pot), sharp)
    torch.testing.assert_close(sharp.sum(1), torch.ones(n), rtol=1e-5, atol=1e-5)
    assert pi_stats(sharp)["coverage"] > pi_stats(soft)["coverage"] + 0.1
    assert pi_stats(sharp)["column_max_over_mean"] < 1.05 < pi_stats(soft)["column_max_over_mean"]
    inv = torch.argsort(perm)  # the true match of source i is target inv[i]
    assert (sharp.argmax(1) == inv).float().mean() >= (soft.argmax(1) == inv).float().mean()


# --- descriptors ----------------------------------------------------------------------------


def test_laplacian_rows_sum_to_zero_and_mass_is_the_area():
    m = box()
    L, mass = cotangent_laplacian(m.vertices, m.faces)
    assert abs(L.sum(1)).max() < 1e-10
    assert mass.sum() == pytest.approx(2 * (1 * 0.6 + 1 * 0.4 + 0.6 * 0.4))
    sph = icosphere(4)
    ev = laplacian_eigen(sph.vertices, sph.faces, 10).evals
    np.testing.assert_allclose(ev[:10], [0, 2, 2, 2, 6, 6, 6, 6, 6, 12], atol=0.05)  # l (l + 1) on the unit sphere


def test_descriptors_are_invariant_to_a_rigid_motion_of_the_mesh():
    m = _bumpy()
    d = spectral_descriptors(m.vertices, m.faces)
    for seed in range(3):
        moved = m.vertices @ _rotation(seed).T + np.array([0.4, -1.2, 2.0])
        np.testing.assert_allclose(spectral_descriptors(moved, m.faces), d, atol=1e-5, rtol=0)
    assert d.shape == (m.n_vertices, 24) and d.std(0).min() > 1e-3  # they do vary over the surface


def test_heat_kernel_signature_is_constant_on_a_sphere_and_larger_on_a_bump():
    sph = icosphere(3)
    h = heat_kernel_signature(laplacian_eigen(sph.vertices, sph.faces, 30), 4)
    assert (h.std(0) / h.mean(0)).max() < 0.02
    m = _bumpy()
    h = heat_kernel_signature(laplacian_eigen(m.vertices, m.faces, 30), 4)
    r = np.linalg.norm(m.vertices, axis=1)
    tip, flat = int(r.argmax()), int(r.argmin())
    assert h[tip, 0] > h[flat, 0]  # at short times the HKS grows with Gaussian curvature


# --- rotation search and the aligned trajectory ---------------------------------------------


def test_rotation_search_recovers_a_rotation_and_keeps_an_aligned_pair_still():
    m = _bumpy()
    d = spectral_descriptors(m.vertices, m.faces)
    R = _rotation(7)
    fit = rotation_search(m.vertices, m.vertices @ R.T + 0.3, d, d, n_rotations=1024)
    assert rotation_angle_deg(fit.R @ R.T) < 3.0, rotation_angle_deg(fit.R @ R.T)
    assert fit.score < 0.2 * fit.identity_score
    same = rotation_search(m.vertices, m.vertices, d, d, n_rotations=256)
    assert np.array_equal(same.R, np.eye(3)) and same.angle_deg == 0.0


def test_alignment_path_starts_at_the_source_and_ends_in_the_target_frame():
    R = torch.as_tensor(_rotation(3), dtype=torch.float32)
    al = Alignment(R, torch.tensor([0.1, 0.0, 0.0]), torch.tensor([0.0, 0.2, 0.0]))
    x = torch.randn(50, 3, generator=torch.Generator().manual_seed(0))
    y = al.forward(x)
    torch.testing.assert_close(al.to_world(y, 0.0), x, atol=1e-5, rtol=0)
    torch.testing.assert_close(al.to_world(y, 1.0), y, atol=1e-6, rtol=0)
    mid = al.to_world(y, 0.5)  # rigid all along: distances kept
    dist = lambda p: (p[:, None] - p[None]).norm(dim=-1)  # noqa: E731
    torch.testing.assert_close(dist(mid), dist(x), atol=1e-4, rtol=0)


def _scaffold(mesh: Mesh) -> Scaffold:
    g = hybrid_graph(mesh.vertices, mesh.faces, k=6)
    return Scaffold(
        mesh.vertices, mesh.faces, vertex_normals(mesh.vertices, mesh.faces), unique_edges(mesh.faces), geodesics(g)
    )


def test_plus_training_turns_a_rotated_target_back_and_ends_on_it():
    """A horseshoe morphs into the same horseshoe turned by 150 degrees about z, scaled: the
    search finds the turn, t = 0 is the source exactly, t = 1 lies on the turned target, and
    Pi is sharper than the softmax's."""
    from scipy.spatial.transform import Rotation

    from texmorph_methods.semmorph3d.spec import _PlusConfig
    from texmorph_methods.semmorph3d.train import train_pair

    src = horseshoe(nu=30, nv=8)
    R = Rotation.from_euler("z", 150, degrees=True).as_matrix()
    tgt = Mesh(1.1 * src.vertices @ R.T, src.faces)
    cfg = dataclasses.replace(
        _PlusConfig(), hidden=32, iterations=80, geo_rows=100, time_samples=2, flow_refine_iterations=40
    )
    traj = train_pair(_scaffold(src), _scaffold(tgt), cfg)
    assert abs(traj.stats["rotation"]["angle_deg"] - 150) < 10, traj.stats
    assert torch.equal(traj.vertices(0.0), torch.as_tensor(src.vertices, dtype=torch.float32))
    end = traj.vertices(1.0).double().numpy()
    assert np.abs(end - tgt.vertices).max(1).mean() < 0.1
    assert pi_stats(traj.pi)["coverage"] > 0.8


# --- NeuroMorph's ARAP ------------------------------------------------------------------------


def test_neuromorph_arap_is_zero_for_a_rigid_motion_and_known_for_a_scaling():
    m = box()
    x = torch.as_tensor(m.vertices, dtype=torch.float64)
    e = torch.as_tensor(face_edges(m.faces), dtype=torch.int64)
    R = torch.as_tensor(_rotation(0))
    assert float(arap_energy_edges(x, x @ R.T + 0.5, e, reg=0.0)) < 1e-20
    # scaling by s: every edge difference is off by (s - 1) times itself, the rotations are I
    s = 1.2
    lengths = ((x[e[:, 0]] - x[e[:, 1]]) ** 2).sum()
    assert float(arap_energy_edges(x, s * x, e, reg=0.0)) == pytest.approx(float((s - 1) ** 2 * lengths), rel=1e-9)
    assert len(e) == 3 * m.n_faces


# --- the detail colour path ---------------------------------------------------------------------


def test_detail_path_ends_at_its_own_colours_and_keeps_the_contrast_of_unrelated_details():
    from texmorph_methods.semmorph3d.appearance import DetailPath, local_correlation

    g = torch.Generator().manual_seed(0)
    n = 4000
    lf0, lf1 = torch.full((n, 3), 0.4), torch.full((n, 3), 0.6)
    hf0, hf1 = 0.1 * torch.randn(n, 3, generator=g), 0.1 * torch.randn(n, 3, generator=g)
    pos = torch.rand(n, 3, generator=g)
    rho = local_correlation(pos, hf0, hf1)
    assert float(rho.mean()) < 0.15  # unrelated details: nearly uncorrelated
    p = DetailPath(lf0, lf1, hf0, hf1, rho, torch.zeros(n, 0, 3))
    torch.testing.assert_close(p.at(0.0), (lf0 + hf0).clamp(0, 1))
    torch.testing.assert_close(p.at(1.0), (lf1 + hf1).clamp(0, 1))
    mid = p.at(0.5) - 0.5
    assert float(mid.std()) == pytest.approx(0.1, rel=0.15)  # a plain average would keep 0.071
    same = DetailPath(lf0, lf1, hf0, hf0.clone(), local_correlation(pos, hf0, hf0), torch.zeros(n, 0, 3))
    torch.testing.assert_close(same.at(0.5), (0.5 + hf0).clamp(0, 1), atol=1e-5, rtol=0)  # alike: linear


# --- the refined binding (Sec. 3.1) ---------------------------------------------------------


def _cameras(n: int = 6, size: int = 40) -> list[Camera]:
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n
        el = 0.4 if k % 2 else -0.3
        out.append(
            Camera.look_at(
                [2.5 * math.cos(a) * math.cos(el), 2.5 * math.sin(a) * math.cos(el), 2.5 * math.sin(el)],
                width=size,
                height=size,
                fov_x_deg=45,
                id=f"c{k}",
            )
        )
    return out


def test_bound_model_round_trip_reproduces_the_gaussians():
    from texmorph_methods.semmorph3d.refine import BoundModel

    m = icosphere(2, 0.6)
    g = surface_gaussians(m, n=800)
    g.means += 0.02 * torch.randn(g.n, 3, generator=torch.Generator().manual_seed(0))
    model = BoundModel.from_gaussians(g, m)
    back = model.gaussians(torch.as_tensor(m.vertices, dtype=torch.float32))
    torch.testing.assert_close(back.means, g.means, atol=2e-6, rtol=0)
    q = g.quats / g.quats.norm(dim=1, keepdim=True)
    dots = (back.quats * q).sum(1).abs()
    assert float(dots.min()) > 1 - 1e-5  # the same rotation (up to the quaternion's sign)
    model2 = BoundModel.from_state(model.state())
    torch.testing.assert_close(model2.gaussians(torch.as_tensor(m.vertices, dtype=torch.float32)).means, back.means)


def test_refine_binding_pulls_offsets_in_keeps_the_images_and_round_trips():
    from texmorph_gaussians.fitting import PRESETS
    from texmorph_gaussians.rendering import render
    from texmorph_methods.semmorph3d.refine import BoundModel, refine_binding

    truth = icosphere(2, 0.6)
    g_true = surface_gaussians(truth, n=1500, scale=0.04)
    cams = _cameras()
    imgs = []
    with torch.no_grad():
        for c in cams:
            out = render(g_true, c, background=(0.0, 0.0, 0.0))
            a = out.alpha.clamp(0, 1)
            rgb = torch.where(a[..., None] > 1e-6, out.rgb / a[..., None].clamp_min(1e-6), torch.zeros_like(out.rgb))
            imgs.append(torch.cat([rgb.clamp(0, 1), a[..., None]], -1).numpy())
    imgs = np.stack(imgs)
    g = g_true.detach()
    g.means = g.means * 1.04  # the "fit" sits a little off the (coarse) mesh: offsets to pull in
    mesh = icosphere(1, 0.6)
    fcfg = dataclasses.replace(PRESETS["test"], resolution=40)
    before = BoundModel.from_gaussians(g, mesh).binding.offset.abs().mean()
    model, st = refine_binding(g, mesh, cams, imgs, fcfg, steps=60, offset_weight=0.05, lr_offset=2e-3)
    assert model.binding.offset.abs().mean() < 0.7 * before, (float(before), st)
    assert st["psnr_bound_after"] > st["psnr_bound_before"] - 0.5, st
    v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    gs = model.gaussians(v)
    b = model.binding
    torch.testing.assert_close(gs.means, b.positions(v))  # the refined Gaussians are their binding's
    assert set(st["offset_hist_after"]) == set(st["offset_hist_before"])
    assert sum(st["offset_hist_after"].values()) == pytest.approx(1.0, abs=1e-3)


# --- stretch_fade -----------------------------------------------------------------------------


def test_stretch_fade_keeps_unstretched_gaussians_and_fades_those_on_grown_faces():
    """A's Gaussians' opacity factor: 1 where the face grew less than ``stretch_fade`` times in area,
    0 beyond twice that, 0.5 half way (smoothstep); the config refuses it without B's Gaussians."""
    from types import SimpleNamespace

    from texmorph.errors import TexmorphError
    from texmorph_methods.semmorph3d.binding import bind
    from texmorph_methods.semmorph3d.method import SemMorph3D, _face_areas
    from texmorph_methods.semmorph3d.spec import SemMorphConfig

    # a flat strip of triangles in z = 0; stretching x by k multiplies every face's area by k
    xs = np.arange(5, dtype=np.float64)
    v0 = np.array([[x, y, 0.0] for x in xs for y in (0.0, 1.0)])
    faces = np.array(
        [[2 * i, 2 * i + 2, 2 * i + 1] for i in range(4)] + [[2 * i + 1, 2 * i + 2, 2 * i + 3] for i in range(4)]
    )
    mesh = Mesh(v0, faces)
    means = np.array([[0.5 + i, 0.4, 0.02] for i in range(4)])
    m = SemMorph3D.__new__(SemMorph3D)
    m.config = SemMorphConfig(bidirectional=True, stretch_fade=1.5)
    m.a = SimpleNamespace(binding=bind(mesh, means, "closest"))
    rest = torch.as_tensor(v0, dtype=torch.float32)
    m._rest_area_a = _face_areas(rest, m.a.binding.faces)
    assert torch.allclose(m._unstretched(rest), torch.ones(4))
    for k, want in ((1.4, 1.0), (2.25, 0.5), (3.0, 0.0), (5.0, 0.0)):
        v = rest * torch.tensor([k, 1.0, 1.0])
        assert torch.allclose(m._unstretched(v), torch.full((4,), want), atol=1e-5), k
    m.config = SemMorphConfig()
    m._rest_area_a = None  # stretch_fade = 0: no factor
    assert m._unstretched(rest) == 1.0
    with pytest.raises(TexmorphError, match="stretch_fade .* needs bidirectional=true"):
        SemMorphConfig(stretch_fade=1.5)
