"""The user-study kit: Bradley-Terry and Fleiss' kappa against hand-computed values, answers checked as
input from strangers, and the round trip in headless Chromium: a study generated from real runs on
the tiny split, scripted participants clicking through it, their downloaded answers scored to the
ranking they were scripted with, and the scores joined to the leaderboard as User columns."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from texmorph.cli import main
from texmorph.errors import TexmorphError
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph.types import Split
from texmorph_browser import Browser, artefacts_dir
from texmorph_leaderboard import render_leaderboard
from texmorph_leaderboard.study import bradley_terry, build_study, fleiss_kappa, score_answers

sys.path.insert(0, str(Path(__file__).resolve().parent))
from splat_method import SPEC as SPLAT_BALL  # noqa: E402


def test_bradley_terry_matches_hand_computed_strengths():
    # two methods, 3 wins to 1: p = 3/4 and 1/4 (the MLE is the share of wins)
    assert bradley_terry(np.array([[0, 3], [1, 0]]), prior=0).round(6).tolist() == [0.75, 0.25]
    # a consistent order of three: strengths in that order, summing to 1
    w = np.array([[0, 4, 4], [1, 0, 4], [1, 1, 0]])
    p = bradley_terry(w, prior=0)
    assert p[0] > p[1] > p[2] and abs(p.sum() - 1) < 1e-12
    # the MLE equations hold: wins_i = sum_j n_ij p_i / (p_i + p_j)
    n = w + w.T
    np.testing.assert_allclose(w.sum(1), (n * p[:, None] / (p[:, None] + p[None, :])).sum(1), rtol=1e-6)
    # a method that never wins: 0 without the prior (no MLE), small but positive with it
    q = bradley_terry(np.array([[0, 5], [0, 0]]))
    assert 0 < q[1] < 0.02 and q[0] > 0.98


def test_fleiss_kappa_matches_hand_computed_values():
    # items rated by three raters: (2, 1), (3, 0), (0, 3): P = (1/3 + 1 + 1) / 3 = 7/9, Pe = (5/9)^2 + (4/9)^2
    kappa, observed = fleiss_kappa(np.array([[2, 1], [3, 0], [0, 3]]))
    assert observed == pytest.approx(7 / 9) and kappa == pytest.approx((7 / 9 - 41 / 81) / (1 - 41 / 81))
    assert fleiss_kappa(np.array([[1, 1], [1, 1]]))[0] == pytest.approx(-1.0)  # pairs that always disagree
    assert np.isnan(fleiss_kappa(np.array([[1, 0]]))[0])  # one rater per item: no agreement to measure


@pytest.fixture(scope="module")
def study(tiny_split_dir, tmp_path_factory):
    """Runs of three methods on the tiny split (two pairs), and a study of them."""
    split = Split.load(tiny_split_dir)
    root = tmp_path_factory.mktemp("study")
    metrics = registry.metric_specs(["mse_ssim", "delta_e_max", "ghosting", "coverage"])
    for spec in (registry.method("crossfade"), registry.method("cut"), SPLAT_BALL):
        assert not evaluate(spec, split, root / "runs", metrics, show_progress=False).failed
    index = build_study([root / "runs"], root / "study", repeats=0.34, checks=2, splits=[tiny_split_dir])
    return root, index, json.loads((root / "study" / "study.json").read_text())


@pytest.mark.slow
def test_the_study_is_blind_and_complete(study):
    root, index, doc = study
    # 3 methods, 2 pairs: 3 comparisons per pair; a third of them repeated; 2 checks
    assert len(doc["trials"]) == 6 and len(doc["repeats"]) == 3 and len(doc["checks"]) == 2
    assert [c["id"] for c in doc["criteria"]] == ["structure", "texture", "edges", "overall"]
    page_data = (root / "study" / "study-data.js").read_text()
    for key, sysrec in doc["systems"].items():  # the page and its file names know aliases only
        assert sysrec["method"] not in page_data and key not in page_data
        assert sysrec["alias"] in page_data
    names = [p.name for p in (root / "study" / "media").rglob("*") if p.is_file()]
    assert all(n.startswith("s") for n in names) and len(names) == 3 * 2 * 2  # animation and still per method/pair
    with pytest.raises(TexmorphError, match="expected distinct criteria among structure, texture, edges, overall"):
        build_study([root / "runs"], root / "other", criteria=["looks"])
    with pytest.raises(TexmorphError, match="--methods nope: no run of that method"):
        build_study([root / "runs"], root / "other", methods=["nope"])


def _participant(page, study_doc: dict, order: list[str], cheat: bool, shot: Path | None = None) -> int:
    """Click through the study preferring methods in ``order`` (first best) on every criterion; a
    cheater prefers the frozen copy in the attention checks. Returns the number of trials seen."""
    rank = {v["alias"]: order.index(v["method"]) for v in study_doc["systems"].values()}
    sides = (
        "(() => { const s = id => { const f = document.getElementById(id).getAttribute('src').split('/').pop();"
        " return f.endsWith('-still.png') ? 'frozen' : f.replace('.webp', ''); };"
        " return [s('img-left'), s('img-right')]; })()"
    )
    page.wait("!!document.getElementById('start')")
    page.js("document.getElementById('start').click()")
    n = 0
    while True:
        page.wait("!!document.getElementById('img-left') || document.body.dataset.done === 'true'")
        if page.js("document.body.dataset.done === 'true'"):
            return n
        left, right = page.js(sides)
        if "frozen" in (left, right):
            best = ("left" if left == "frozen" else "right") if cheat else ("right" if left == "frozen" else "left")
        else:
            best = "left" if rank[left] < rank[right] else "right"
        assert page.js("document.getElementById('next').disabled") is True  # nothing answered yet
        if shot is not None and n == 2:
            page.js("document.querySelectorAll('.question input[value=left]')[0].click()")
            page.screenshot(shot)
        page.js(
            f"document.querySelectorAll('.question input[value={best}]').forEach(i => i.click());"
            "document.getElementById('next').click()"
        )
        n += 1


@pytest.mark.slow
def test_scripted_participants_click_through_and_their_answers_score_to_their_ranking(study, tmp_path):
    root, index, doc = study
    order = ["splat-ball", "crossfade", "cut"]
    answers = tmp_path / "answers"
    with Browser(downloads=answers) as b:
        for pid, cheat in (("p01", False), ("p02", False), ("p03", False), ("cheat", True)):
            page = b.page(index.as_uri() + f"?pid={pid}", 1280, 900)
            seen = _participant(page, doc, order, cheat, artefacts_dir() / "study-trial.png" if pid == "p01" else None)
            assert seen == 6 + 3 + 2
            for _ in range(100):  # the download is written by the browser
                if (answers / f"answers-{pid}.json").is_file():
                    break
                time.sleep(0.1)
        assert not b.console, b.console
    files = sorted(answers.glob("answers-*.json"))
    assert [f.name for f in files] == ["answers-cheat.json", "answers-p01.json", "answers-p02.json", "answers-p03.json"]
    # each participant saw their own order: the seeded shuffles differ
    seqs = [[a["trial"] for a in json.loads(f.read_text())["answers"]] for f in files]
    assert len({tuple(s) for s in seqs}) == 4
    out = tmp_path / "results.json"
    assert (
        main(
            [
                "study-score",
                str(answers),
                "--study",
                str(root / "study" / "study.json"),
                "--out",
                str(out),
                "--bootstrap",
                "200",
            ]
        )
        == 0
    )
    res = json.loads(out.read_text())
    assert res["participants"]["included"] == ["p01", "p02", "p03"] and res["participants"]["excluded"] == ["cheat"]
    assert res["attention"] == {"checks": 8, "failed": 2, "share_failed": 0.25}
    key = {v["method"]: k for k, v in res["systems"].items()}
    for c in res["criteria"]:
        s = {m: res["scores"][c][key[m]] for m in order}
        assert s["splat-ball"]["score"] > s["crossfade"]["score"] > s["cut"]["score"], (c, s)
        assert s["splat-ball"]["win_share"] == 1.0 and s["cut"]["win_share"] == 0.0
        lo, hi = s["splat-ball"]["ci95"]
        assert lo <= s["splat-ball"]["score"] <= hi
        assert res["agreement"][c]["fleiss_kappa"] == pytest.approx(1.0) and res["agreement"][c]["items"] == 6
        assert res["consistency"][c] == {"same": 9, "repeats": 9, "share": 1.0}
    # the scores join the leaderboard as User columns (best bold, the row of each method)
    md = render_leaderboard([root / "runs"], study=res)
    head = md.splitlines()[0]
    assert "User structure ↑" in head and "User overall ↑" in head
    row = [c.strip() for c in next(ln for ln in md.splitlines() if ln.startswith("| Splat ball")).split("|")[1:-1]]
    user = row[-4:]
    assert all(c.startswith("**") for c in user), row  # best of the column
    assert float(user[-1].strip("*")) == pytest.approx(res["scores"]["overall"][key["splat-ball"]]["score"], abs=0.005)
    assert "User: the Bradley-Terry score" in md
    from texmorph_leaderboard.site import build_site

    index = build_site([root / "runs"], tmp_path / "www", study=res).read_text()
    assert "User overall" in index and index.count('<th data-col="user_') == 4
    # answers tampered with are refused, naming the file and what is wrong
    tampered = json.loads(files[1].read_text())
    tampered["answers"][0]["left"] = tampered["answers"][0]["right"]
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "a.json").write_text(json.dumps(tampered))
    with pytest.raises(TexmorphError, match=r"answers\[0\]: sides"):
        score_answers([tmp_path / "bad"], root / "study" / "study.json")
    tampered = json.loads(files[1].read_text())
    tampered["study_sha256"] = "0" * 64
    (tmp_path / "bad" / "a.json").write_text(json.dumps(tampered))
    with pytest.raises(TexmorphError, match="answers to another study"):
        score_answers([tmp_path / "bad"], root / "study" / "study.json")
    tampered = json.loads(files[1].read_text())
    del tampered["answers"][1]["choices"]["edges"]
    (tmp_path / "bad" / "a.json").write_text(json.dumps(tampered))
    with pytest.raises(TexmorphError, match=r"answers\[1\]: choices must answer each of"):
        score_answers([tmp_path / "bad"], root / "study" / "study.json")
    with pytest.raises(TexmorphError, match="answered twice"):
        score_answers([files[1], files[1]], root / "study" / "study.json")
    with pytest.raises(TexmorphError, match="every participant failed more than 0 attention check"):
        score_answers([files[0]], root / "study" / "study.json")
