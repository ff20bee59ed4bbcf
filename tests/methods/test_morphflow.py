"""The MorphFlow-like baseline: its transport on synthetic Gaussians whose answer is known,
its exact endpoints, its determinism, and an end-to-end run on the real `test` split
(fits shared with the SemMorph3D tests through the session's fit cache)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph_gaussians.model import SH_C0, Gaussians, rgb_to_sh
from texmorph_methods.morphflow.method import MorphFlow, dual_flows, masses, support_pick
from texmorph_methods.morphflow.spec import MORPHFLOW, MorphFlowConfig
from texmorph_testing import texmorph_cli


def _cloud(
    points: np.ndarray, rgb: tuple[float, float, float], scale: float = 0.03, opacity: float = 0.9, seed: int = 0
) -> Gaussians:
    n = len(points)
    gen = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 4, generator=gen)
    return Gaussians(
        torch.as_tensor(points, dtype=torch.float32),
        q / q.norm(dim=1, keepdim=True),
        torch.full((n, 3), math.log(scale)),
        torch.full((n,), math.log(opacity / (1 - opacity))),
        rgb_to_sh(torch.tensor(rgb).expand(n, 3)).reshape(n, 1, 3).contiguous(),
    )


def _sphere(n: int, radius: float, centre=(0.0, 0.0, 0.0), seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal((n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True) + np.asarray(centre)


def _chamfer_one_way(x: torch.Tensor, y: torch.Tensor) -> float:
    return float(torch.cdist(x.double(), y.double()).min(1).values.mean())


CFG = MorphFlowConfig(support=600, blur=0.02)


def test_transport_carries_each_cloud_onto_the_other_and_its_colours():
    # A: a red sphere of radius 0.5 at the origin; B: a blue sphere of radius 0.3 moved by +0.4 in x.
    # The flow at t = 1 must put A's Gaussians on B's sphere (and B's on A's), with B's colour
    a = _cloud(_sphere(1500, 0.5, seed=1), (0.9, 0.1, 0.1), seed=1)
    b = _cloud(_sphere(1000, 0.3, (0.4, 0.0, 0.0), seed=2), (0.1, 0.2, 0.9), seed=2)
    fwd, bwd = dual_flows(a, b, CFG)
    assert fwd.support == 600 and bwd.support == 600
    before = _chamfer_one_way(a.means, b.means)
    assert before > 0.15
    assert _chamfer_one_way(a.means + fwd.dx, b.means) < 0.15 * before
    assert _chamfer_one_way(b.means + bwd.dx, a.means) < 0.15 * before
    # the mean displacement is the shift between the centres (0.4 along x), up to the entropic blur
    np.testing.assert_allclose(fwd.dx.double().mean(0).numpy(), [0.4, 0.0, 0.0], atol=0.02)
    np.testing.assert_allclose(bwd.dx.double().mean(0).numpy(), [-0.4, 0.0, 0.0], atol=0.02)
    # colours: red -> blue, to within a few percent
    np.testing.assert_allclose(fwd.dc.double().mean(0).numpy(), [-0.8, 0.1, 0.8], atol=0.05)
    # partners: each A Gaussian's partner is the B Gaussian nearest to where it lands
    land, bm = (a.means + fwd.dx).double(), b.means.double()
    d_partner = (land - bm[fwd.partner]).norm(dim=1)
    nearest = torch.sqrt(((land[:, None] - bm[None]) ** 2).sum(-1)).min(1).values
    assert torch.all(d_partner <= nearest + 1e-5)


def test_endpoints_are_the_fits_exactly_and_the_morph_repeats():
    a = _cloud(_sphere(800, 0.5, seed=3), (0.8, 0.7, 0.1), seed=3)
    b = _cloud(_sphere(700, 0.4, (0.0, 0.2, 0.1), seed=4), (0.2, 0.6, 0.3), scale=0.05, seed=4)
    runs = []
    for _ in range(2):
        m = MorphFlow(MORPHFLOW, CFG)
        m.a, m.b, m._cache = a, b, {}
        m.fwd, m.bwd = dual_flows(a, b, CFG)
        runs.append(m)
    for t, g in ((0.0, a), (1.0, b)):
        got = runs[0].gaussians_at(t)
        for x, y in zip(got.tensors(), g.tensors()):
            assert torch.equal(x, y), t
    mid = runs[0].gaussians_at(0.5)
    assert mid.n == a.n + b.n  # both sets, half opacity each
    for x, y in zip(mid.tensors(), runs[1].gaussians_at(0.5).tensors()):
        assert torch.equal(x, y)  # deterministic: same supports, same transport
    op = mid.opacities
    np.testing.assert_allclose(op[: a.n].numpy(), 0.45, rtol=1e-5)  # smoothstep(0.5) = 0.5 of 0.9


def test_geometry_is_the_gaussians_centres_in_one_order_at_every_t(tmp_path):
    # The point clouds of geometry/<k>.ply: A's opaque Gaussians carried by t, then B's carried back by 1 - t,
    # the same Gaussians at every t, so the tear rate can follow them (and the mesh metrics do not apply).
    from texmorph.metric import PairData
    from texmorph_metrics.deformation import deformation
    import trimesh

    a = _cloud(_sphere(300, 0.5, seed=5), (0.8, 0.2, 0.2), seed=5)
    b = _cloud(_sphere(200, 0.3, (0.3, 0.0, 0.0), seed=6), (0.2, 0.2, 0.8), seed=6, opacity=0.4)
    m = MorphFlow(MORPHFLOW, CFG)
    m.a, m.b, m._cache = a, b, {}
    m.fwd, m.bwd = dual_flows(a, b, CFG)
    times = (0.0, 0.5, 1.0)
    paths = {k: tmp_path / f"{k:03d}.ply" for k in range(3)}
    for k, t in enumerate(times):
        m.export_geometry(t, paths[k])
    pts = [np.asarray(trimesh.load(paths[k], process=False).vertices) for k in range(3)]
    # B's Gaussians have opacity 0.4 < 0.5: A's 300 alone, the same count at every t
    assert [len(p) for p in pts] == [300, 300, 300]
    np.testing.assert_allclose(pts[0], a.means.double().numpy(), atol=1e-6)  # t = 0: A's centres
    np.testing.assert_allclose(pts[2], (a.means + m.fwd.dx).double().numpy(), atol=1e-6)
    out = deformation(PairData("p", [], times=times, geometry=paths))
    assert set(out) == {"tear_rate"} and 0.0 <= out["tear_rate"] < 0.5


def test_support_pick_is_mass_weighted_seeded_and_skips_faint_gaussians():
    g = _cloud(_sphere(500, 0.5, seed=5), (0.5, 0.5, 0.5))
    logit = g.logit_opacities.clone()
    logit[:100] = -10.0  # opacity 4.5e-5: below min_opacity, no mass
    g = Gaussians(g.means, g.quats, g.log_scales, logit, g.sh)
    m = masses(g, 0.05)
    assert torch.all(m[:100] == 0) and torch.all(m[100:] > 0)
    # mass: opacity x (product of the standard deviations)^(2/3) = 0.9 x 0.03^2
    np.testing.assert_allclose(m[100:].numpy(), 0.9 * 0.03**2, rtol=1e-5)
    p = support_pick(m, 50, seed=7)
    assert len(p) == 50 and torch.all(p >= 100) and torch.equal(p, support_pick(m, 50, seed=7))
    assert not torch.equal(p, support_pick(m, 50, seed=8))
    assert torch.equal(support_pick(m, 1000, seed=0), torch.arange(100, 500))
    with pytest.raises(TexmorphError, match="no Gaussian above min_opacity"):
        support_pick(torch.zeros(10, dtype=torch.float64), 5, 0)


def test_bad_config_is_refused_with_what_was_expected():
    with pytest.raises(TexmorphError, match="need 0 <= handover_start < handover_end <= 1"):
        MorphFlowConfig(handover_start=0.8, handover_end=0.2)
    with pytest.raises(TexmorphError, match="blur > 0"):
        MorphFlowConfig(blur=0.0)
    with pytest.raises(TexmorphError, match="unknown fit_preset 'huge'. Available: test, default, quality"):
        MorphFlow(MORPHFLOW, MorphFlowConfig(fit_preset="huge"))
    assert SH_C0 > 0  # (the colour conversion the tests build their clouds with)


SMALL = ["--set", "fit_preset=test", "--set", "support=1024"]


@pytest.mark.slow
def test_morphflow_on_the_test_split_end_to_end(test_split, texmorph_home, tmp_path):
    env = {"TEXMORPH_HOME": str(texmorph_home), "OMP_NUM_THREADS": "2"}
    runs = tmp_path / "runs"
    r = texmorph_cli(
        "eval", "--method", "morphflow", "--split", "test", "--out", str(runs), "--no-progress", *SMALL, env=env
    )
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((runs / "morphflow" / "test" / "results.json").read_text())
    assert not res["pairs_failed"] and set(res["per_pair"]) == {p.id for p in test_split.pairs}
    for pid, vals in res["per_pair"].items():
        # both endpoints are fits (t = 0 the fit of A, t = 1 the fit of B); in between a solid object
        assert vals["endpoint_psnr"] > 18, (pid, vals)
        assert vals["coverage_min"] > 0.5, (pid, vals)
        assert vals["ghosting"] < 0.1, (pid, vals)  # one solid object, not two half-transparent ones
        # one 3D object in every view: the SIFT matches of close views obey the epipolar geometry
        # (measured 0.12-0.13 px). On the 64 px fruit most frames have fewer than tsed's 10 matches
        # (its ground truth scores 0.83 there, docs/metrics.md), so the share is checked on plate-bowl
        assert vals["tsed_sed"] < 0.5, (pid, vals)
        if pid == "plate-bowl":
            assert vals["tsed"] >= 0.8, (pid, vals)
        rep = res["method_reports"][pid]
        assert rep["support"] == [1024, 1024] and set(rep["stages"]) >= {"fit_a", "fit_b", "transport", "rendering"}
        # its geometry over t: the Gaussians' centres, one order at every t (no faces: no mesh metrics)
        assert 0.0 <= vals["tear_rate"] < 0.5 and "arap_energy" not in vals, (pid, vals)
        assert vals["chamfer_t0"] < 0.2 and vals["chamfer_t1"] < 0.2, (pid, vals)
    r = texmorph_cli("test-method", "morphflow", "--data-dir", str(texmorph_home), *SMALL, env=env)
    assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout + r.stderr
