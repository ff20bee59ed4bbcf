"""A custom split with a phone pair: evaluation at each capture's own held-out photos."""

from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "assets"
AXE = SHARED / "micropasts_socketed_axe"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def phone_split(tmp_path_factory):
    if not AXE.is_dir():
        pytest.skip(f"{AXE} not found: the shared test material sits beside the checkout")
    from texmorph.splits import build_custom_split
    from texmorph.types import Split

    tmp = tmp_path_factory.mktemp("phone")
    (tmp / "pairs.yaml").write_text(
        "render: {resolution: 64}\n"
        "times: [0, 0.5, 1]\n"
        "objects:\n"
        f"  axe: {{colmap: {AXE / 'sparse_photoscan' / '0'}, images: {AXE / 'images'}, masks: {AXE / 'masks'},\n"
        "        sfm: {resolution: 96, test_every: 12}}\n"
        "pairs:\n"
        "  - {id: axe-axe, source: axe, target: axe}\n"
    )
    return Split.load(build_custom_split(tmp / "pairs.yaml", "phone-test", tmp / "home"))


def test_phone_pair_cameras_and_ground_truth(phone_split):
    pair = phone_split.pair("axe-axe")
    assert pair.kind == "phone"
    a_cams = [c for c in pair.cameras if c.startswith("a-")]
    b_cams = [c for c in pair.cameras if c.startswith("b-")]
    assert a_cams and b_cams and len(a_cams) + len(b_cams) == len(pair.cameras)
    assert set(pair.gt_source) == set(a_cams) and set(pair.gt_target) == set(b_cams)
    # methods see the training views only: no held-out photo is reachable from the inputs
    assert not (pair.source.root / "transforms_test.json").exists()
    held = {tuple(np.round(c.position, 6)) for c in (pair.cameras[x] for x in a_cams)}
    assert not held & {tuple(np.round(c.position, 6)) for c in pair.source.cameras}
    for cid in a_cams:  # the object's centre projects near the centre of every cropped photo
        cam = pair.cameras[cid]
        assert (cam.width, cam.height) == phone_split.resolution
        u, v = cam.project(np.zeros((1, 3)))[0]
        assert 0 <= u <= cam.width and 0 <= v <= cam.height


def test_phone_pair_scores_what_it_can(phone_split, tmp_path):
    import sys

    from texmorph.registry import registry
    from texmorph.runner import evaluate

    example = Path(__file__).resolve().parents[2] / "docs" / "examples" / "texmorph-nearest-view" / "src"
    sys.path.insert(0, str(example))
    try:
        from texmorph_nearest_view.spec import spec
    finally:
        sys.path.remove(str(example))
    metrics = registry.metric_specs(["mse_ssim", "ghosting", "ei", "delta_e", "endpoint_psnr"])
    out = evaluate(spec, phone_split, tmp_path, metrics, show_progress=False)
    vals = out.results["per_pair"]["axe-axe"]
    assert {"ei", "delta_e", "endpoint_psnr"} <= set(vals) and not {"mse_ssim", "ghosting"} & set(vals)
    skipped = evaluate(registry.method("crossfade"), phone_split, tmp_path, metrics, show_progress=False)
    assert "skipped" in skipped.results["per_pair"]["axe-axe"] and not skipped.failed
