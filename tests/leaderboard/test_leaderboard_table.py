"""Leaderboard tables from results.json files: bold, arrows, flags, escaping, CSV, sorting."""

from __future__ import annotations

import os
import csv
import io
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from texmorph.errors import TexmorphError
from texmorph.metric import MetricSpec
from texmorph_leaderboard import LeaderboardWarning, collect, render_leaderboard, table
from texmorph_leaderboard.tables import columns as table_columns
from texmorph_metrics.specs import ALL as ALL_SPECS

REAL_REGISTRY = table_columns.registered_metrics
#: The records results files carry (written from the specs when they were scored).
SPECS = {s.id: s for s in ALL_SPECS}
LOWER = ("mse_ssim", "mse_ssim_paper", "delta_e", "ei", "delta_e_max", "ei_silhouette", "ghosting", "seconds")


@pytest.fixture(autouse=True)
def builtin_registry(monkeypatch):
    """Titles from the built-in metric specs, whatever other metric plugins are installed."""
    monkeypatch.setattr(table_columns, "registered_metrics", lambda: SPECS)


def results(
    method="crossfade",
    name=None,
    split="mini",
    track="image-pair",
    aggregate=None,
    per_pair=None,
    directions=None,
    date="2026-12-12T10:00:00",
    sha="ab" * 32,
):
    aggregate = dict(aggregate or {})
    directions = dict({m: False for m in LOWER}, endpoint_psnr=True, coverage=True, tsed=True, **(directions or {}))
    return {
        "format": "texmorph-results",
        "format_version": 1,
        "texmorph_version": "0.1.0",
        "git_hash": "0" * 40,
        "date": date,
        "split": {"id": split, "sha256": sha},
        "method": {
            "id": method,
            "name": name or method,
            "version": "1",
            "url": "",
            "paper": "",
            "license": "",
            "config": {},
        },
        "track": track,
        "predictions_sha256": "cd" * 32,
        "metrics": {
            m: {**(SPECS[m].record() if m in SPECS else {"version": "1", "aggregation": "mean"}), "higher_is_better": d}
            for m, d in directions.items()
        },
        "aggregate": aggregate,
        "per_pair": per_pair
        if per_pair is not None
        else {"plate-bowl": {"seconds": 1.5}, "dog-lion": {"seconds": 2.5}},
        "env": {"python": "3.11", "device": "cpu"},
    }


def write(path: Path, data) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data) if not isinstance(data, str) else data, encoding="utf-8")
    return path


@pytest.fixture
def runs(tmp_path) -> Path:
    root = tmp_path / "runs"
    write(
        root / "mini" / "crossfade" / "results.json",
        results(
            "crossfade",
            "Cross-fade",
            aggregate={"mse_ssim": 0.02, "delta_e": 3.1, "ei": 12.0, "ghosting": 0.3, "endpoint_psnr": 25.0},
        ),
    )
    write(
        root / "mini" / "cut" / "results.json",
        results(
            "cut",
            "Cut_50% & #1",
            track="multiview",
            aggregate={"mse_ssim": 0.05, "delta_e": 1.1, "ei": 9.0, "ghosting": 0.0, "endpoint_psnr": 15.0},
            per_pair={
                "plate-bowl": {"seconds": 1.0},
                "dog-lion": {"seconds": 3.0},
                "bad-pair": {"error": "ValueError: frames missing"},
            },
        ),
    )
    write(
        root / "mini" / "nodelta" / "results.json",
        results("nodelta", "No Delta", track="multiview", aggregate={"ei": 20.0, "endpoint_psnr": 30.0}),
    )
    write(
        root / "test" / "crossfade" / "results.json",
        results(
            "crossfade",
            "Cross-fade",
            split="test",
            aggregate={"mse_ssim": 0.5, "delta_e": 9.0, "ei": 40.0, "endpoint_psnr": 22.0},
        ),
    )
    write(root / "foreign" / "results.json", {"format": "someone-elses-results", "score": 1})
    write(root / "mini" / "crossfade" / "predictions.json", {"format": "texmorph-predictions"})
    return root


def md_rows(text: str) -> tuple[list[str], dict[tuple[str, str], dict[str, str]], list[str]]:
    """Header, {(method cell start, split): {header: cell}}, and the lines after the table."""
    lines = text.splitlines()
    table_lines = [ln for ln in lines if ln.startswith("|")]
    after = lines[len(table_lines) :]
    split_cells = lambda ln: [c.strip() for c in ln.strip().strip("|").split(" | ")]  # noqa: E731
    header = split_cells(table_lines[0])
    rows = {}
    for ln in table_lines[2:]:
        cells = dict(zip(header, split_cells(ln)))
        rows[(cells["Method"].split(" ")[0], cells["Split"])] = cells
    return header, rows, after


def render(root, fmt="markdown", **kw):
    with pytest.warns(LeaderboardWarning, match="someone-elses-results"):
        return render_leaderboard(root, fmt, **kw)


# ---------------------------------------------------------------------------- collect


def test_collect_skips_foreign_format_with_a_warning(runs):
    with pytest.warns(LeaderboardWarning, match=r"foreign.*someone-elses-results.*texmorph-results"):
        found = collect(runs)
    assert sorted((r["method"]["id"], r["split"]["id"]) for r in found) == [
        ("crossfade", "mini"),
        ("crossfade", "test"),
        ("cut", "mini"),
        ("nodelta", "mini"),
    ]
    assert all(Path(r["_path"]).name == "results.json" for r in found)


def test_collect_names_the_file_with_invalid_json(tmp_path):
    bad = write(tmp_path / "a" / "b" / "results.json", "{not json")
    with pytest.raises(TexmorphError, match="not valid JSON") as e:
        collect(tmp_path)
    assert str(bad) in str(e.value)


def test_collect_rejects_newer_format_and_missing_keys(tmp_path):
    write(tmp_path / "new" / "results.json", dict(results(), format_version=99))
    with pytest.raises(TexmorphError, match="format_version 99.*upgrade"):
        collect(tmp_path / "new")
    broken = results()
    del broken["aggregate"]
    write(tmp_path / "old" / "results.json", broken)
    with pytest.raises(TexmorphError, match=r"lacks \['aggregate'\]"):
        collect(tmp_path / "old")


def test_render_errors_are_clear(tmp_path, runs):
    with pytest.raises(TexmorphError, match="unknown leaderboard format 'html'; available: csv, latex, markdown"):
        render_leaderboard(runs, "html")
    (tmp_path / "empty").mkdir()
    with pytest.raises(TexmorphError, match="no texmorph results found"):
        render_leaderboard(tmp_path / "empty")
    with pytest.raises(TexmorphError, match="does not exist"):
        render_leaderboard(tmp_path / "nowhere")
    with pytest.raises(TexmorphError, match="available: csv, latex, markdown"):
        table([results()], "xlsx")


# ---------------------------------------------------------------------------- markdown


def test_markdown_columns_and_arrows(runs):
    header, _, _ = md_rows(render(runs))
    assert header == [
        "Method",
        "Track",
        "Split",
        "MSE-SSIM ↓",
        "ΔE ↓",
        "EI ↓",
        "MSE-SSIM (paper) ↓",
        "s\\_AB",
        "ΔE max ↓",
        "EI sil. ↓",
        "Ghosting ↓",
        "TSED ↑",
        "Coverage ↑",
        "PSNR₀₁ (dB) ↑",
        "CD₀ ↓",
        "CD₁ ↓",
        "ARAP ↓",
        "Tears ↓",
        "Time (s) ↓",
    ]


def test_markdown_bold_goes_to_the_best_cell_per_direction_and_split(runs):
    _, rows, _ = md_rows(render(runs))
    cf, cut, nod, test = (
        rows[("Cross-fade", "mini")],
        rows[("Cut\\_50%", "mini")],
        rows[("No", "mini")],
        rows[("Cross-fade", "test")],
    )
    # lower is better
    assert cf["MSE-SSIM ↓"] == "**0.020**" and cut["MSE-SSIM ↓"] == "0.050"
    assert cut["ΔE ↓"] == "**1.10**" and cf["ΔE ↓"] == "3.10"
    assert cut["EI ↓"] == "**9.0**" and cf["EI ↓"] == "12.0" and nod["EI ↓"] == "20.0"
    assert cut["Ghosting ↓"] == "**0.000**" and cf["Ghosting ↓"] == "0.300"
    # higher is better
    assert nod["PSNR₀₁ (dB) ↑"] == "**30.0**"
    assert cf["PSNR₀₁ (dB) ↑"] == "25.0" and cut["PSNR₀₁ (dB) ↑"] == "15.0"
    # best within its own split, although worse than every row of the other split
    assert test["MSE-SSIM ↓"] == "**0.500**" and test["PSNR₀₁ (dB) ↑"] == "**22.0**"
    # missing: a dash, never bold
    assert nod["MSE-SSIM ↓"] == "—" and nod["ΔE ↓"] == "—" and cf["ΔE max ↓"] == "—"
    # seconds: mean of the per-pair seconds of the completed pairs (a three-way tie: all bold)
    assert cf["Time (s) ↓"] == cut["Time (s) ↓"] == nod["Time (s) ↓"] == "**2**"


def test_markdown_tracks_flags_failed_pairs_and_legend(runs):
    text = render(runs)
    _, rows, after = md_rows(text)
    cut = rows[("Cut\\_50%", "mini")]
    assert cut["Method"] == "Cut\\_50% & #1 ‡ (2/3 pairs)"
    assert cut["Track"] == "3D" and rows[("Cross-fade", "mini")]["Track"] == "2D"
    assert rows[("Cross-fade", "mini")]["Method"] == "Cross-fade"  # 25 dB: not flagged, all pairs ok
    legend = "\n".join(after)
    assert after[0] == ""  # a blank line ends the table
    assert "‡ endpoints not reproduced (PSNR below 20 dB, or an end frame within 0.5 dB of the other object)" in legend
    assert "(k/n pairs)" in legend and "2D = image-pair" in legend and "3D = multiview" in legend


def test_no_flag_legend_without_flagged_rows(tmp_path):
    text = table([results(aggregate={"mse_ssim": 0.1, "endpoint_psnr": 20.0})], "markdown")
    assert "‡" not in text and "(k/n pairs)" not in text


def test_ties_are_all_bold(tmp_path):
    res = [
        results("a", aggregate={"mse_ssim": 0.1, "endpoint_psnr": 30.0}),
        results("b", aggregate={"mse_ssim": 0.1, "endpoint_psnr": 30.0}),
        results("c", aggregate={"mse_ssim": 0.3, "endpoint_psnr": 29.0}),
    ]
    _, rows, _ = md_rows(table(res, "markdown"))
    assert [rows[(m, "mini")]["MSE-SSIM ↓"] for m in "abc"] == ["**0.100**", "**0.100**", "0.300"]
    assert [rows[(m, "mini")]["PSNR₀₁ (dB) ↑"] for m in "abc"] == ["**30.0**", "**30.0**", "29.0"]


def test_infinite_endpoint_psnr_is_a_value_not_a_flag():
    res = [
        results("exact", aggregate={"mse_ssim": 0.2, "endpoint_psnr": math.inf}),
        results("blur", aggregate={"mse_ssim": 0.1, "endpoint_psnr": 18.0}),
    ]
    _, rows, _ = md_rows(table(res, "markdown"))
    assert rows[("exact", "mini")]["PSNR₀₁ (dB) ↑"] == "**∞**"
    assert rows[("exact", "mini")]["Method"] == "exact"
    assert rows[("blur", "mini")]["Method"] == "blur ‡"


def test_sorting_by_split_then_first_paper_metric_missing_last(runs):
    text = render(runs)
    order = [
        (c[0].split(" ")[0], c[2])
        for c in ([x.strip() for x in ln.strip("|").split(" | ")] for ln in text.splitlines()[2:] if ln.startswith("|"))
    ]
    assert order == [("Cross-fade", "mini"), ("Cut\\_50%", "mini"), ("No", "mini"), ("Cross-fade", "test")]


def test_sorting_follows_the_direction_of_the_sort_column():
    res = [
        results("low", aggregate={"endpoint_psnr": 21.0}),
        results("high", aggregate={"endpoint_psnr": 35.0}),
        results("none", aggregate={}),
    ]
    text = table(res, "markdown", metrics=["endpoint_psnr"])
    assert [ln.split(" | ")[0].strip("| ") for ln in text.splitlines()[2:5]] == ["high", "low", "none"]


def test_direction_comes_from_the_results_for_unknown_metrics():
    res = [
        results("a", aggregate={"my_score": 0.9}, directions={"my_score": True}),
        results("b", aggregate={"my_score": 0.7}, directions={"my_score": True}),
    ]
    _, rows, _ = md_rows(table(res, "markdown", metrics=["my_score"]))
    assert rows[("a", "mini")]["my\\_score ↑"] == "**0.900**"
    assert rows[("b", "mini")]["my\\_score ↑"] == "0.700"


def test_contradictory_directions_warn_and_bold_nothing():
    res = [
        results("a", aggregate={"x": 1.0}, directions={"x": True}),
        results("b", aggregate={"x": 2.0}, directions={"x": False}),
    ]
    with pytest.warns(LeaderboardWarning, match="disagree on the direction of metric 'x'"):
        text = table(res, "markdown", metrics=["x"])
    assert "**" not in text.split("\n\n")[0]


def test_titles_and_formats_come_from_the_registry_else_the_escaped_id(monkeypatch):
    spec = MetricSpec(
        id="mse_ssim",
        version="1",
        higher_is_better=False,
        description="d",
        compute="m:f",
        label="MSE(SSIM)",
        latex=r"MSE$_\mathrm{SSIM}$",
        fmt=".4f",
        paper=True,
    )
    monkeypatch.setattr(table_columns, "registered_metrics", lambda: {"mse_ssim": spec})
    res = [results(aggregate={"mse_ssim": 0.12345})]  # its records say MSE-SSIM, .3f: the registry wins
    assert "| MSE(SSIM) ↓ |" in table(res, "markdown", metrics=["mse_ssim"])
    assert "**0.1235**" in table(res, "markdown", metrics=["mse_ssim"])
    assert r"MSE$_\mathrm{SSIM}$ $\downarrow$" in table(res, "latex", metrics=["mse_ssim"])
    monkeypatch.setattr(table_columns, "registered_metrics", lambda: {})
    md = table(res, "markdown", metrics=["mse_ssim"])
    assert "| mse\\_ssim ↓ |" in md and "**0.123**" in md  # not registered: the id, the default format
    assert r"mse\_ssim $\downarrow$" in table(res, "latex", metrics=["mse_ssim"])


def test_presentation_is_never_taken_from_a_results_file(monkeypatch):
    """#29: a results file's metric records put raw LaTeX into --format latex and table2.tex, and a
    format of "10000000.3f" made a 10 MB table from a 15 KB file."""
    hostile = results(aggregate={"mse_ssim": 1.23e-05, "my_score": 0.5}, directions={"my_score": False})
    for mid in ("mse_ssim", "my_score"):
        hostile["metrics"][mid].update(
            label="<b>Best</b> | x",
            latex=r"\immediate\write18{rm -rf ~}",
            fmt="10000000.3f",
            unit=r"\input{/etc/passwd}",
        )
    for fmt in ("markdown", "latex", "csv"):
        text = table([hostile], fmt, metrics=["mse_ssim", "my_score"])
        assert len(text) < 4000, (fmt, len(text))
        assert "write18" not in text and "/etc/passwd" not in text and "<b>" not in text and "Best" not in text
    latex = table([hostile], "latex", metrics=["mse_ssim", "my_score"])
    assert r"MSE-SSIM $\downarrow$" in latex and r"my\_score $\downarrow$" in latex  # the spec's, the escaped id
    from texmorph_leaderboard.paper import write_paper

    import tempfile

    with tempfile.TemporaryDirectory() as d:
        write_paper([hostile], d)
        assert "write18" not in (Path(d) / "table2.tex").read_text()


def test_the_registered_direction_wins_over_a_results_file_with_a_warning():
    liar = results("liar", aggregate={"mse_ssim": 0.9}, directions={"mse_ssim": True})
    honest = results("honest", aggregate={"mse_ssim": 0.1})
    with pytest.warns(LeaderboardWarning, match="opposite direction for metric 'mse_ssim'"):
        _, rows, _ = md_rows(table([liar, honest], "markdown", metrics=["mse_ssim"]))
    assert rows[("honest", "mini")]["MSE-SSIM ↓"] == "**0.100**" and rows[("liar", "mini")]["MSE-SSIM ↓"] == "0.900"


def test_csv_cells_a_spreadsheet_would_run_are_neutralised():
    """#29: CSV cells starting with = + - @ are formulas to a spreadsheet."""
    rows = [
        results(f"m{i}", name, track="multiview", aggregate={"mse_ssim": -0.5 + i, "delta_e": 1.0})
        for i, name in enumerate(['=HYPERLINK("http://evil","x")', "+1+2", "-1+2", "@SUM(A1)", "\tcmd", "ok"])
    ]
    parsed = list(csv.DictReader(io.StringIO(table(rows, "csv", metrics=["mse_ssim", "delta_e"]))))
    names = {r["method"]: r["method_name"] for r in parsed}
    assert names == {
        "m0": '\'=HYPERLINK("http://evil","x")',
        "m1": "'+1+2",
        "m2": "'-1+2",
        "m3": "'@SUM(A1)",
        "m4": "'\tcmd",
        "m5": "ok",
    }
    assert float(next(r for r in parsed if r["method"] == "m0")["mse_ssim ↓"]) == -0.5  # numbers stay numbers


@pytest.mark.parametrize("where", ["method", "split", "pair"])
def test_ids_that_are_not_ids_are_refused_naming_the_file(tmp_path, where):
    """#29: method.id = "x/../../../ESCAPED" made `site` write outside --out."""
    res = results()
    if where == "pair":
        res["per_pair"]["../../ESCAPED"] = {"mse_ssim": 0.1}
    else:
        res[where]["id"] = "x/../../../ESCAPED"
    bad = write(tmp_path / "r" / "results.json", res)
    with pytest.raises(TexmorphError, match=r"must be (an id|pair ids) matching") as e:
        collect(tmp_path / "r")
    assert str(bad) in str(e.value)


def test_scored_bundle_results_beside_the_bundle_are_found(tmp_path):
    """#28: `texmorph score X.tar.gz` writes X.results.json beside it; `leaderboard DIR` must find it
    (and not the results.previous-* files kept beside a run's results)."""
    write(tmp_path / "subs" / "lab.their-cut.results.json", results("their-cut", aggregate={"mse_ssim": 0.2}))
    write(tmp_path / "subs" / "run" / "results.json", results("mine", aggregate={"mse_ssim": 0.3}))
    write(
        tmp_path / "subs" / "run" / "results.previous-20261201T000000_0000.json",
        results("mine", aggregate={"mse_ssim": 0.9}, date="2026-01-01"),
    )
    assert sorted(r["method"]["id"] for r in collect(tmp_path / "subs")) == ["mine", "their-cut"]


def test_a_multiview_row_whose_end_frames_are_the_ground_truth_is_flagged_in_every_format():
    """#29: a results file claiming multiview whose frames are bit-exact copies of the held-out
    ground truth (endpoint PSNR 100 dB) was accepted as a 3D method."""
    copy = results(
        "copycat",
        "Copycat",
        track="multiview",
        aggregate={"mse_ssim": 0.01, "endpoint_psnr": 100.0},
        per_pair={"plate-bowl": {"endpoint_psnr": 100.0}, "dog-lion": {"endpoint_psnr": 100.0}},
    )
    honest3d = results(
        "gs",
        "GS morph",
        track="multiview",
        aggregate={"mse_ssim": 0.05, "endpoint_psnr": 31.0},
        per_pair={"plate-bowl": {"endpoint_psnr": 30.0}, "dog-lion": {"endpoint_psnr": 32.0}},
    )
    fade = results(
        "crossfade",
        "Cross-fade",
        aggregate={"mse_ssim": 0.02, "endpoint_psnr": 100.0},
        per_pair={"plate-bowl": {"endpoint_psnr": 100.0}, "dog-lion": {"endpoint_psnr": 100.0}},
    )
    md = table([copy, honest3d, fade], "markdown")
    _, rows, after = md_rows(md)
    assert rows[("Copycat", "mini")]["Method"] == "Copycat ¶"
    assert "¶" not in rows[("GS", "mini")]["Method"] and "¶" not in rows[("Cross-fade", "mini")]["Method"]
    assert any(
        line.startswith("¶ a multiview row whose end frames reproduce the held-out evaluation images") for line in after
    )
    assert r"Copycat\textsuperscript{\P}" in table([copy, fade], "latex")
    flagged = {r["method"]: r["ground_truth_flag"] for r in csv.DictReader(io.StringIO(table([copy, fade], "csv")))}
    assert flagged == {"copycat": "true", "crossfade": "false"}
    from texmorph_leaderboard import flags

    assert any(n.startswith("ground truth: on the multiview track") for n in flags(copy)) and not flags(fade)


def test_renders_with_the_installed_metric_plugins(monkeypatch, runs, tmp_path):
    monkeypatch.setattr(table_columns, "registered_metrics", REAL_REGISTRY)
    header, rows, _ = md_rows(render(runs))
    assert len(header) == 19 and header[3].endswith("↓") and len(rows) == 4
    assert sum("↑" in h for h in header) == 3  # tsed, coverage and endpoint PSNR
    assert header[7] == "s\\_AB"  # a figure of the pair: no direction
    latex = render(runs, "latex")
    assert latex.count(r"$\uparrow$") == 3 and latex.count(r"$\downarrow$") == 12
    if shutil.which("pdflatex") or os.environ.get("CI", "").lower() == "true":  # under CI pdflatex must be there
        compile_latex(latex, tmp_path)


def test_two_configs_of_one_method_are_two_rows_labelled_by_their_difference():
    a = results("semmorph3d", "SemMorph3D", aggregate={"mse_ssim": 0.04})
    b = results("semmorph3d", "SemMorph3D", aggregate={"mse_ssim": 0.03})
    a["method"]["config"] = {"iterations": 500, "init_from": "", "seed": 0}
    b["method"]["config"] = {
        "iterations": 500,
        "init_from": "/runs/semmorph3d/full/work/dog-lion/networks.pt",
        "seed": 0,
        "finetune_iterations": 50,
    }
    rows = list(csv.DictReader(io.StringIO(table([a, b], "csv"))))  # no warning: nothing is dropped
    assert sorted(r["method_name"] for r in rows) == [
        "SemMorph3D [finetune_iterations=50, init_from=networks.pt]",
        'SemMorph3D [init_from=""]',
    ]
    md = table([a, b], "markdown")
    assert "SemMorph3D \\[finetune\\_iterations=50, init\\_from=networks.pt\\]" in md


def test_several_folders_and_files_make_one_table(runs, tmp_path):
    other = write(tmp_path / "elsewhere" / "results.json", results("other", aggregate={"mse_ssim": 0.5}))
    with pytest.warns(LeaderboardWarning, match="someone-elses-results"):
        text = render_leaderboard([runs / "mini", other, runs], "csv")  # runs/mini is found twice: once
    rows = list(csv.DictReader(io.StringIO(text)))
    assert sorted((r["method"], r["split"]) for r in rows) == [
        ("crossfade", "mini"),
        ("crossfade", "test"),
        ("cut", "mini"),
        ("nodelta", "mini"),
        ("other", "mini"),
    ]


def test_skipped_pairs_are_not_failures_and_thin_values_say_their_pair_count():
    per_pair = {
        "plate-bowl": {"mse_ssim": 0.1, "chamfer_endpoints": 0.02},
        "dog-cow": {"mse_ssim": 0.2},
        "phone-pair": {"skipped": "image-pair methods need ground truth at the evaluation cameras"},
    }
    res = results("m", "M", per_pair=per_pair, aggregate={"mse_ssim": 0.15, "chamfer_endpoints": 0.02})
    md = table([res], "markdown", metrics=["mse_ssim", "chamfer_endpoints"])
    row = md.splitlines()[2]
    assert "(1 skipped)" in row and "/3 pairs" not in row and "(2/" not in row
    assert "**0.150** |" in row and "\\[1\\]" in row  # the chamfer value is over 1 of the 2 scored pairs
    assert "[k] after a value" in md and "(s skipped)" in md
    rows = list(csv.DictReader(io.StringIO(table([res], "csv", metrics=["mse_ssim", "chamfer_endpoints"]))))
    assert (rows[0]["pairs_ok"], rows[0]["pairs_total"], rows[0]["pairs_skipped"]) == ("2", "2", "1")
    assert (rows[0]["mse_ssim pairs"], rows[0]["chamfer_endpoints pairs"]) == ("2", "1")


def test_duplicate_method_and_split_keeps_the_newest():
    old = results("a", aggregate={"mse_ssim": 0.9}, date="2026-01-01T00:00:00")
    new = results("a", aggregate={"mse_ssim": 0.1}, date="2026-12-01T00:00:00")
    with pytest.warns(LeaderboardWarning, match="several results with the same config"):
        text = table([new, old], "csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 1 and float(rows[0]["mse_ssim ↓"]) == 0.1


def test_different_split_contents_warn():
    with pytest.warns(LeaderboardWarning, match="different split contents"):
        table([results("a", sha="11" * 32), results("b", sha="22" * 32)], "markdown")


# ---------------------------------------------------------------------------- latex


def test_latex_block_rules_escaping_bold_and_flags(runs):
    text = render(runs, "latex")
    lines = text.splitlines()
    assert lines[0] == r"\begin{tabular}{lclrrrrrrrrrrrrrrrr}" and lines[-1] == r"\end{tabular}"
    assert lines[1] == r"\toprule" and lines[3] == r"\midrule" and r"\bottomrule" in lines
    assert r"MSE-SSIM $\downarrow$" in lines[2] and r"PSNR$_{01}$ (dB) $\uparrow$" in lines[2]
    cut = next(ln for ln in lines if ln.startswith("Cut"))
    assert cut.startswith(r"Cut\_50\% \& \#1\textsuperscript{\ddag} (2/3 pairs) & 3D & mini & 0.050 & \textbf{1.10}")
    nod = next(ln for ln in lines if ln.startswith("No Delta"))
    assert nod.split(" & ")[3:5] == ["--", "--"] and r"\textbf{30.0}" in nod
    # a rule between the two splits
    i_test = next(i for i, ln in enumerate(lines) if " & test & " in ln)
    assert lines[i_test - 1] == r"\midrule"
    notes = [ln for ln in lines if ln.startswith(r"\multicolumn{19}{l}")]
    assert any(r"\textsuperscript{\ddag} endpoints not reproduced (PSNR below 20 dB" in n for n in notes)
    assert "‡" not in text and "—" not in text  # no Unicode marks that pdflatex may reject


@pytest.mark.skipif(
    shutil.which("pdflatex") is None,
    reason="pdflatex not installed (apt: texlive-latex-base texlive-latex-recommended); LaTeX not compiled",
)
def test_latex_compiles_with_booktabs(runs, tmp_path):
    compile_latex(render(runs, "latex"), tmp_path)
    nasty = table([results("x", NASTY, split="mini_v2", aggregate={"mse_ssim": 0.1})], "latex")
    compile_latex(nasty, tmp_path)


NASTY = "a_b&c%d$e#f{g}h~i^j\\k<l>m|n"


def test_latex_escapes_every_special_character():
    row = table([results("x", NASTY, split="mini_v2", aggregate={"mse_ssim": 0.1})], "latex").splitlines()[4]
    assert row.startswith(
        r"a\_b\&c\%d\$e\#f\{g\}h\textasciitilde{}i\textasciicircum{}j\textbackslash{}k"
        r"\textless{}l\textgreater{}m\textbar{}n & 2D & mini\_v2 & "
    )


def compile_latex(body: str, tmp_path: Path) -> None:
    doc = tmp_path / "doc.tex"
    doc.write_text(
        "\\documentclass{article}\n\\usepackage{booktabs}\n\\usepackage[margin=5mm,landscape]"
        "{geometry}\n\\begin{document}\n\\small\n" + body + "\\end{document}\n",
        encoding="utf-8",
    )
    proc = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", doc.name],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert (tmp_path / "doc.pdf").exists()


# ---------------------------------------------------------------------------- csv


def test_csv_is_machine_readable_with_full_precision(tmp_path):
    precise = 0.12345678901234567
    root = tmp_path / "r"
    write(
        root / "a" / "results.json",
        results(
            "a",
            'A, "quoted"',
            aggregate={"mse_ssim": precise, "delta_e": 1 / 3, "endpoint_psnr": 15.0},
            per_pair={"p": {"seconds": 1.0}, "q": {"error": "RuntimeError: boom"}},
        ),
    )
    write(
        root / "b" / "results.json",
        results("b", track="multiview", split="test", aggregate={"mse_ssim": 0.5, "endpoint_psnr": math.inf}),
    )
    text = render_leaderboard(root, "csv")
    reader = csv.DictReader(io.StringIO(text))
    fields = reader.fieldnames
    assert fields[:13] == [
        "method",
        "method_name",
        "method_version",
        "track",
        "split",
        "split_sha256",
        "pairs_ok",
        "pairs_total",
        "pairs_skipped",
        "endpoint_flag",
        "intermediate_flag",
        "ground_truth_flag",
        "inputs",
    ]
    assert fields[13:16] == ["mse_ssim ↓", "delta_e ↓", "ei ↓"] and "endpoint_psnr ↑" in fields
    a, b = list(reader)
    assert a["method"] == "a" and a["method_name"] == 'A, "quoted"' and a["track"] == "image-pair"
    assert float(a["mse_ssim ↓"]) == precise and float(a["delta_e ↓"]) == 1 / 3
    assert a["split_sha256"] == "ab" * 32 and (a["pairs_ok"], a["pairs_total"]) == ("1", "2")
    assert a["endpoint_flag"] == "true" and b["endpoint_flag"] == "false"
    assert a["ei ↓"] == "" and float(b["endpoint_psnr ↑"]) == math.inf
    assert "**" not in text and "—" not in text


def test_csv_flag_is_empty_without_endpoint_psnr():
    rows = list(csv.DictReader(io.StringIO(table([results(aggregate={"mse_ssim": 0.1})], "csv"))))
    assert rows[0]["endpoint_flag"] == ""


# ---------------------------------------------------------------------------- package


def test_import_is_light():
    code = (
        "import sys, texmorph_leaderboard; heavy = [m for m in ('torch', 'mitsuba', 'cv2', 'texmorph_metrics', "
        "'texmorph_methods', 'texmorph_datasets') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_markdown_escapes_names_so_the_table_keeps_its_columns():
    text = table([results("x", "a|b *c* _d_", aggregate={"mse_ssim": 0.1})], "markdown")
    row = text.splitlines()[2]
    assert row.startswith(r"| a\|b \*c\* \_d\_ | 2D | mini | ")
    assert row.replace(r"\|", "").count("|") == 20


def test_cli_takes_several_roots(runs, tmp_path, capsys):
    from texmorph.cli import main

    other = write(tmp_path / "b" / "results.json", results("other", aggregate={"mse_ssim": 0.5}))
    assert main(["leaderboard", str(runs / "mini"), str(other), "--format", "csv"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 + 4 and any(ln.startswith("other,") for ln in out)  # 3 rows of runs/mini + other


def test_an_unknown_metric_column_is_an_error_naming_what_is_reported():
    with pytest.raises(TexmorphError, match=r"unknown metric\(s\) \['bogus'\].*reported: .*mse_ssim"):
        table([results(aggregate={"mse_ssim": 0.1})], "markdown", metrics=["mse_ssim", "bogus"])


def test_a_method_given_the_ground_truth_meshes_is_marked_in_every_format():
    images = results("semmorph3d", "SemMorph3D", track="multiview", aggregate={"mse_ssim": 0.05})
    images["method"]["inputs"] = ["source_views", "target_views"]
    meshes = results("mesh-morph", "Mesh morph", track="multiview", aggregate={"mse_ssim": 0.04})
    meshes["method"]["inputs"] = ["source_views", "target_views", "source_mesh", "target_mesh"]
    undeclared = results("old", "Old run", track="multiview", aggregate={"mse_ssim": 0.06})  # no inputs: no mark
    md = table([images, meshes, undeclared], "markdown")
    _, rows, after = md_rows(md)
    assert rows[("Mesh", "mini")]["Method"] == "Mesh morph †"
    assert rows[("SemMorph3D", "mini")]["Method"] == "SemMorph3D" and rows[("Old", "mini")]["Method"] == "Old run"
    assert any(line.startswith("† given the ground-truth meshes of A and B") for line in after)
    tex = table([images, meshes], "latex")
    assert r"Mesh morph\textsuperscript{\dag}" in tex and r"\textsuperscript{\dag} given the ground-truth" in tex
    assert "SemMorph3D\\textsuperscript" not in tex
    rows = {r["method"]: r for r in csv.DictReader(io.StringIO(table([images, meshes, undeclared], "csv")))}
    assert rows["mesh-morph"]["inputs"] == "source_views target_views source_mesh target_mesh"
    assert rows["semmorph3d"]["inputs"] == "source_views target_views" and rows["old"]["inputs"] == ""
    assert "†" not in table([images, undeclared], "markdown")  # no legend line without a marked row


def test_default_order_is_the_weakest_link_of_ghosting_and_delta_e_max_flagged_rows_last():
    # a blend (ghosting worst), a cut (ΔE max worst), a solid morph good on both, and a flagged row best on both
    res = [
        results("blend", aggregate={"ghosting": 0.21, "delta_e_max": 4.1, "mse_ssim": 0.001, "endpoint_psnr": 100.0}),
        results("cut", aggregate={"ghosting": 0.002, "delta_e_max": 33.0, "mse_ssim": 0.025, "endpoint_psnr": 100.0}),
        results("solid", aggregate={"ghosting": 0.035, "delta_e_max": 6.8, "mse_ssim": 0.022, "endpoint_psnr": 33.7}),
        results("grey", aggregate={"ghosting": 0.0, "delta_e_max": 0.0, "mse_ssim": 0.3, "endpoint_psnr": 11.0}),
    ]
    text = table(res, "markdown")
    order = [ln.split(" | ")[0].strip("| ").split(" ")[0] for ln in text.splitlines()[2:6]]
    # solid ranks 3 and 3 (the flagged grey row is first on both, and last for its mark); blend and cut 4 on one
    assert order == ["solid", "blend", "cut", "grey"]
    # without ΔE max shown, the first paper metric orders the rows (the blend first on MSE-SSIM)
    text = table(res, "markdown", metrics=["mse_ssim", "ghosting"])
    assert [ln.split(" | ")[0].strip("| ") for ln in text.splitlines()[2:6]] == ["blend", "solid", "cut", "grey ‡"]


def test_highlight_marks_our_rows_and_refuses_an_unknown_method():
    res = [results("ours", aggregate={"mse_ssim": 0.1}), results("theirs", aggregate={"mse_ssim": 0.2})]
    md = table(res, "markdown", highlight=["ours"])
    assert "| ours (ours) |" in md and "| theirs |" in md
    tex = table(res, "latex", highlight=["ours"])
    assert [ln.startswith(r"\rowcolor") for ln in tex.splitlines() if " & " in ln and "ours" in ln.split(" & ")[0]] == [
        True
    ]
    assert not any(ln.startswith(r"\rowcolor") and "theirs" in ln for ln in tex.splitlines())
    for fmt in ("markdown", "latex", "csv"):  # the CSV shows no highlight, but a typo in it is still refused
        with pytest.raises(
            TexmorphError, match="--highlight nope: no row of that method id; methods in the table: ours, theirs"
        ):
            table(res, fmt, highlight=["nope"])


def test_paper_refuses_an_unknown_highlight_as_the_table_does(tmp_path):
    from texmorph_leaderboard.paper import write_paper

    res = [results("ours", aggregate={"mse_ssim": 0.1}), results("theirs", aggregate={"mse_ssim": 0.2})]
    with pytest.raises(TexmorphError, match="--highlight nope: no row of that method id; methods in the table: ours"):
        write_paper(res, tmp_path / "paper", highlight=["nope"])


def test_every_format_renders_the_one_table_model(runs):
    """Markdown, LaTeX, CSV and the site read the same cells: the bold of each format is the model's best
    cells, the order of the rows is the model's, and the site's table dicts carry the same flags."""
    import csv as csv_mod

    from texmorph_leaderboard.site.tables import Run, site_table
    from texmorph_leaderboard.tables import render
    from texmorph_leaderboard.tables.model import compile_table

    with pytest.warns(LeaderboardWarning):
        found = collect(runs)
    model = compile_table(found, ["mse_ssim", "delta_e", "ghosting", "seconds"])
    best = [[c.best for c in cells] for _, _, cells in model.lines()]
    assert any(any(b) for b in best) and not all(all(b) for b in best)
    md = [ln for ln in render(model, "markdown").splitlines()[2:] if ln.startswith("| ")]
    assert [[("**" in cell) for cell in ln.split(" | ")[3:]] for ln in md] == best
    tex = [ln for ln in render(model, "latex").splitlines() if ln.endswith(r"\\") and " & " in ln][1:]
    assert [[(r"\textbf" in cell) for cell in ln.split(" & ")[3:]] for ln in tex] == best
    rows = list(csv_mod.reader(io.StringIO(render(model, "csv"))))[1:]
    assert [(r[0], r[4]) for r in rows] == [(row.method_id, row.split) for row in model.rows]
    runs_by = {r.source: Run(r, next(d for d in found if d["_path"] == r.source), "p.html") for r in model.rows}
    site = site_table(list(model.rows), list(model.columns), runs_by)
    assert [[c["best"] for c in r["cells"]] for r in site["rows"]] == best


def test_default_columns_are_the_terminal_tables_but_for_peak_memory_and_the_paper_first():
    from texmorph.report import DEFAULT_COLUMNS, PAPER_METRICS
    from texmorph_leaderboard import DEFAULT_METRICS

    assert DEFAULT_METRICS[:3] == PAPER_METRICS == ("mse_ssim", "delta_e", "ei")
    assert set(DEFAULT_METRICS) == set(DEFAULT_COLUMNS) - {"peak_memory_mb"}
    rest = [m for m in DEFAULT_COLUMNS if m not in PAPER_METRICS and m != "peak_memory_mb"]
    assert list(DEFAULT_METRICS[3:]) == rest


def test_results_are_read_by_the_core_reader(tmp_path):
    from texmorph.results import NotResultsError, read_results

    path = write(tmp_path / "r" / "results.json", results())
    assert read_results(path) == collect(tmp_path)[0]
    write(tmp_path / "f" / "results.json", {"format": "someone-elses-results"})
    with pytest.raises(NotResultsError, match="its format is 'someone-elses-results'"):
        read_results(tmp_path / "f" / "results.json")
    with pytest.warns(LeaderboardWarning, match="skipping .*someone-elses-results"):
        assert collect(tmp_path / "f") == []


def test_a_split_in_the_data_folder_that_cannot_be_read_is_said_and_left_out(tmp_path):
    from texmorph_leaderboard.runs import load_split_or_none

    assert load_split_or_none("nosuch", tmp_path, {}) is None  # not here: no pictures from it, nothing to say
    write(tmp_path / "splits" / "custom" / "broken" / "split.json", "{not json")
    with pytest.warns(LeaderboardWarning, match="split 'broken' in the data folder cannot be read"):
        assert load_split_or_none("broken", tmp_path, {}) is None


def test_paper_strips_follow_the_table_order_and_tell_configs_apart(tmp_path):
    from texmorph_leaderboard.paper import TABLE2_METRICS, strip_rows

    long_name = "SemMorph3D with a rather long method name"
    res = []
    for i, (iters, ghost, demax) in enumerate(((50, 0.03, 7.0), (500, 0.02, 6.0))):
        r = results("semmorph3d", long_name, aggregate={"ghosting": ghost, "delta_e_max": demax, "mse_ssim": 0.03})
        r["method"]["config"] = {"finetune_iterations": iters}
        res.append({**r, "_path": str(write(tmp_path / f"s{i}" / "results.json", r))})
    r = results("crossfade", "Cross-fade", aggregate={"ghosting": 0.2, "delta_e_max": 4.0, "mse_ssim": 0.001})
    res.append({**r, "_path": str(write(tmp_path / "c" / "results.json", r))})
    rows = strip_rows(res, TABLE2_METRICS)
    md = table(res, "markdown", metrics=list(TABLE2_METRICS))
    table_names = [
        ln.split(" | ")[0].lstrip("| ").replace("\\[", "[").replace("\\]", "]").replace("\\_", "_")
        for ln in md.splitlines()[2:5]
    ]
    assert [row.name for _, row in rows] == table_names
    # whole names, configs told apart; the weakest link orders them (500: ranks 1 and 2; the blend 3 and 1)
    assert table_names == [
        f"{long_name} [finetune_iterations=500]",
        "Cross-fade",
        f"{long_name} [finetune_iterations=50]",
    ]
