"""The ablations of issue 31 on small real meshes and Gaussians: the point-based morph
(`semmorph3d-no-mesh`), the nearest-vertex binding, a mesh of several pieces and its bridged
hybrid graph, and the gradient-norm ratio of each loss term."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.surface import chamfer
from texmorph_gaussians.geometry.mesh import Mesh, unique_edges, vertex_normals
from texmorph_methods.semmorph3d.graph import bridged, bridging_edges, geodesics, hybrid_graph, mesh_graph
from texmorph_methods.morphflow.method import dual_flows
from texmorph_methods.semmorph3d import train as train_mod
from texmorph_methods.semmorph3d.anchored import Anchored
from texmorph_methods.semmorph3d.parts import mesh_components, parts_mesh
from texmorph_methods.semmorph3d.points import PointPath
from texmorph_methods.semmorph3d.scaffold import Scaffold, scaffold_key
from texmorph_methods.semmorph3d.spec import PointMorphConfig, SemMorphConfig
from texmorph_methods.semmorph3d.train import grad_checkpoints, train_pair

from .helpers import box, icosphere, surface_gaussians


def _scaffold(mesh: Mesh) -> Scaffold:
    g = hybrid_graph(mesh.vertices, mesh.faces, k=6)
    return Scaffold(
        mesh.vertices, mesh.faces, vertex_normals(mesh.vertices, mesh.faces), unique_edges(mesh.faces), geodesics(g)
    )


def _two_spheres(gap: float, radius: float = 0.3, subdivisions: int = 2) -> Mesh:
    """Two icospheres side by side along x, ``gap`` apart between their surfaces."""
    s = icosphere(subdivisions, radius)
    shift = np.array([radius + gap / 2, 0.0, 0.0])
    return Mesh(
        np.concatenate([s.vertices - shift, s.vertices + shift]), np.concatenate([s.faces, s.faces + s.n_vertices])
    )


def _coloured(g, rgb):
    from texmorph_gaussians.model import Gaussians, rgb_to_sh

    sh = g.sh.clone()
    sh[:, 0] = rgb_to_sh(torch.tensor(rgb, dtype=torch.float32).expand(g.n, 3))
    return Gaussians(g.means, g.quats, g.log_scales, g.logit_opacities, sh)


# --- semmorph3d-no-mesh: the point-based morph ----------------------------------------------


def test_point_morph_starts_at_the_fit_and_lands_on_the_target():
    """Each Gaussian on its own: t = 0 is A itself, t = 1 lies on B (closer than A was by far), with
    B's colour and its partners' opacities; halfway is halfway along every Gaussian's own path."""
    a = _coloured(surface_gaussians(icosphere(3, 0.5), 1500, seed=0, opacity=0.9), (0.5, 0.5, 0.5))
    b = _coloured(surface_gaussians(box((1.2, 0.5, 0.4)), 1500, seed=1, opacity=0.6), (0.9, 0.1, 0.1))
    cfg = PointMorphConfig(support=512, blur=0.01)
    flow = dual_flows(a, b, cfg)[0]
    path = PointPath.of(a, b, flow)
    assert path.at(0.0) is a
    end = path.at(1.0)
    mb = b.means.double().numpy()
    assert chamfer(end.means.double().numpy(), mb) < 0.3 * chamfer(a.means.double().numpy(), mb)
    assert torch.allclose(end.opacities, b.opacities[flow.partner], atol=1e-5)
    rgb_end = end.sh[:, 0] * 0.28209479177387814 + 0.5
    assert float((rgb_end - torch.tensor([0.9, 0.1, 0.1])).abs().mean()) < 0.1
    mid = path.at(0.5)
    assert torch.allclose(mid.means, a.means + 0.5 * flow.dx)


def test_point_morph_config_refuses_bad_values():
    with pytest.raises(TexmorphError, match="support"):
        PointMorphConfig(support=4)
    with pytest.raises(TexmorphError, match="blur"):
        PointMorphConfig(blur=0.0)


# --- semmorph3d-nearest-vertex -----------------------------------------------------------------


def test_nearest_vertex_binding_reproduces_the_fit_and_ignores_the_faces_turn():
    """Both bindings reproduce every mean at rest; under a rotation of the mesh the face binding (Eq. 1 / 4)
    turns each Gaussian's offset with its face, the nearest-vertex one keeps it fixed in the world."""
    mesh = icosphere(2, 0.5)
    sc = _scaffold(mesh)
    g = surface_gaussians(icosphere(4, 0.52), 800, seed=2)
    v0 = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    face = Anchored.of(g, sc)
    near = Anchored.of(g, sc, nearest_vertex=True)
    assert face.binding is not None and near.binding is None
    assert torch.allclose(near.means(v0), g.means, atol=1e-6) and torch.allclose(face.means(v0), g.means, atol=1e-5)
    nn = np.linalg.norm(g.means.double().numpy()[:, None] - mesh.vertices[None], axis=2).argmin(1)
    assert np.array_equal(near.node.numpy(), nn)
    c, s = np.cos(0.8), np.sin(0.8)
    R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float32)
    turned = g.means @ R.T
    assert torch.allclose(face.means(v0 @ R.T), turned, atol=1e-5)
    err = (near.means(v0 @ R.T) - turned).norm(dim=1)
    assert float(err.max()) > 1e-3  # the offsets did not turn
    assert torch.allclose(near.means(v0 @ R.T), v0[near.node] @ R.T + near.node_offset, atol=1e-6)


def test_nearest_vertex_shares_the_scaffold_and_checks_its_fields():
    mesh, vertex = SemMorphConfig(), SemMorphConfig(anchor="vertex")
    assert (
        scaffold_key("fit", vertex) == scaffold_key("fit", mesh) != scaffold_key("fit", SemMorphConfig(anchor="points"))
    )
    SemMorphConfig(anchor="vertex", render="mesh", descriptors="spectral")  # a mesh is there: allowed
    with pytest.raises(TexmorphError, match="refine_steps"):
        SemMorphConfig(anchor="vertex", refine_steps=10)
    with pytest.raises(TexmorphError, match="render='mesh'"):
        SemMorphConfig(anchor="points", render="mesh")


# --- semmorph3d-hybrid-graph: pieces and their bridges ------------------------------------------


def test_bridging_edges_join_each_piece_by_its_closest_pair():
    m = _two_spheres(0.5)
    g = mesh_graph(m.vertices, m.faces)
    with pytest.raises(TexmorphError, match="disconnected"):
        geodesics(g)
    extra = bridging_edges(m.vertices, g)
    assert extra.shape == (1, 2)
    d = np.linalg.norm(m.vertices[: m.n_vertices // 2, None] - m.vertices[None, m.n_vertices // 2 :], axis=2)
    assert np.linalg.norm(m.vertices[extra[0, 0]] - m.vertices[extra[0, 1]]) == pytest.approx(d.min())
    joined, n = bridged(m.vertices, g)
    assert n == 1 and np.isfinite(geodesics(joined)).all()
    assert len(bridging_edges(m.vertices, joined)) == 0 and bridged(m.vertices, joined)[1] == 0


def test_knn_shortcuts_bridge_a_small_gap_only_when_not_rejected():
    """Two pieces a fraction of an edge apart: the k-NN edges cross the gap unless rejected as shortcuts
    (their mesh path is infinite), the claim `semmorph3d-hybrid-graph` tests."""
    m = _two_spheres(0.03)
    lab = mesh_components(m)
    assert lab.max() == 1
    kept = hybrid_graph(m.vertices, m.faces, k=8, reject_shortcuts=False)
    cut = hybrid_graph(m.vertices, m.faces, k=8, reject_shortcuts=True)
    between = lambda g: int((lab[g.edges[:, 0]] != lab[g.edges[:, 1]]).sum())  # noqa: E731
    assert between(kept) > 0 and between(cut) == 0
    assert np.isfinite(geodesics(kept)).all()


def test_parts_mesh_keeps_every_piece_and_the_extractors_keep_one():
    from texmorph_gaussians.geometry.extract import extract_mesh

    m = _two_spheres(0.3, radius=0.25, subdivisions=3)
    g = surface_gaussians(m, 4000, seed=3, scale=0.03)
    res = parts_mesh(g, None, n_vertices=400, resolution=48)
    lab = mesh_components(res.mesh)
    assert lab.max() == 1 and abs(np.bincount(lab)[0] - np.bincount(lab)[1]) < 0.2 * res.mesh.n_vertices
    assert 300 < res.mesh.n_vertices < 500 and res.mesh.is_watertight()
    one = extract_mesh(g, "density", 400, 48)
    assert mesh_components(one.mesh).max() == 0
    with pytest.raises(TexmorphError, match="empty"):
        parts_mesh(g, None, 100, 32, level=1e9)


# --- gradient-norm ratios -------------------------------------------------------------------------

_SMALL = dataclasses.replace(SemMorphConfig(), hidden=32, iterations=12, geo_rows=100, time_samples=2, warmup=0.25)


def test_gradient_norm_ratios_are_measured_without_changing_the_training(monkeypatch):
    a, b = _scaffold(icosphere(2, 0.6)), _scaffold(box((1.2, 0.6, 0.5)))
    t1 = train_pair(a, b, _SMALL)
    assert [r["it"] for r in t1.grad_ratios] == sorted(grad_checkpoints(12))
    assert {0, 11} <= grad_checkpoints(12) and len(grad_checkpoints(30)) == train_mod.GRAD_CHECKPOINTS + 1
    means = t1.grad_ratio_means()
    assert set(means) == {"align", "align_reverse", "arap", "geo"} and all(v >= 0 for v in means.values())
    monkeypatch.setattr(train_mod, "grad_checkpoints", lambda n: set())
    t2 = train_pair(a, b, _SMALL)
    assert not t2.grad_ratios
    assert torch.equal(t1.pi, t2.pi) and torch.equal(t1.vertices(0.4), t2.vertices(0.4))


def test_a_single_term_drives_the_whole_gradient():
    a, b = _scaffold(icosphere(2, 0.6)), _scaffold(box((1.2, 0.6, 0.5)))
    cfg = dataclasses.replace(_SMALL, iterations=5, lambda_geo=0.0, lambda_arap=0.0, align_reverse=0.0)
    traj = train_pair(a, b, cfg)
    assert set(traj.grad_ratio_means()) == {"align"}
    assert traj.grad_ratio_means()["align"] == pytest.approx(1.0, rel=1e-5)
