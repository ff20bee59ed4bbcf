"""The fast CPU rasterizer against its dense twin, and known values."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.types import Camera
from texmorph_gaussians import Gaussians, render, rgb_to_sh
from texmorph_gaussians.model import covariance_3d, eval_sh, quat_to_rotmat
from texmorph_gaussians.rendering import camera_tensors, gaussian_colors, project_gaussians
from texmorph_gaussians.rendering.rasterize import LOW_PASS, project

from .helpers import fresh_seed, rel_err


def _random_scene(seed: int, n: int, width: int, height: int, sh_degree: int, opaque: bool = False):
    rng = np.random.default_rng(seed)
    g = Gaussians.random(n, sh_degree=sh_degree, seed=seed, radius=0.9, scale_range=(0.02, 0.25), dtype=torch.float64)
    if opaque:  # many layers of nearly opaque Gaussians: exercises the 0.99 clamp and the T cut
        g.logit_opacities += 4.0
    eye = rng.normal(size=3)
    eye = 2.2 * eye / np.linalg.norm(eye)
    cam = Camera.look_at(
        eye, target=rng.normal(scale=0.1, size=3), width=width, height=height, fov_x_deg=float(rng.uniform(35, 70))
    )
    bg = torch.as_tensor(rng.uniform(size=3))
    return g, cam, bg


def _loss_weights(seed: int, h: int, w: int) -> torch.Tensor:
    return torch.randn(h, w, 5, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def _render_and_grads(
    g: Gaussians, cam: Camera, bg: torch.Tensor, backend: str, wts: torch.Tensor, mode: str = "classic"
):
    gg = g.detach().requires_grad_()
    out = render(gg, cam, background=bg, backend=backend, rasterize_mode=mode)
    loss = (
        (out.rgb * wts[..., :3]).sum()
        + (out.alpha * wts[..., 3]).sum()
        + (out.depth * out.alpha.detach() * wts[..., 4]).sum()
    )
    loss.backward()
    return out, [t.grad for t in gg.tensors()]


@pytest.mark.parametrize(
    "case",
    [
        dict(n=40, width=32, height=24, sh_degree=0, opaque=False),
        dict(n=60, width=29, height=37, sh_degree=1, opaque=False),
        dict(n=80, width=40, height=30, sh_degree=3, opaque=True),
        dict(n=120, width=24, height=24, sh_degree=2, opaque=True),
        dict(n=60, width=32, height=24, sh_degree=1, opaque=True, mode="antialiased"),
        dict(n=40, width=24, height=30, sh_degree=0, opaque=False, mode="antialiased"),
        # 5 x 4 tiles, the last row and column partial, footprints wider than a tile
        dict(n=150, width=70, height=52, sh_degree=1, opaque=True, mode="antialiased"),
    ],
)
def test_fast_matches_reference_in_value_and_gradient(case):
    seed = fresh_seed()
    g, cam, bg = _random_scene(seed, case["n"], case["width"], case["height"], case["sh_degree"], case["opaque"])
    wts = _loss_weights(seed, case["height"], case["width"])
    mode = case.get("mode", "classic")
    fast, gf = _render_and_grads(g, cam, bg, "cpu", wts, mode)
    ref, gr = _render_and_grads(g, cam, bg, "reference", wts, mode)
    msg = f"seed={seed} (replay with GAUSSIANS_TEST_SEED={seed}), case={case}"
    assert fast.n_pairs == ref.n_pairs, msg
    assert fast.n_pairs > 0, msg
    for name in ("rgb", "alpha", "depth"):
        assert rel_err(getattr(fast, name), getattr(ref, name)) <= 1e-5, f"{name}: {msg}"
    for name, a, b in zip(Gaussians.FIELDS, gf, gr):
        assert b is not None and float(b.abs().sum()) > 0, f"no gradient for {name}: {msg}"
        assert rel_err(a, b) <= 1e-5, f"gradient of {name}: rel err {rel_err(a, b):.2e}; {msg}"


def test_thread_count_does_not_change_a_render():
    """The tiles are shared out over torch's threads; each tile and each tile-list entry is
    written by one thread and the entries are summed in list order, so 1 and 3 threads give
    the same bits, forward and backward."""
    g, cam, bg = _random_scene(fresh_seed(), 300, 83, 61, 1, opaque=True)
    g = g.to(dtype=torch.float32)
    wts = _loss_weights(7, 61, 83).float()
    before = torch.get_num_threads()
    try:
        runs = []
        for threads in (1, 3):
            torch.set_num_threads(threads)
            runs.append(_render_and_grads(g, cam, bg.float(), "cpu", wts, "antialiased"))
    finally:
        torch.set_num_threads(before)
    (a, ga), (b, gb) = runs
    assert a.n_pairs == b.n_pairs > 0
    for name in ("rgb", "alpha", "depth"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    for name, x, y in zip(Gaussians.FIELDS, ga, gb):
        assert torch.equal(x, y), f"gradient of {name}"


def test_transmittance_cut_and_clamp_are_exercised():
    """In an opaque scene some pixels stop early: fewer pairs are drawn than the footprints hold."""
    g, cam, bg = _random_scene(fresh_seed(), 150, 24, 24, 0, opaque=True)
    out = render(g, cam, backend="reference")
    from texmorph_gaussians.rendering.reference import rasterize_reference

    vm, K = camera_tensors(cam, torch.float64)
    proj = project(g.means, covariance_3d(g.quats, g.scales), vm, K, 24, 24)
    res = rasterize_reference(proj, gaussian_colors(g, cam, 0), g.opacities, bg, 24, 24)
    assert res.n_pairs < res.n_candidate_pairs
    assert float(out.alpha.max()) > 1 - 1e-3


def _single(opacity: float, scale: float, size: int = 33, dtype=torch.float64, rgb=(0.2, 0.6, 0.9)):
    cam = Camera.look_at([0.0, -3.0, 0.0], width=size, height=size, fov_x_deg=40)
    g = Gaussians.from_points(torch.zeros(1, 3, dtype=dtype), torch.tensor([rgb], dtype=dtype), scale, opacity=opacity)
    return g, cam


def test_single_isotropic_gaussian_known_values():
    o, s = 0.7, 0.05
    g, cam = _single(o, s)
    out = render(g, cam, background=(0.0, 0.0, 0.0), backend="cpu", rasterize_mode="classic")
    sigma2 = (cam.fx * s / 3.0) ** 2 + LOW_PASS  # projected variance + low-pass
    ii, jj = np.mgrid[0:33, 0:33]
    d2 = ((jj + 0.5 - 16.5) ** 2 + (ii + 0.5 - 16.5) ** 2) / sigma2
    expect = o * np.exp(-0.5 * d2)
    expect[(d2 > 9) | (expect < 1 / 255)] = 0.0
    alpha = out.alpha.numpy()
    assert alpha[16, 16] == pytest.approx(o, rel=1e-12)  # peak alpha = opacity at the centre pixel
    np.testing.assert_allclose(alpha, expect, rtol=1e-10, atol=1e-14)
    # colour is premultiplied over a black background; expected depth is the Gaussian's z
    np.testing.assert_allclose(out.rgb.numpy()[16, 16], o * np.array([0.2, 0.6, 0.9]), rtol=1e-10)
    assert float(out.depth[16, 16]) == pytest.approx(3.0, rel=1e-12)


def _thin_disc(opacity: float, thickness: float, tilt_deg: float, size: int = 41):
    """One flat Gaussian (0.15 x 0.15 x ``thickness``) tilted ``tilt_deg`` from facing the camera."""
    g, cam = _single(opacity, 0.15, size)
    g.log_scales.data[:] = torch.log(torch.tensor([0.15, 0.15, thickness], dtype=torch.float64))
    h = np.radians(90.0 - tilt_deg) / 2  # rotate about x: the disc's normal (z) turns towards the camera (-y)
    g.quats.data[:] = torch.tensor([np.cos(h), np.sin(h), 0.0, 0.0], dtype=torch.float64)
    return g, cam


@pytest.mark.parametrize("tilt_deg", [0.0, 80.0, 89.5])
def test_antialiased_keeps_a_thin_footprint_s_weight(tilt_deg):
    """Mip-Splatting's 2D filter: opacity x sqrt(det S / det(S + 0.3 I)) keeps the integral of
    alpha over the image at o 2 pi sqrt(det S) (S: the footprint without the low-pass), where
    classic grows it to o 2 pi sqrt(det(S + 0.3 I)); both agree on a footprint wider than a pixel."""
    o = 0.9
    g, cam = _thin_disc(o, 1e-4, tilt_deg)
    p = project_gaussians(g, cam)
    a, b, c = (float(x) for x in p.cov2d[0])
    det, det_raw = a * c - b * b, (a - LOW_PASS) * (c - LOW_PASS) - b * b
    comp = float(p.compensation[0])
    assert comp == pytest.approx(np.sqrt(det_raw / det), rel=1e-10)

    def integral(o_eff):  # continuous integral of the drawn alpha: the ellipse d^2 <= t is drawn
        t = min(9.0, 2 * np.log(255 * o_eff))
        return o_eff * 2 * np.pi * np.sqrt(det) * (1 - np.exp(-t / 2))

    sums = {
        m: float(render(g, cam, background=(0.0, 0.0, 0.0), backend="cpu", rasterize_mode=m).alpha.sum())
        for m in ("classic", "antialiased")
    }
    assert sums["classic"] == pytest.approx(integral(o), rel=0.02)
    assert sums["antialiased"] == pytest.approx(integral(o * comp), rel=0.05)  # a small ellipse: coarser sum
    if tilt_deg == 0.0:  # facing the camera (sigma ~ 2.8 px): the filter changes little
        assert sums["antialiased"] == pytest.approx(sums["classic"], rel=0.05)
    else:  # towards edge-on, classic draws far more alpha than the disc's true (projected) area
        assert sums["classic"] > (1.3 if tilt_deg < 89 else 5.0) * sums["antialiased"]


def test_alpha_is_clamped_at_099():
    g, cam = _single(0.999, 0.05)
    out = render(g, cam, background=(1.0, 1.0, 1.0), backend="cpu", rasterize_mode="classic")
    assert float(out.alpha.max()) == pytest.approx(0.99, abs=1e-12)


def test_compositing_order_follows_depth():
    cam = Camera.look_at([0.0, -3.0, 0.0], width=21, height=21, fov_x_deg=40)
    means = torch.tensor([[0.0, 0.5, 0.0], [0.0, -0.5, 0.0]], dtype=torch.float64)  # far (blue), near (red)
    cols = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
    bg = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    g = Gaussians.from_points(means, cols, 0.08, opacity=0.6)
    for perm in ([0, 1], [1, 0]):  # the order in the container does not matter
        out = render(g.index(torch.tensor(perm)), cam, background=bg, backend="cpu", rasterize_mode="classic")
        a_near, a_far = 0.6, 0.6  # both centred on pixel (10, 10); classic: peak alpha = opacity
        expect = a_near * cols[1] + (1 - a_near) * a_far * cols[0] + (1 - a_near) * (1 - a_far) * bg
        np.testing.assert_allclose(out.rgb[10, 10].numpy(), expect.numpy(), rtol=1e-10)
        assert float(out.alpha[10, 10]) == pytest.approx(1 - 0.4 * 0.4, rel=1e-12)
        z = (a_near * 2.5 + (1 - a_near) * a_far * 3.5) / (1 - 0.16)
        assert float(out.depth[10, 10]) == pytest.approx(z, rel=1e-12)


def test_background_where_nothing_is_drawn():
    g, cam = _single(0.5, 0.05)
    behind = Gaussians.from_points(
        torch.tensor([[0.0, -4.0, 0.0]], dtype=torch.float64),
        torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64),
        0.05,
    )
    for scene in (behind, g.index(torch.tensor([], dtype=torch.long))):
        out = render(scene, cam, background=(0.25, 0.5, 0.75), backend="cpu")
        assert float(out.alpha.abs().max()) == 0.0
        np.testing.assert_array_equal(out.rgb.numpy(), np.broadcast_to([0.25, 0.5, 0.75], (33, 33, 3)))
        assert out.n_pairs == 0


def test_sh_degree0_colour_and_basis():
    rgb = torch.tensor([[0.1, 0.5, 0.95], [0.0, 1.0, 0.3]], dtype=torch.float64)
    g = Gaussians.from_points(
        torch.tensor([[0.1, 0.2, 0.0], [0.0, 0.0, 0.3]], dtype=torch.float64), rgb, 0.05, sh_degree=2
    )
    cam = Camera.look_at([2.0, 1.0, 0.5], width=16, height=16, fov_x_deg=45)
    np.testing.assert_allclose(gaussian_colors(g, cam, 2).numpy(), rgb.numpy(), atol=1e-12)  # higher = 0
    # degree 1 by hand: C0 k0 - C1 y k1 + C1 z k2 - C1 x k3, then +0.5 and clamp at 0
    sh = torch.zeros(1, 4, 3, dtype=torch.float64)
    sh[0, 1:, 0] = torch.tensor([1.0, 2.0, 3.0])
    d = torch.tensor([[0.6, 0.0, 0.8]], dtype=torch.float64)
    c1 = 0.4886025119029199
    assert float(eval_sh(1, sh, d)[0, 0]) == pytest.approx(c1 * (2.0 * 0.8 - 3.0 * 0.6), rel=1e-12)
    dark = Gaussians.from_points(
        torch.zeros(1, 3, dtype=torch.float64), torch.tensor([[0.5, 0.5, 0.5]], dtype=torch.float64), 0.05
    )
    dark.sh[0, 0, 0] = rgb_to_sh(torch.tensor(-0.4))
    assert float(gaussian_colors(dark, cam, 0)[0, 0]) == 0.0  # clamped at 0


def test_projection_matches_autograd_jacobian():
    """cov2d = J Sigma J^T + 0.3 I with J the Jacobian of the pinhole map at the mean."""
    g = Gaussians.random(5, seed=3, radius=0.3, scale_range=(0.05, 0.2), dtype=torch.float64)
    cam = Camera.look_at([0.3, -2.5, 0.4], width=40, height=30, fov_x_deg=50)
    p = project_gaussians(g, cam)
    vm, K = camera_tensors(cam, torch.float64)
    cov = covariance_3d(g.quats, g.scales)

    def pix(x):  # world point -> pixel
        pc = vm[:3, :3] @ x + vm[:3, 3]
        return torch.stack([K[0, 0] * pc[0] / pc[2] + K[0, 2], K[1, 1] * pc[1] / pc[2] + K[1, 2]])

    for i in range(g.n):
        J = torch.autograd.functional.jacobian(pix, g.means[i])
        c2 = J @ cov[i] @ J.T + LOW_PASS * torch.eye(2, dtype=torch.float64)
        np.testing.assert_allclose(p.cov2d[i].numpy(), [c2[0, 0], c2[0, 1], c2[1, 1]], rtol=1e-10)
        np.testing.assert_allclose(p.means2d[i].numpy(), pix(g.means[i]).numpy(), rtol=1e-12)
        inv = torch.linalg.inv(c2)
        np.testing.assert_allclose(p.conics[i].numpy(), [inv[0, 0], inv[0, 1], inv[1, 1]], rtol=1e-10)
    assert bool(p.valid.all())


def test_factored_projection_matches_the_covariance_path():
    """render projects from (rotation, scales) without forming Sigma; the same 2D
    covariances, conics and compensations as from covariance_3d, values and gradients."""
    g, cam, _ = _random_scene(fresh_seed(), 300, 64, 48, 0)
    vm, K = camera_tensors(cam, torch.float64)
    outs = []
    for factored in (False, True):
        gg = g.detach().requires_grad_()
        cov = None if factored else covariance_3d(gg.quats, gg.scales)
        p = project(
            gg.means,
            cov,
            vm,
            K,
            cam.width,
            cam.height,
            factors=(quat_to_rotmat(gg.quats), gg.scales) if factored else None,
        )
        w = torch.linspace(-1, 1, 300, dtype=torch.float64)[:, None]
        ((p.cov2d * w).sum() + (p.conics * w).sum() + (p.compensation * w[:, 0]).sum()).backward()
        outs.append((p, [gg.means.grad, gg.quats.grad, gg.log_scales.grad]))
    (a, ga), (b, gb) = outs
    assert torch.equal(a.valid, b.valid) and bool(a.valid.any())
    for name in ("cov2d", "conics", "compensation", "means2d", "depths"):
        np.testing.assert_allclose(
            getattr(b, name).detach().numpy(), getattr(a, name).detach().numpy(), rtol=1e-10, atol=1e-12, err_msg=name
        )
    for x, y in zip(ga, gb):
        np.testing.assert_allclose(y.numpy(), x.numpy(), rtol=1e-8, atol=1e-10)


def _gsplat_torch_impl(name: str, what: str):
    """``gsplat.cuda._torch_impl.<name>`` (pure torch, runs on a CPU), or skip saying why."""
    gsplat = pytest.importorskip(
        "gsplat", reason=f"gsplat is not installed (optional extra): cannot compare with its pure-torch {what}"
    )
    try:
        from gsplat.cuda import _torch_impl

        return getattr(_torch_impl, name)
    except (ImportError, AttributeError) as e:
        pytest.skip(f"gsplat {getattr(gsplat, '__version__', '?')} has no gsplat.cuda._torch_impl.{name} ({e})")


def test_projection_matches_gsplat_torch_impl():
    _fully_fused_projection = _gsplat_torch_impl("_fully_fused_projection", "projection")
    g = Gaussians.random(200, seed=fresh_seed(), radius=0.8, dtype=torch.float32)
    cam = Camera.look_at([2.0, -1.5, 0.7], width=64, height=48, fov_x_deg=50)
    vm, K = camera_tensors(cam, torch.float32)
    cov = covariance_3d(g.quats, g.scales)
    res = _fully_fused_projection(
        g.means, cov, vm[None], K[None], cam.width, cam.height, eps2d=LOW_PASS, calc_compensations=True
    )
    radii, means2d, depths, conics, comp = res[0][0], res[1][0], res[2][0], res[3][0], res[4][0]
    ours = project(g.means, cov, vm, K, cam.width, cam.height)
    ok = (radii > 0).all(-1) if radii.ndim == 2 else radii > 0
    assert int(ok.sum()) > 0
    np.testing.assert_allclose(ours.means2d[ok].numpy(), means2d[ok].numpy(), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(ours.depths[ok].numpy(), depths[ok].numpy(), rtol=1e-5)
    np.testing.assert_allclose(ours.conics[ok].numpy(), conics[ok].numpy(), rtol=1e-3, atol=1e-6)
    # rasterize_mode="antialiased": the opacity factor sqrt(det(S) / det(S + eps2d I))
    np.testing.assert_allclose(ours.compensation[ok].numpy(), comp[ok].numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_sh_matches_gsplat_torch_impl(degree):
    _spherical_harmonics = _gsplat_torch_impl("_spherical_harmonics", "spherical harmonics")
    gen = torch.Generator().manual_seed(fresh_seed())
    sh = torch.randn(300, 16, 3, generator=gen, dtype=torch.float64)
    dirs = torch.randn(300, 3, generator=gen, dtype=torch.float64)
    dirs = dirs / dirs.norm(dim=1, keepdim=True)
    ours = eval_sh(degree, sh[:, : (degree + 1) ** 2], dirs)
    theirs = _spherical_harmonics(degree, dirs, sh)
    np.testing.assert_allclose(ours.numpy(), theirs.numpy(), rtol=1e-10, atol=1e-12)


def test_errors_say_what_was_wrong():
    with pytest.raises(TexmorphError, match=r"means \[N, 3\].*got means \[4, 2\]"):
        Gaussians(torch.zeros(4, 2), torch.zeros(4, 4), torch.zeros(4, 3), torch.zeros(4), torch.zeros(4, 1, 3))
    g, cam = _single(0.5, 0.05)
    with pytest.raises(TexmorphError, match="sh_degree=2 but the Gaussians store degree 0"):
        render(g, cam, sh_degree=2)
    with pytest.raises(TexmorphError, match="Unknown render backend 'vulkan'"):
        render(g, cam, backend="vulkan")
    with pytest.raises(TexmorphError, match="Unknown rasterize_mode 'mip'. Available: classic, antialiased"):
        render(g, cam, rasterize_mode="mip")
    with pytest.raises(TexmorphError, match="exceeds max_pairs=10"):
        render(g, cam, backend="cpu", max_pairs=10)
    with pytest.raises(TexmorphError, match="background must be 3 values"):
        render(g, cam, background=(1.0, 1.0))


def test_float32_close_to_float64():
    g, cam, bg = _random_scene(fresh_seed(), 200, 48, 40, 1, opaque=True)
    a = render(g, cam, background=bg, backend="cpu")
    b = render(g.to(dtype=torch.float32), cam, background=bg.float(), backend="cpu")
    assert rel_err(b.rgb, a.rgb) < 1e-4


def test_cpu_import_does_not_load_gsplat():
    code = (
        "import sys, torch; from texmorph.types import Camera;"
        "from texmorph_gaussians import Gaussians, render;"
        "out = render(Gaussians.random(10), Camera.look_at([2.7, 0, 0], width=8, height=8, fov_x_deg=45));"
        "assert (out.backend == 'cpu') == (not torch.cuda.is_available()), out.backend;"
        "print('gsplat' in sys.modules)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    if not __import__("torch").cuda.is_available():
        assert res.stdout.strip() == "False"
