"""The metric records: one per id, versioned, directed, registered, and cheap to import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from texmorph.metric import MetricSpec, PairCost, PairData
from texmorph.registry import registry
from texmorph_metrics.specs import (
    ALL,
    COLOUR,
    CONSISTENCY,
    COST,
    DEFORMATION,
    DETAIL,
    EDGES,
    FIDELITY,
    FLOATERS,
    GEOMETRY,
    GHOSTING,
    STRUCTURE,
    VALIDITY,
)

import _metric_views as mv

FAMILIES = {
    "structure": STRUCTURE,
    "colour": COLOUR,
    "edges": EDGES,
    "fidelity": FIDELITY,
    "ghosting": GHOSTING,
    "validity": VALIDITY,
    "consistency": CONSISTENCY,
    "cost": COST,
    "geometry": GEOMETRY,
    "deformation": DEFORMATION,
    "detail": DETAIL,
    "floaters": FLOATERS,
}


def test_every_spec_has_a_version_a_direction_and_a_label() -> None:
    ids = [s.id for s in ALL]
    assert len(ids) == len(set(ids))
    for s in ALL:
        assert isinstance(s, MetricSpec)
        assert s.version.isdigit() and int(s.version) >= 1, s.id
        # a direction, except for the reference figures of the pair, which have none by declaration
        assert isinstance(s.higher_is_better, bool) if not s.reference else s.higher_is_better is None, s.id
        assert s.description and "\n" not in s.description, s.id
        assert s.label and s.latex, s.id
        format(1.23456, s.fmt)
    # a version moves only with its definition (docs/metrics.md names each change)
    assert {s.id: s.version for s in ALL if s.version != "1"} == {"seconds": "2"}
    assert {s.id for s in ALL if s.paper} == {"mse_ssim", "delta_e", "ei"}
    assert [s.id for s in ALL if s.higher_is_better] == [
        "endpoint_psnr",
        "endpoint_ssim",
        "coverage",
        "coverage_min",
        "endpoint_margin",
        "tsed",
        "tsed_matches",
        "part_transfer",
        "part_transfer_floor",
        "part_transfer_margin",
        "detail_retention",
        "detail_retention_min",
    ]
    assert [s.id for s in ALL if s.aggregation == "min"] == ["coverage_min", "endpoint_margin", "detail_retention_min"]
    assert [s.id for s in ALL if s.reference] == ["ssim_ab", "ssim_ab_fg"]
    assert [s.id for s in ALL if s.higher_is_better is False and s.id.startswith(("arap", "edge", "flip", "tear"))] == [
        "arap_energy",
        "edge_stretch_p95",
        "flip_rate",
        "tear_rate",
    ]


def test_families_are_the_declared_tuples() -> None:
    assert [s.id for s in STRUCTURE] == ["mse_ssim", "mse_ssim_paper", "ssim_ab", "mse_ssim_paper_fg", "ssim_ab_fg"]
    assert [s.id for s in COLOUR] == ["delta_e", "delta_e_max", "delta_e_2000", "delta_e_unmatched"]
    assert [s.id for s in EDGES] == ["ei", "ei_silhouette"]
    assert [s.id for s in FIDELITY] == ["endpoint_psnr", "endpoint_ssim", "endpoint_delta_e"]
    assert [s.id for s in GHOSTING] == ["ghosting"]
    assert [s.id for s in VALIDITY] == ["coverage", "coverage_min", "endpoint_margin"]
    assert [s.id for s in CONSISTENCY] == ["tsed", "tsed_sed", "tsed_matches"]
    for s in CONSISTENCY:
        assert s.scope == "pair" and "view_pairs" in s.needs
    assert [s.id for s in COST] == ["seconds", "peak_memory_mb"]
    for s in COST:
        assert s.scope == "pair" and s.needs == ("cost",)
    assert [s.id for s in GEOMETRY] == [
        "chamfer_endpoints",
        "chamfer_t0",
        "chamfer_t1",
        "part_transfer",
        "part_transfer_floor",
        "part_transfer_margin",
    ]
    for s in GEOMETRY:
        assert s.scope == "pair" and "mesh" in s.needs
    assert [s.id for s in DEFORMATION] == ["arap_energy", "edge_stretch_p95", "flip_rate", "tear_rate"]
    for s in DEFORMATION:  # the exported geometry alone: no ground truth
        assert s.scope == "pair" and s.needs == ("geometry",)
    assert [s.id for s in DETAIL] == ["detail_retention", "detail_retention_min"]
    assert [s.id for s in FLOATERS] == ["floater_excess", "floater_excess_max"]
    for s in DETAIL + FLOATERS:
        assert s.scope == "view" and s.needs == ("frames", "endpoints")


def test_entry_points_register_every_spec() -> None:
    found = registry.metrics.all()
    assert not [b for b in registry.metrics.broken if b.id in FAMILIES]
    for s in ALL:
        assert found[s.id] == s


def test_compute_functions_return_the_ids_of_the_specs_naming_them() -> None:
    frames, ga, gb = mv.clean_morph(32, 5)
    by_compute: dict[str, list[MetricSpec]] = {}
    for s in ALL:
        if s in GEOMETRY or s in DEFORMATION:
            continue  # they read submitted files: tests/metrics/test_metrics_geometry.py, test_metrics_deformation.py
        by_compute.setdefault(s.compute, []).append(s)
    # geometry and deformation left out; structure (whole image and foreground) and validity have two functions
    assert len(by_compute) == len(FAMILIES) - 2 + 2
    for compute, specs in by_compute.items():
        fn = specs[0].load()
        if specs[0].scope == "view":
            out = fn(mv.view(frames, ga, gb))
        elif specs[0] in CONSISTENCY:
            out = fn(mv.view_pair_data(frames))
        else:
            out = fn(PairData("p", [mv.view(frames, ga, gb)], PairCost(seconds=2.5, peak_memory_mb=300.0)))
        assert {s.id for s in specs} <= set(out), compute
        assert all(isinstance(v, float) and np.isfinite(v) for v in out.values()), (compute, out)


def test_cost_omits_what_was_not_reported() -> None:
    from texmorph_metrics.cost import cost

    assert cost(PairData("p", [], PairCost(seconds=1.5, peak_memory_mb=64.0))) == {
        "seconds": 1.5,
        "peak_memory_mb": 64.0,
    }
    assert cost(PairData("p", [], PairCost(seconds=3))) == {"seconds": 3.0}
    assert cost(PairData("p", [])) == {}


def test_importing_the_specs_loads_no_heavy_library() -> None:
    code = (
        "import sys, texmorph, texmorph_metrics.specs\n"
        "from texmorph.registry import registry\n"
        "registry.metric_specs()\n"
        "print(','.join(m for m in ('cv2', 'skimage', 'colour', 'torch', 'scipy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"importing the metric specs loaded: {out.stdout.strip()}"
