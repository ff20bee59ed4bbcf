"""The documented example plugins (multiview and image-pair) work as documented, and the conformance
harness catches bad methods."""

import sys
from pathlib import Path

import numpy as np
import pytest

from texmorph import MethodSpec, TexmorphError
from texmorph.conformance import check_method
from texmorph.registry import registry
from texmorph.runner import evaluate

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "texmorph-nearest-view" / "src"
IMAGE_PAIR_EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "texmorph-dissolve" / "src"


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
    out = evaluate(
        nearest_view, tiny_split, tmp_path, registry.metric_specs(["mse_ssim", "endpoint_psnr"]), show_progress=False
    )
    assert not out.failed and out.results["track"] == "multiview"


@pytest.fixture()
def dissolve():
    sys.path.insert(0, str(IMAGE_PAIR_EXAMPLE))
    from texmorph_dissolve.spec import spec

    registry.methods.add(spec)
    yield spec
    registry.methods.remove(spec.id)
    sys.path.remove(str(IMAGE_PAIR_EXAMPLE))


def test_image_pair_example_plugin_passes_conformance_and_evaluates(dissolve, tiny_split, tmp_path):
    checks = check_method(dissolve, tiny_split)
    assert [c for c in checks if c.status == "fail"] == [], checks
    out = evaluate(
        dissolve,
        tiny_split,
        tmp_path,
        registry.metric_specs(["mse_ssim", "endpoint_psnr", "coverage"]),
        {"softness": "0.3"},
        show_progress=False,
    )
    assert not out.failed and out.results["track"] == "image-pair"
    assert out.results["method"]["config"] == {"seed": 0, "softness": 0.3}
    assert out.results["aggregate"]["endpoint_psnr"] == pytest.approx(100.0)  # t = 0 and 1 are A and B exactly
    impl = dissolve.build(dissolve.make_config())
    pair = tiny_split.pairs[0]
    from texmorph.method import MethodInputs

    impl.prepare(
        MethodInputs.for_pair(dissolve, pair, tiny_split.resolution, tiny_split.background, stage=tmp_path / "inputs"),
        tmp_path,
        lambda *a: None,
    )
    c0, c1 = pair.cameras.values()
    assert not np.array_equal(impl._noise(c0.id, (8, 8)), impl._noise(c1.id, (8, 8)))  # a pattern per camera
    with pytest.raises(TexmorphError, match="softness must be in"):
        evaluate(
            dissolve,
            tiny_split,
            tmp_path / "bad",
            registry.metric_specs(["coverage"]),
            {"softness": "0"},
            show_progress=False,
        )


class Jittery:
    """Non-deterministic and out of range: conformance must fail it."""

    def __init__(self, spec, config):
        self.rng = np.random.default_rng()

    def prepare(self, inputs, workdir, progress):
        pass

    def render(self, camera, t):
        return self.rng.random((camera.height, camera.width, 4)) * (1.5 if t > 0.9 else 1.0)


def test_conformance_fails_a_broken_method(tiny_split):
    spec = MethodSpec(
        id="jittery", name="J", version="0", description="", track="multiview", implementation=f"{__name__}:Jittery"
    )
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
    spec = MethodSpec(
        id="in-range-jittery",
        name="J",
        version="0",
        description="",
        track="multiview",
        implementation=f"{__name__}:InRangeJittery",
    )
    checks = {c.name.split(" (")[0]: c for c in check_method(spec, tiny_split)}
    assert next(c for n, c in checks.items() if n.startswith("frames are")).status == "pass"
    det = checks["rendering is deterministic"]
    assert det.status == "fail" and "max difference" in det.detail
