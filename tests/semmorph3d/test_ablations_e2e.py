"""The ablation variants of issue 31 through the CLI on the real `test` split: each listed and passing
`texmorph test-method`, and a weight sweep whose rows carry each loss term's gradient-norm ratio."""

from __future__ import annotations

import json

import pytest

from texmorph_testing import texmorph_cli

from .test_semmorph3d_e2e import SMALL

NEW = ("semmorph3d-no-mesh", "semmorph3d-knn", "semmorph3d-nearest-vertex", "semmorph3d-hybrid-graph")
#: semmorph3d-no-mesh has no mesh, graph or networks: only its fit and transport are made small
POINT_SMALL = ["--set", "fit_preset=test", "--set", "support=512"]


def test_the_variants_are_listed_as_ablations_of_semmorph3d():
    r = texmorph_cli("ls", "methods")
    assert r.returncode == 0, r.stderr
    for m in NEW:
        assert f"\n{m} " in r.stdout, (m, r.stdout)
    from texmorph.registry import registry

    for m in NEW:
        assert registry.method(m).ablation_of == "semmorph3d"
    assert registry.method("semmorph3d-no-mesh").implementation.endswith("points:PointMorph")


@pytest.mark.slow
@pytest.mark.parametrize("method", NEW)
def test_variant_passes_test_method(method, test_split, texmorph_home):
    env = {"TEXMORPH_HOME": str(texmorph_home), "OMP_NUM_THREADS": "2"}
    small = POINT_SMALL if method == "semmorph3d-no-mesh" else SMALL
    # the hybrid graph on the pair whose target (the orange) has a mesh of several pieces on this preset
    pair = ["--pair", "apple-orange"] if method == "semmorph3d-hybrid-graph" else []
    r = texmorph_cli(
        "test-method", method, "--data-dir", str(texmorph_home), "--no-order-check", *pair, *small, env=env
    )
    assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout + r.stderr
    if method == "semmorph3d-hybrid-graph":
        from texmorph_methods.semmorph3d.scaffold import Scaffold

        stats = [Scaffold.load(p).stats for p in (texmorph_home / "semmorph3d" / "scaffolds").glob("*.npz")]
        pieces = [st for st in stats if "mesh_components" in st]
        assert len(pieces) == 2, stats
        assert max(st["mesh_components"] for st in pieces) >= 2, pieces
        assert all(st["edges_between_pieces"] > 0 for st in pieces if st["mesh_components"] > 1), pieces


@pytest.mark.slow
def test_a_weight_sweep_gives_a_row_per_weight_with_the_gradient_ratios(test_split, texmorph_home, tmp_path):
    env = {"TEXMORPH_HOME": str(texmorph_home), "OMP_NUM_THREADS": "2"}
    small = ["iterations=20" if a.startswith("iterations=") else a for a in SMALL]
    r = texmorph_cli(
        "eval",
        "--method",
        "semmorph3d",
        "--split",
        "test",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--pairs",
        "plate-bowl",
        "--sweep",
        "lambda_geo=0,50",
        *small,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    base = tmp_path / "semmorph3d" / "test"
    runs = json.loads((base / "sweep.json").read_text())["runs"]
    assert sorted(v["lambda_geo"] for v in runs.values()) == ["0", "50"]
    ratios = {}
    for folder, values in runs.items():
        rep = json.loads((base / folder / "results.json").read_text())["method_reports"]["plate-bowl"]
        ratios[values["lambda_geo"]] = rep["grad_norm_ratio"]
        assert len(rep["grad_norm_ratio_steps"]) == 11
    assert "geo" not in ratios["0"] and ratios["50"]["geo"] > 0
    assert ratios["0"]["align"] > 0 and ratios["0"]["arap"] > 0
    # the printed sweep table ends with each config's gradient shares, the reports' numbers
    header = next((ln for ln in r.stdout.splitlines() if ln.startswith("| config | runs |")), None)
    assert header is not None, r.stdout
    terms = [c.strip() for c in header.strip("|").split("|")][2:]
    for value in ("0", "50"):
        row = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"| lambda_geo={float(value)} |"))
        cells = dict(zip(terms, [c.strip() for c in row.strip("|").split("|")][2:]))
        for term in terms:
            want = ratios[value].get(term)
            assert cells[term] == ("—" if want is None else f"{want:.4f}"), (value, term, row)
