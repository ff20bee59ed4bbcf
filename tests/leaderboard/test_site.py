"""The static site: built from real runs (cross-fade, cut and a small Gaussian method evaluated on the
tiny split, plus a bundle), every page, link and image resolving, and in headless Chromium (Debian's
package): no console errors, no broken images, table sorting that works, the pair page's 3D viewer
loading and drawing. Screenshots of the index and a pair page are written to
$TEXMORPH_TEST_ARTIFACTS (default: .pytest_artifacts/ in the checkout)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from texmorph.bundle import pack
from texmorph.cli import main
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph_browser import CHROMIUM, Browser, artefacts_dir, need_chromium
from texmorph_leaderboard.site import build_site

sys.path.insert(0, str(Path(__file__).resolve().parent))
from splat_method import SPEC as SPLAT_BALL  # noqa: E402

pytestmark = pytest.mark.slow


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("href", "src"):
            if a.get(key):
                self.refs.append(a[key])


@pytest.fixture(scope="module")
def site(tiny_split_dir, tmp_path_factory):
    from texmorph.types import Split

    tiny_split = Split.load(tiny_split_dir)
    root = tmp_path_factory.mktemp("site")
    runs = root / "runs"
    metrics = registry.metric_specs(
        [
            "mse_ssim",
            "mse_ssim_paper",
            "delta_e",
            "ei",
            "delta_e_max",
            "ei_silhouette",
            "ghosting",
            "coverage",
            "coverage_min",
            "endpoint_margin",
            "endpoint_psnr",
            "seconds",
        ]
    )
    for spec in (registry.method("crossfade"), registry.method("cut"), SPLAT_BALL):
        out = evaluate(spec, tiny_split, runs, metrics, show_progress=False)
        assert not out.failed
    # a third-party submission, packed and scored from its bundle
    sub_pred = runs / "cut" / tiny_split.id / "predictions"
    third = root / "third"
    shutil.copytree(sub_pred, third)
    (third / "results.json").unlink(missing_ok=True)
    m = (third / "predictions.json").read_text().replace('"id": "cut"', '"id": "their-cut"')
    (third / "predictions.json").write_text(m)
    assert (
        main(
            [
                "score",
                str(third),
                "--split",
                str(tiny_split_dir),
                "--metrics",
                "mse_ssim,delta_e,ei,ghosting,coverage,coverage_min,endpoint_margin,endpoint_psnr",
            ]
        )
        == 0
    )
    bundle = pack(third, root / "their-cut.tar.gz")
    out = root / "www"
    index = build_site([runs, bundle], out, splits=[tiny_split_dir], title="Our morphs", highlight=["splat-ball"])
    return out, index, tiny_split


def test_every_page_link_and_image_resolves(site):
    out, index, split = site
    pages = sorted(out.glob("*.html"))
    names = {p.name for p in pages}
    assert {"index.html", f"split-{split.id}.html"} <= names
    assert {f"pair-{split.id}-{p.id}.html" for p in split.pairs} <= names
    assert len([n for n in names if n.startswith("method-")]) == 4  # crossfade, cut, splat-ball, their-cut
    assert "metrics.html" in names
    for page in pages:
        parser = _Links()
        parser.feed(page.read_text())
        for ref in parser.refs:
            if ref.startswith(("http://", "https://", "#")):
                continue
            target = (out / ref.split("#")[0]).resolve()
            assert target.is_file(), f"{page.name}: {ref} does not resolve"
    pair_page = (out / f"pair-{split.id}-{split.pairs[0].id}.html").read_text()
    assert pair_page.count('class="anim"') == 4 and pair_page.count('class="strip"') == 4
    # the page opens on the morphs: the animations come before the 3D view, the values and the filmstrips
    assert (
        pair_page.index('class="anim"')
        < pair_page.index("In 3D")
        < pair_page.index("Values on this pair")
        < pair_page.index("Filmstrips")
        < pair_page.index("Curves over t")
    )
    # one 3D view, of the only method with Gaussians, its data beside the page and its size stated
    src = re.findall(r'<div class="tmv-host" data-src="([^"]+)"', pair_page)
    assert len(src) == 1 and (out / src[0]).is_file() and "splat-ball" in src[0]
    assert re.search(r"Load the 3D view \(\d+ kB\)", pair_page)
    # filmstrip titles are text of the page, not pixels of the picture
    assert pair_page.count('<span style="width: ') >= 4 * (split.K + 2) and "t = 0.5" in pair_page
    index_page = (out / "index.html").read_text()
    assert "<title>Our morphs — Our morphs</title>" in index_page and "<h1>Our morphs</h1>" in index_page
    ours = re.findall(r'<tr data-method="([\w-]+)-[0-9a-f]{8}" class="ours">', index_page)
    assert ours == ["splat-ball"] and 'href="metrics.html"' in index_page
    assert ".mp4" in pair_page and "ssim_to_a" in pair_page and "delta_e_steps" in pair_page
    assert "ghosting_per_t" in pair_page
    svg = next((out / "assets" / "plots" / split.id).glob("*-ssim_to_a.svg")).read_text()
    assert "<svg" in svg and "Cross-fade" in svg and "ideal" in svg
    method = next(out.glob("method-crossfade-*.html")).read_text()
    assert "licence" in method and "image-pair" in method and "time per pair" in method


def _chromium(url: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=3000",
            *extra,
            url,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_pages_load_in_chromium_without_errors_and_tables_sort(site):
    need_chromium()
    out, index, split = site
    for page in [
        "index.html",
        f"split-{split.id}.html",
        f"pair-{split.id}-{split.pairs[0].id}.html",
        next(out.glob("method-cut-*.html")).name,
    ]:
        r = _chromium((out / page).as_uri(), "--dump-dom")
        console = [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln]
        assert not console, (page, console)
        assert 'data-ready="true"' in r.stdout, page
        assert 'data-broken-images="0"' in r.stdout, (page, re.findall(r'data-broken-images="\d+"', r.stdout))
    # sorting: by ghosting, ascending, the cut (0) comes before the cross-fade; descending the other way
    table = out / f"split-{split.id}.html"
    order = {}
    for direction in ("asc", "desc"):
        dom = _chromium(table.as_uri() + f"#sort=ghosting:{direction}", "--dump-dom").stdout
        main_table = dom.split('id="table-main"', 1)[1].split("</table>", 1)[0]
        order[direction] = re.findall(r'<tr data-method="([\w-]+)-[0-9a-f]{8}"', main_table)
        assert f'data-sorted-by="ghosting:{direction}"' in dom
    assert order["asc"].index("cut") < order["asc"].index("crossfade")  # ghosting 0.02 before 0.2
    assert order["desc"].index("crossfade") < order["desc"].index("cut")
    assert sorted(order["asc"]) == sorted(order["desc"]) == ["crossfade", "cut", "splat-ball", "their-cut"]
    shot = artefacts_dir() / "site-index.png"
    shot.unlink(missing_ok=True)
    _chromium(index.as_uri(), f"--screenshot={shot}", "--window-size=1280,900")
    assert shot.is_file() and shot.stat().st_size > 10_000


def test_the_pair_page_loads_its_3d_view_on_demand_and_the_slider_moves_it(site, tmp_path):
    out, _, split = site
    page = out / f"pair-{split.id}-{split.pairs[0].id}.html"
    with Browser(downloads=tmp_path / "dl") as b:
        pg = b.page(page.as_uri(), 1280, 1600)
        pg.wait("document.body.dataset.ready === 'true'")
        assert pg.js("document.querySelectorAll('.tmv-host canvas').length") == 0  # nothing loaded yet
        pg.js("document.querySelector('.tmv-load').click()")
        pg.wait("document.querySelector('.tmv-host').dataset.ready === 'true'")
        pg.js(f"document.querySelector('.tmv-host').texmorphViewer.setK({split.K // 2})")
        pg.wait(f"document.querySelector('.tmv-host').dataset.k === '{split.K // 2}'")
        assert pg.js("document.querySelector('.tmv-tlabel').textContent").startswith("t = 0.50")
        pg.screenshot(artefacts_dir() / "site-pair.png")
        assert not b.console, b.console


@pytest.mark.skipif(
    shutil.which("pdflatex") is None,
    reason="pdflatex not installed (apt: texlive-latex-base texlive-latex-recommended); .ci/run installs it as root",
)
def test_paper_tables_compile_and_strips_are_written(site, tmp_path):
    import json

    out_site, _, split = site
    runs = out_site.parent / "runs"
    # an ablation row, as the semmorph3d variants declare it (ablation_of), from the cut's results
    ab = json.loads(next(runs.glob("cut/*/results.json")).read_text())
    ab["method"].update(id="cut-no-switch", name="Cut w/o switch", ablation_of="cut")
    (runs / "cut-no-switch" / split.id).mkdir(parents=True)
    (runs / "cut-no-switch" / split.id / "results.json").write_text(json.dumps(ab))
    paper = tmp_path / "paper"
    assert (
        main(
            ["leaderboard", str(runs), "--paper", str(paper), "--strips", split.pairs[0].id, "--split", str(split.root)]
        )
        == 0
    )
    t2, t3 = (paper / "table2.tex").read_text(), (paper / "table3.tex").read_text()
    assert "Cross-fade" in t2 and "Cut w/o switch" not in t2 and r"\toprule" in t2 and "MSE-SSIM" in t2
    assert "Cut w/o switch" in t3 and "Hard cut" in t3 and "Cross-fade" not in t3
    proc = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "tables.tex"],
        cwd=paper,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert (paper / "tables.pdf").stat().st_size > 1000
    strip = paper / f"strip-{split.id}-{split.pairs[0].id}"
    assert strip.with_suffix(".png").is_file() and strip.with_suffix(".pdf").read_bytes()[:4] == b"%PDF"
