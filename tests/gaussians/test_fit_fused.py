"""The compiled parts of a fit's step against their PyTorch twins, and the thread policy of a fit."""

from __future__ import annotations


import pytest
import torch

from texmorph_gaussians import Gaussians
from texmorph_gaussians.errors import GaussianError
from texmorph_gaussians.fitting import GaussianAdam, fused_ssim, ssim, trainable
from texmorph_gaussians.threads import kernel_threads, serial_torch_ops


@pytest.mark.parametrize("shape", [(24, 20, 3), (7, 9, 1), (128, 128, 3)])
def test_fused_ssim_is_the_twins_value_and_gradient(shape):
    gen = torch.Generator().manual_seed(sum(shape))
    b = torch.rand(shape, generator=gen)
    a = (b + 0.2 * torch.randn(shape, generator=gen)).clamp(0, 1).requires_grad_(True)
    want = ssim(a, b)
    (g_want,) = torch.autograd.grad(3.0 * want, a)
    got = fused_ssim(a, b)
    (g_got,) = torch.autograd.grad(3.0 * got, a)
    want, got = want.detach(), got.detach()
    assert got.dtype == torch.float32 and got.shape == ()
    assert abs(float(got) - float(want)) < 1e-6
    # the twin in float32; the fused one in float64: they agree to float32 rounding of the gradient's scale
    assert torch.allclose(g_got, g_want, rtol=1e-4, atol=1e-5 * float(g_want.abs().max()))
    assert 0.0 < float(got) < 1.0  # a real test: the images are alike, not the same


def test_fused_ssim_gradient_is_exact_in_float64():
    gen = torch.Generator().manual_seed(0)
    b = torch.rand(9, 13, 2, generator=gen, dtype=torch.float64)
    a = torch.rand(9, 13, 2, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: fused_ssim(x, b), (a,), eps=1e-6, atol=1e-7)


def test_fused_ssim_of_an_image_with_itself_is_one():
    a = torch.rand(16, 16, 3, generator=torch.Generator().manual_seed(1))
    assert abs(float(fused_ssim(a, a)) - 1.0) < 1e-6


def test_fused_ssim_says_what_is_wrong():
    a = torch.rand(8, 8, 3)
    with pytest.raises(GaussianError, match=r"same shape, got \[8, 8, 3\] and \[8, 7, 3\]"):
        fused_ssim(a, torch.rand(8, 7, 3))
    with pytest.raises(GaussianError, match="first image only"):
        fused_ssim(a, torch.rand(8, 8, 3, requires_grad=True))


def _set_grads(g: Gaussians, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    for t in g.tensors():
        t.grad = torch.randn(t.shape, generator=gen)


def test_the_compiled_adam_step_is_its_twins():
    lrs = {
        "means": 1.6e-3,
        "quats": 1e-3,
        "log_scales": 5e-3,
        "logit_opacities": 5e-2,
        "sh": torch.tensor([2.5e-3, 1e-4, 2e-4, 3e-4]).reshape(1, 4, 1),  # a rate per SH coefficient
    }
    start = Gaussians.random(300, seed=0, sh_degree=1)
    fused, ref = trainable(start), trainable(start)
    a_f, a_r = GaussianAdam(fused, dict(lrs)), GaussianAdam(ref, dict(lrs))
    for step in range(4):
        _set_grads(fused, step)
        _set_grads(ref, step)
        a_f.step(fused)
        a_r.step_reference(ref)
        assert all(t.grad is None for t in (*fused.tensors(), *ref.tensors()))
        for name, t_f, t_r in zip(Gaussians.FIELDS, fused.tensors(), ref.tensors()):
            assert torch.allclose(t_f, t_r, rtol=1e-6, atol=1e-6), name  # float32 rounding apart
    for k in Gaussians.FIELDS:
        assert torch.allclose(a_f.m[k], a_r.m[k], rtol=1e-6, atol=1e-7)
        assert torch.allclose(a_f.v[k], a_r.v[k], rtol=1e-6, atol=1e-8)
    # a real update, with each SH coefficient's own rate: the base colour moved most
    moved = (fused.sh.detach() - start.sh).abs().mean((0, 2))
    assert moved[0] > 5 * moved[1] > 0


def test_serial_torch_ops_holds_the_kernels_count_and_restores():
    n = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with serial_torch_ops():
            assert torch.get_num_threads() == 1 and kernel_threads() == 2
            with serial_torch_ops():  # nested: still the outer count for the kernels
                assert torch.get_num_threads() == 1 and kernel_threads() == 2
            assert kernel_threads() == 2
        assert torch.get_num_threads() == 2 and kernel_threads() == 2
        with pytest.raises(RuntimeError), serial_torch_ops():
            raise RuntimeError("restored on the way out too")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(n)


def test_a_fits_steps_run_torch_serially_and_the_kernels_at_torchs_count(tmp_path):
    from texmorph.types import Capture
    from texmorph_gaussians.fitting import fit

    from .helpers import write_tiny_capture
    from .test_fit import TINY

    cap = Capture.load(write_tiny_capture(tmp_path / "object"))
    seen: set[tuple[int, int]] = set()
    n = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        g = fit(cap, TINY, progress=False, callback=lambda *_: seen.add((torch.get_num_threads(), kernel_threads())))
        assert seen == {(1, 2)}
        assert torch.get_num_threads() == 2 and kernel_threads() == 2  # restored after the fit
        # and the result is the fit's at one thread: the steps' torch operations ran at one either way
        torch.set_num_threads(1)
        again = fit(cap, TINY, progress=False)
        assert all(torch.equal(x, y) for x, y in zip(g.tensors(), again.tensors()))
    finally:
        torch.set_num_threads(n)


def test_fit_endpoints_fits_two_new_objects_side_by_side_to_the_same_bits(tmp_path):
    import threading

    from texmorph.types import Capture
    from texmorph_gaussians.fitting import fit, fit_endpoints

    from .helpers import write_tiny_capture
    from .test_fit import TINY

    caps = [Capture.load(write_tiny_capture(tmp_path / f"object{s}", seed=s)) for s in (0, 1)]
    where: dict[str, set[tuple[str, int, int]]] = {"fit_a": set(), "fit_b": set()}

    def told(done, total, msg):
        name = msg.split(":")[0]
        if name in where and "step" in msg:
            where[name].add((threading.current_thread().name.split("_")[0], torch.get_num_threads(), kernel_threads()))

    n = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        ends = fit_endpoints(caps[0], caps[1], TINY, tmp_path / "cache", told)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(n)
    # each fit in a thread of its own, torch and its kernels at one thread there
    assert where == {"fit_a": {("texmorph-fit", 1, 1)}, "fit_b": {("texmorph-fit", 1, 1)}}
    for g, cap in zip(ends.gaussians, caps):
        alone = fit(cap, TINY, progress=False)  # in this thread, one after the other
        assert all(torch.equal(x, y) for x, y in zip(g.tensors(), alone.tensors()))
    again = fit_endpoints(caps[0], caps[1], TINY, tmp_path / "cache", lambda *_: None)  # both cached now
    assert all(torch.equal(x, y) for x, y in zip(again.gaussians[1].tensors(), ends.gaussians[1].tensors()))
