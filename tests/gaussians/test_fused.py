"""The compiled projection (:mod:`.fused`) against its PyTorch twin (``project`` with
factors), in value and gradient, including culled, off-screen (clamped) and degenerate
Gaussians; and a finite-difference check of its hand-written backward."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.types import Camera
from texmorph_gaussians import Gaussians
from texmorph_gaussians.model import quat_to_rotmat
from texmorph_gaussians.rendering import camera_tensors
from texmorph_gaussians.rendering.fused import _camera_consts, _ProjectFused, project_fused
from texmorph_gaussians.rendering.rasterize import LOW_PASS, NEAR_PLANE, project

from .helpers import fresh_seed

OUTPUTS = ("means2d", "conics", "depths", "compensation")


def _scene(seed: int, n: int, dtype: torch.dtype):
    """Gaussians around the origin, a few behind the camera, a few far off-screen (the x/z,
    y/z clamp), quaternions of any length, some needle-thin (compensation far below 1)."""
    rng = np.random.default_rng(seed)
    g = Gaussians.random(n, seed=seed, radius=0.9, scale_range=(0.002, 0.2), dtype=dtype)
    with torch.no_grad():
        g.quats.mul_(torch.as_tensor(rng.uniform(0.3, 3.0, size=(n, 1)), dtype=dtype))
        g.means[:5] = torch.as_tensor(rng.normal(size=(5, 3)) * 0.3 + [4.0, 0.0, 0.0], dtype=dtype)  # behind
        g.means[5:10] = torch.as_tensor(rng.normal(size=(5, 3)) * 0.2 + [0.0, 3.0, 0.5], dtype=dtype)  # off-screen
        g.log_scales[10:15, 0] = np.log(1e-4)  # needles
    cam = Camera.look_at([2.6, 0.3, 0.8], width=48, height=40, fov_x_deg=50)
    return g, cam


def _weights(seed: int, n: int, dtype: torch.dtype) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return {
        "means2d": torch.randn(n, 2, generator=gen, dtype=dtype),
        "conics": torch.randn(n, 3, generator=gen, dtype=dtype),
        "depths": torch.randn(n, generator=gen, dtype=dtype),
        "compensation": torch.randn(n, generator=gen, dtype=dtype),
    }


def _project_both(g: Gaussians, cam: Camera, w: dict[str, torch.Tensor], fused: bool):
    gg = g.detach().requires_grad_()
    vm, K = camera_tensors(cam, g.dtype)
    if fused:
        p = project_fused(gg.means, gg.quats, gg.scales, vm, K, cam.width, cam.height)
    else:
        p = project(gg.means, None, vm, K, cam.width, cam.height, factors=(quat_to_rotmat(gg.quats), gg.scales))
    sum((getattr(p, k) * w[k]).sum() for k in OUTPUTS).backward()
    return p, [gg.means.grad, gg.quats.grad, gg.log_scales.grad]


@pytest.mark.parametrize("dtype,rtol", [(torch.float64, 1e-9), (torch.float32, 2e-5)])
def test_fused_projection_matches_the_pytorch_twin(dtype, rtol):
    seed = fresh_seed()
    g, cam = _scene(seed, 400, dtype)
    w = _weights(seed, g.n, dtype)
    # the reference is the twin in float64 on the same inputs: in float32 the twin itself loses
    # digits to cancellation on needle Gaussians (compensation off by 1 % at 4e-3), while the fused
    # pass computes in float64 and rounds once
    ref_g = g.to(torch.float64) if dtype != torch.float64 else g
    a, ga = _project_both(ref_g, cam, {k: v.double() for k, v in w.items()}, False)
    b, gb = _project_both(g, cam, w, True)
    assert torch.equal(a.valid, b.valid), f"seed {seed}: validity differs"
    assert not bool(a.valid[:5].any()) and bool(a.valid[15:].all()), f"seed {seed}: the scene lost its cases"
    for name in OUTPUTS + ("cov2d",):
        x, y = getattr(a, name).detach().double(), getattr(b, name).detach().double()
        scale = float(x.abs().max())
        np.testing.assert_allclose(y.numpy(), x.numpy(), rtol=rtol, atol=rtol * scale, err_msg=f"seed {seed}: {name}")
    for name, x, y in zip(("means", "quats", "log_scales"), ga, gb):
        x, y = x.double(), y.double()
        np.testing.assert_allclose(
            y.numpy(),
            x.numpy(),
            rtol=10 * rtol,
            atol=10 * rtol * float(x.abs().max()),
            err_msg=f"seed {seed}: d/d{name}",
        )


def test_fused_backward_passes_gradcheck():
    """The hand-written backward against finite differences (float64), every output at once."""
    seed = fresh_seed()
    g, cam = _scene(seed, 24, torch.float64)
    vm, K = camera_tensors(cam, torch.float64)
    V, consts = _camera_consts(vm, K, cam.width, cam.height)

    def f(means, quats, scales):
        return _ProjectFused.apply(means, quats, scales, V, consts, NEAR_PLANE, LOW_PASS)[:4]

    inputs = tuple(t.detach().clone().requires_grad_() for t in (g.means, g.quats, g.scales))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-7, atol=1e-6, rtol=1e-5), f"seed {seed}"


def test_fused_projection_rejects_bad_shapes():
    g, cam = _scene(0, 20, torch.float32)
    vm, K = camera_tensors(cam)
    with pytest.raises(TexmorphError, match=r"quats \[N, 4\].*\[20, 3\]"):
        project_fused(g.means, g.quats[:, :3], g.scales, vm, K, cam.width, cam.height)
    with pytest.raises(TexmorphError, match=r"viewmat must be \[4, 4\]"):
        project_fused(g.means, g.quats, g.scales, vm[:3], K, cam.width, cam.height)
