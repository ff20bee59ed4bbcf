"""The documented example plugin works as documented, and the conformance harness catches bad methods."""

import sys
from pathlib import Path

import numpy as np
import pytest

from texmorph import MethodSpec
from texmorph.conformance import check_method
from texmorph.registry import registry
from texmorph.runner import evaluate

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "texmorph-nearest-view" / "src"


@pytest.fixture()
def nearest_view():
    sys.path.insert(0, str(EXAMPLE))
    from texmorph_nearest_view.spec import spec

    registry.methods.add(spec)
    yield spec
    registry.methods.remove(spec.id)
    sys.path.remove(str(EXAMPLE))


def test_example_plugin_passes_conformance_and_evaluates(nearest_view, tiny_split, tmp_path):
    checks = check_method(nearest_view, tiny_split)
    assert [c.status for c in checks if c.status == "fail"] == [], checks
    assert any("not an evaluation camera" in c.name for c in checks)
    out = evaluate(nearest_view, tiny_split, tmp_path, registry.metric_specs(["mse_ssim", "endpoint_psnr"]),
                   show_progress=False)
    assert not out.failed and out.results["track"] == "multiview"


class Jittery:
    """Non-deterministic and out of range: conformance must fail it."""

    def __init__(self, spec, config):
        self.rng = np.random.default_rng()

    def prepare(self, inputs, workdir, progress):
        pass

    def render(self, camera, t):
        return self.rng.random((camera.height, camera.width, 4)) * (1.5 if t > 0.9 else 1.0)


def test_conformance_fails_a_broken_method(tiny_split):
    spec = MethodSpec(id="jittery", name="J", version="0", description="", track="multiview",
                      implementation=f"{__name__}:Jittery")
    checks = {c.name.split(" (")[0]: c for c in check_method(spec, tiny_split)}
    frames = next(c for n, c in checks.items() if n.startswith("frames are"))
    assert frames.status == "fail" and "rendered values in" in frames.detail


class InRangeJittery:
    """Valid frames in [0, 1], but a different frame on every call: only the determinism check
    can catch it (the range check, which stops the broken method above first, passes)."""

    def __init__(self, spec, config):
        self.rng = np.random.default_rng()

    def prepare(self, inputs, workdir, progress):
        pass

    def render(self, camera, t):
        return self.rng.random((camera.height, camera.width, 4))


def test_conformance_fails_a_non_deterministic_method_with_valid_frames(tiny_split):
    spec = MethodSpec(id="in-range-jittery", name="J", version="0", description="", track="multiview",
                      implementation=f"{__name__}:InRangeJittery")
    checks = {c.name.split(" (")[0]: c for c in check_method(spec, tiny_split)}
    assert next(c for n, c in checks.items() if n.startswith("frames are")).status == "pass"
    det = checks["rendering is deterministic"]
    assert det.status == "fail" and "max difference" in det.detail
