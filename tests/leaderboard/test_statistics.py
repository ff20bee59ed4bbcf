"""Tables with intervals over pairs x seeds, and paired comparisons, on results documents whose answers are
known (the same cells shifted by a constant; identical seeds)."""

from __future__ import annotations

import os
import csv
import io
import shutil

import numpy as np
import pytest

from texmorph.errors import TexmorphError
from texmorph.stats import bootstrap_ci
from texmorph_leaderboard import comparison, table
from texmorph_leaderboard.tables import columns as table_columns
from texmorph_leaderboard.tables.rows import result_row
from texmorph_metrics.specs import ALL as ALL_SPECS

SPECS = {s.id: s for s in ALL_SPECS}
PAIRS = ("apple-orange", "dog-cow", "plate-bowl")


@pytest.fixture(autouse=True)
def builtin_registry(monkeypatch):
    monkeypatch.setattr(table_columns, "registered_metrics", lambda: SPECS)


def doc(
    method: str, values: dict[str, dict[str, dict[int, float]]], seeds=(0,), name=None, config=None, pairs=PAIRS
) -> dict:
    """A results document: ``values[metric][pair][seed]``; several seeds make a format-2 (multi-seed) file."""

    def per_pair(seed):
        return {p: {m: values[m][p][seed] for m in values if seed in values[m].get(p, {})} for p in pairs}

    base = {
        "format": "texmorph-results",
        "format_version": 1,
        "date": "2026-12-20T10:00:00",
        "split": {"id": "mini", "sha256": "ab" * 32},
        "track": "multiview",
        "method": {"id": method, "name": name or method, "version": "1", "config": dict(config or {})},
        "metrics": {m: SPECS[m].record() for m in values},
        "predictions_sha256": "cd" * 32,
    }
    if len(seeds) == 1:
        base["method"]["config"].setdefault("seed", seeds[0])
        pp = per_pair(seeds[0])
    else:
        base["format_version"] = 2
        base["seeds"] = list(seeds)
        base["method"]["config"]["seed"] = list(seeds)
        base["per_seed"] = {str(s): {"per_pair": per_pair(s)} for s in seeds}
        pp = {p: {m: float(np.mean([values[m][p][s] for s in seeds])) for m in values} for p in pairs}
    base["per_pair"] = pp
    base["aggregate"] = {m: float(np.mean([pp[p][m] for p in pairs])) for m in values}
    return base


def _values(rng, seeds, shift=0.0):
    return {
        "ei": {p: {s: 10.0 + i + rng.random() + shift for s in seeds} for i, p in enumerate(PAIRS)},
        "mse_ssim": {p: {s: 0.01 * (i + 1) + 0.001 * rng.random() for s in seeds} for i, p in enumerate(PAIRS)},
        "coverage_min": {p: {s: 0.9 for s in seeds} for p in PAIRS},
        "ssim_ab": {p: {s: 0.8 for s in seeds} for p in PAIRS},
    }


def test_intervals_are_shown_for_multi_seed_rows_and_match_the_bootstrap():
    rng = np.random.default_rng(0)
    d = doc("semmorph3d", _values(rng, (0, 1, 2)), seeds=(0, 1, 2), name="SemMorph3D")
    md = table([d], "markdown", ["ei", "mse_ssim", "coverage_min", "ssim_ab"])
    header, row = md.splitlines()[0], md.splitlines()[2]
    assert "| Pairs × seeds |" in header and "| 3 × 3 |" in row
    cells = {p: {str(s): d["per_seed"][str(s)]["per_pair"][p]["ei"] for s in range(3)} for p in PAIRS}
    lo, hi = bootstrap_ci(cells)
    h = max(d["aggregate"]["ei"] - lo, hi - d["aggregate"]["ei"])
    assert f"**{d['aggregate']['ei']:.1f}** ± {h:.1f}" in row
    # a minimum and a figure of the pair get no interval
    assert row.rstrip(" |").endswith("**0.90** | 0.800")
    assert "±: the 95 % confidence interval of the mean over pairs × seeds" in md
    rows = list(csv.DictReader(io.StringIO(table([d], "csv", ["ei", "coverage_min"]))))
    assert float(rows[0]["ei ci_low"]) == lo and float(rows[0]["ei ci_high"]) == hi and rows[0]["seeds"] == "3"
    assert rows[0]["coverage_min ci_low"] == ""
    # off: the plain table
    assert "±" not in table([d], "markdown", ["ei"], ci="off")
    with pytest.raises(TexmorphError, match="unknown ci mode 'always'"):
        table([d], "markdown", ci="always")


def test_single_seed_rows_get_intervals_over_pairs_on_request_and_latex_compiles(tmp_path):
    rng = np.random.default_rng(1)
    d = doc("crossfade", _values(rng, (0,)), name="Cross-fade")
    assert "±" not in table([d], "markdown", ["ei"])  # auto: no row has several seeds
    md = table([d], "markdown", ["ei"], ci="on")
    assert "| 3 × 1 |" in md and " ± " in md
    latex = table([d], "latex", ["ei", "mse_ssim"], ci="on")
    assert r"$n \times s$" in latex and r" $\pm$ " in latex and r"3 $\times$ 1" in latex
    if shutil.which("pdflatex") or os.environ.get("CI", "").lower() == "true":  # under CI pdflatex must be there
        from test_leaderboard_table import compile_latex

        compile_latex(latex, tmp_path)


def test_identical_seeds_give_zero_width_intervals():
    # one pair, three seeds that agree: nothing varies
    d = doc("semmorph3d", {"ei": {"dog-cow": {s: 12.0 for s in (0, 1, 2)}}}, seeds=(0, 1, 2), pairs=("dog-cow",))
    assert "| 1 × 3 | **12.0** ± 0.0 |" in table([d], "markdown", ["ei"])


def test_compare_recovers_a_known_shift_with_its_p_value():
    rng = np.random.default_rng(2)
    a_vals = _values(rng, (0, 1, 2))
    b_vals = {
        m: {p: {s: v + (0.5 if m == "ei" else 0.0) for s, v in seeds.items()} for p, seeds in per.items()}
        for m, per in a_vals.items()
    }  # B's EI is A's + 0.5 in every cell; everything else the same
    a = doc("semmorph3d", a_vals, seeds=(0, 1, 2), name="SemMorph3D")
    b = doc("semmorph3d-no-arap", b_vals, seeds=(0, 1, 2), name="SemMorph3D w/o ARAP")
    md = comparison([a, b], "semmorph3d", "semmorph3d-no-arap", metrics=["ei", "mse_ssim", "coverage_min", "ssim_ab"])
    assert "3 pairs × 3 seeds matched" in md
    # 9 matched cells, all -0.5: the two one-signed patterns of 2^9 are as extreme
    assert (
        "A beats B on EI by 0.5 (95 % CI of A − B: −0.5 to −0.5; paired permutation p = 0.00391; "
        "3 pairs × 3 seeds)." in md
    )
    assert "A and B do not differ measurably on MSE-SSIM: A − B = +0.000" in md and "p = 1;" in md
    assert "Cov. min" not in md and "s\\_AB" not in md  # a minimum and a figure of the pair are not compared
    rows = list(csv.DictReader(io.StringIO(comparison([a, b], "semmorph3d", "semmorph3d-no-arap", "csv", ["ei"]))))
    assert float(rows[0]["diff"]) == pytest.approx(-0.5) and float(rows[0]["p"]) == pytest.approx(2 / 2**9)
    assert rows[0]["matched_on"] == "pairs x seeds" and rows[0]["pairs"] == "3" and rows[0]["seeds"] == "3"


def test_compare_names_rows_and_refuses_what_it_cannot_match():
    rng = np.random.default_rng(3)
    a = doc("semmorph3d", _values(rng, (0,)), config={"lambda_geo": 1.0})
    a2 = doc("semmorph3d", _values(rng, (0,)), config={"lambda_geo": 10.0})
    b = doc("crossfade", _values(rng, (0,)))
    with pytest.raises(TexmorphError, match=r"'semmorph3d' names 2 rows on split 'mini'; name one as METHOD@CONFIG"):
        comparison([a, a2, b], "semmorph3d", "crossfade", metrics=["ei"])
    key = result_row(a2, ["ei"]).config_key
    md = comparison([a, a2, b], f"semmorph3d@{key[:6]}", "crossfade", metrics=["ei"])
    assert f"(`semmorph3d@{key[:8]}`)" in md and "3 pairs matched" in md
    # by the name the table shows
    md = comparison([a, a2, b], "semmorph3d [lambda_geo=10.0]", "crossfade", metrics=["ei"])
    assert "semmorph3d \\[lambda\\_geo=10.0\\]" in md
    with pytest.raises(TexmorphError, match="no split has both 'semmorph3d' and 'nope'"):
        comparison([a, b], "semmorph3d", "nope", metrics=["ei"])
    with pytest.raises(TexmorphError, match="writes markdown or csv"):
        comparison([a, b], "semmorph3d", "crossfade", "latex")
