"""A pair scores the same whichever pairs ran before it: flow-morph's flow cache (keyed by
camera id and never cleared, so pairs after the first were morphed with the first pair's
flows), the runner's fresh implementation per pair, and test-method's check that catches
any method that keeps what it computed for one pair."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from texmorph import MethodSpec
from texmorph.conformance import check_method
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph_methods.image_pair import CrossFade


@dataclass(frozen=True)
class StickyConfig:
    space: str = "srgb"


class Sticky(CrossFade):
    """The cross-fade, except that the first pair's endpoints stay (by camera id) for every
    later pair: the bug flow-morph had, in its simplest form."""

    def prepare(self, inputs, workdir, progress):
        kept = dict(getattr(self, "_kept", {}))
        super().prepare(inputs, workdir, progress)
        self._kept = {**self._ends, **kept}
        self._ends = {c: self._kept[c] for c in self._ends}


STICKY = MethodSpec(
    id="sticky",
    name="Sticky",
    version="1",
    description="keeps the first pair's endpoints",
    track="image-pair",
    implementation=f"{__name__}:Sticky",
    inputs=("endpoints",),
    config=StickyConfig,
)


def test_test_method_catches_a_method_that_keeps_a_pair_s_state(test_split):
    checks = {c.name: c for c in check_method(STICKY, test_split)}
    order = next(c for n, c in checks.items() if "do not depend on the pair prepared before" in n)
    assert order.status == "fail" and "frames differ" in order.detail, order
    fresh = {c.name: c for c in check_method(registry.method("crossfade"), test_split)}
    assert next(c for n, c in fresh.items() if "prepared before" in n).status == "pass"


def test_flow_morph_passes_the_order_check(test_split):
    checks = check_method(registry.method("flow-morph"), test_split)
    order = next(c for c in checks if "prepared before" in c.name)
    assert order.status == "pass", order


def test_flow_morph_scores_a_pair_the_same_alone_and_after_another(test_split, tmp_path):
    metrics = registry.metric_specs(["mse_ssim", "delta_e", "ei"])
    spec = registry.method("flow-morph")
    first, second = (p.id for p in test_split.pairs)
    both = evaluate(spec, test_split, tmp_path / "both", metrics, show_progress=False)
    alone = evaluate(spec, test_split, tmp_path / "alone", metrics, pairs=[second], show_progress=False)
    a, b = both.results["per_pair"][second], alone.results["per_pair"][second]
    for m in ("mse_ssim", "delta_e", "ei"):
        assert a[m] == b[m], (m, a[m], b[m])
    # and the morph at t = 0.5 of the second pair is not the first pair's
    fa = tmp_path / "both" / spec.id / test_split.id / "predictions" / second
    fb = tmp_path / "alone" / spec.id / test_split.id / "predictions" / second
    for f in fa.rglob("*.png"):
        assert f.read_bytes() == (fb / f.relative_to(fa)).read_bytes(), f


def test_the_runner_builds_a_fresh_implementation_per_pair(test_split, tmp_path):
    registry.methods.add(STICKY)
    try:
        metrics = registry.metric_specs(["mse_ssim"])
        both = evaluate(STICKY, test_split, tmp_path / "both", metrics, show_progress=False)
        second = test_split.pairs[1].id
        alone = evaluate(STICKY, test_split, tmp_path / "alone", metrics, pairs=[second], show_progress=False)
        assert both.results["per_pair"][second]["mse_ssim"] == alone.results["per_pair"][second]["mse_ssim"]
    finally:
        registry.methods.remove(STICKY.id)
    assert np.isfinite(both.results["per_pair"][second]["mse_ssim"])
