"""Density control (strategy.DensityStrategy) on six hand-made Gaussians: which are cloned,
split and pruned, the cap, the schedule, the opacity reset and the optimiser's moments."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.types import Camera
from texmorph_gaussians import Gaussians
from texmorph_gaussians.fitting.optim import GaussianAdam, trainable
from texmorph_gaussians.fitting.strategy import DensityStrategy

CAM = Camera(4, 2, 1.0, 1.0, 2.0, 1.0, np.eye(4))  # NDC gradient = pixel gradient * (2, 1)


def _six() -> Gaussians:
    """0 small, 1 large, 2 small, 3 transparent, 4 too large, 5 small (all at opacity 0.5 but 3)."""
    n = 6
    scales = torch.tensor([0.01, 0.2, 0.01, 0.01, 0.8, 0.01])
    ops = torch.tensor([0.5, 0.5, 0.5, 0.01, 0.5, 0.5])
    quats = torch.zeros(n, 4)
    quats[:, 0] = 1
    means = torch.arange(n * 3, dtype=torch.float32).reshape(n, 3) / 10
    return trainable(
        Gaussians(
            means,
            quats,
            scales.log()[:, None].repeat(1, 3).contiguous(),
            torch.log(ops / (1 - ops)),
            torch.zeros(n, 1, 3),
        )
    )


def _strategy(**kw) -> DensityStrategy:
    args = dict(
        grad_threshold=1.0,
        percent_dense=0.05,
        max_gaussians=8,
        prune_opacity=0.1,
        prune_scale=0.5,
        densify_from=2,
        densify_until=10,
        densify_every=2,
        opacity_reset_every=0,
    )
    args.update(kw)
    return DensityStrategy(**args)


def _view(ndc_grads: list[float], visible: list[int]) -> SimpleNamespace:
    """A render's output as the strategy reads it: ``means2d`` with a gradient (pixels) and ``visible``."""
    m = torch.zeros(6, 2, requires_grad=True)
    m.grad = torch.tensor([[g / 2, 0.0] for g in ndc_grads])
    vis = torch.zeros(6, dtype=torch.bool)
    vis[visible] = True
    return SimpleNamespace(means2d=m, visible=vis)


def _accumulated(s: DensityStrategy) -> DensityStrategy:
    s.reset_state(6)
    s.step_post_backward(_view([2.0, 3.0, 0.5, 0.0, 0.0, 1.2], [0, 1, 2, 3, 4, 5]), CAM)
    s.step_post_backward(_view([1.0, 0.0, 0.3, 0.0, 0.0, 0.0], [0, 2]), CAM)  # views that miss one don't count
    return s


def test_statistics_are_mean_ndc_gradients_over_the_views_that_see_each_gaussian():
    s = _accumulated(_strategy())
    assert torch.allclose(s.grad_acc / s.count.clamp_min(1), torch.tensor([1.5, 3.0, 0.4, 0.0, 0.0, 1.2]))
    assert s.count.tolist() == [2, 1, 2, 1, 1, 1]
    s.step_post_backward(SimpleNamespace(means2d=torch.zeros(6, 2), visible=torch.ones(6, dtype=torch.bool)), CAM)
    assert s.count.tolist() == [2, 1, 2, 1, 1, 1]  # no gradient (nothing to learn from): nothing added


def test_densify_and_prune_clones_splits_and_prunes_the_expected_gaussians():
    g = _six()
    adam = GaussianAdam(g, {})
    for k in Gaussians.FIELDS:
        adam.m[k].fill_(1.0)
    s = _accumulated(_strategy())
    g2, stats = s.densify_and_prune(g, adam, torch.Generator().manual_seed(0))
    # candidates 0 (1.5), 1 (3.0), 5 (1.2); the cap (8 = 6 + 2) keeps the two largest: 1 (split) and 0 (clone);
    # 3 (transparent) and 4 (too large) are pruned
    assert stats == {"cloned": 1, "split": 1, "pruned": 2, "n": 6}
    assert g2.n == 6 and all(t.is_leaf and t.requires_grad for t in g2.tensors())
    assert torch.equal(g2.means[:4], g.means[[0, 2, 5, 0]].detach())  # kept, then the clone of 0
    assert torch.allclose(g2.scales[4:], torch.full((2, 3), 0.2 / 1.6))  # 1's two samples, scales / 1.6
    assert not torch.equal(g2.means[4], g2.means[5])
    assert adam.m["means"][:, 0].tolist() == [1, 1, 1, 0, 0, 0]  # new Gaussians start with zero moments
    assert all(adam.m[k].shape[0] == adam.v[k].shape[0] == 6 for k in Gaussians.FIELDS)
    assert s.grad_acc.tolist() == [0.0] * 6 and s.count.tolist() == [0.0] * 6  # statistics restart
    # without the cap, 5 is cloned as well
    s = _accumulated(_strategy(max_gaussians=100))
    _, stats = s.densify_and_prune(_six(), GaussianAdam(_six(), {}), torch.Generator().manual_seed(0))
    assert stats == {"cloned": 2, "split": 1, "pruned": 2, "n": 7}


def test_never_prunes_everything_and_checks_its_statistics():
    g = _six()
    s = _strategy(prune_opacity=0.99)
    s.reset_state(6)
    g2, stats = s.densify_and_prune(g, GaussianAdam(g, {}), torch.Generator().manual_seed(0))
    assert stats == {"cloned": 0, "split": 0, "pruned": 5, "n": 1} and g2.n == 1
    s.reset_state(4)
    with pytest.raises(TexmorphError, match=r"statistics for \[4\] Gaussians, got 6 \(call reset_state"):
        s.densify_and_prune(g, GaussianAdam(g, {}), torch.Generator())
    with pytest.raises(TexmorphError, match=r"missing \['count'\]; has \['grad_acc'\]"):
        s.load_state_dict({"grad_acc": torch.zeros(6)})


def test_schedule_and_opacity_reset():
    s = _accumulated(_strategy(opacity_reset_every=3))
    g = _six()
    adam = GaussianAdam(g, {})
    adam.m["logit_opacities"].fill_(1.0)
    gen = torch.Generator().manual_seed(0)
    g1, stats = s.step_post_optimizer(g, adam, 1, gen)  # before densify_from, no reset step
    assert g1 is g and stats == {}
    g1, stats = s.step_post_optimizer(g, adam, 3, gen)  # an opacity reset, no densification (odd step)
    assert g1 is g and stats == {} and float(g.opacities.detach().max()) <= 0.01 + 1e-7
    assert float(adam.m["logit_opacities"].abs().max()) == 0
    g1, stats = s.step_post_optimizer(g, adam, 4, gen)  # densification (every opacity is now below 0.1)
    assert stats["n"] == 1 and g1.n == 1
    state = s.state_dict()
    assert set(state) == {"grad_acc", "count"} and state["count"].shape == (1,)
    g2, stats = s.step_post_optimizer(g1, adam, 10, gen)  # densify_until is exclusive
    assert g2 is g1 and stats == {}


def test_from_config_reads_the_fields_of_the_same_names():
    from texmorph_gaussians.fitting import PRESETS

    cfg = PRESETS["default"].densify
    s = DensityStrategy.from_config(cfg)
    names = [f.name for f in dataclasses.fields(cfg)]
    assert len(names) == 9  # every DensifyConfig field reaches the strategy
    for name in names:
        assert getattr(s, name) == getattr(cfg, name), name
