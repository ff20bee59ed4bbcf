"""Submissions that travel to the tables, and a site that trusts none of its input (#29, #28 §3).

Real runs (cross-fade and cut evaluated on the tiny split), turned into third-party
submissions and bundles the way a submitter makes them (`score`, `pack`), then attacked:
ids that walk out of --out, bundle names that collide or mean "..", edited results, a
multiview claim on frames that are the ground truth. Each attack is refused or flagged, and
nothing is written or deleted outside the site's folder.
"""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest

from texmorph.bundle import pack
from texmorph.cli import main
from texmorph.errors import TexmorphError
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph_leaderboard import LeaderboardWarning, RefusedSubmission, read_bundle, render_leaderboard
from texmorph_leaderboard.site import MARKER, SUBMISSIONS, build_site

METRICS = ["mse_ssim", "delta_e", "ei", "endpoint_psnr", "endpoint_margin", "coverage_min"]


@pytest.fixture(scope="module")
def runs(tiny_split_dir, tmp_path_factory):
    from texmorph.types import Split

    split = Split.load(tiny_split_dir)
    root = tmp_path_factory.mktemp("runs")
    for mid in ("crossfade", "cut"):
        assert not evaluate(
            registry.method(mid), split, root, registry.metric_specs(METRICS), show_progress=False
        ).failed
    return root, split


def submission(runs, dest: Path, source: str = "crossfade", scored: bool = True, **method) -> Path:
    """A third party's predictions folder made from a run's frames: its own method record, scored
    with `texmorph score` (results.json inside) unless ``scored`` is False."""
    root, split = runs
    shutil.copytree(root / source / split.id / "predictions", dest)
    (dest / "results.json").unlink(missing_ok=True)
    m = json.loads((dest / "predictions.json").read_text())
    track = method.pop("track", None)
    if track:
        m["track"] = track
    m["method"] = {**m["method"], **method}
    (dest / "predictions.json").write_text(json.dumps(m))
    if scored:
        assert (
            main(["score", str(dest), "--split", str(split.root), "--metrics", ",".join(METRICS), "--no-progress"]) == 0
        )
    return dest


def edit_results(folder: Path, edit) -> None:
    doc = json.loads((folder / "results.json").read_text())
    edit(doc)
    (folder / "results.json").write_text(json.dumps(doc))


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# ---------------------------------------------------------------------------- the site's folder


def test_an_id_that_walks_out_of_the_site_is_refused_and_nothing_is_written_outside(runs, tmp_path):
    """#29: method.id = "x/../../../ESCAPED" in a results file made `site` write outside --out."""
    root, split = runs
    hostile = tmp_path / "hostile"
    shutil.copytree(root / "cut" / split.id, hostile / "cut")
    edit_results(hostile / "cut", lambda d: d["method"].update(id="x/../../../ESCAPED"))
    before = tree(tmp_path)
    with pytest.raises(TexmorphError, match=r"method.id must be an id matching .*ESCAPED"):
        build_site([hostile], tmp_path / "a" / "b" / "www")
    assert not any("ESCAPED" in p for p in tree(tmp_path)) and tree(tmp_path) - before <= {"a", "a/b", "a/b/www"}
    rc = main(["site", str(hostile), "--out", str(tmp_path / "www2"), "--no-progress"])
    assert rc == 2 and not any("ESCAPED" in p for p in tree(tmp_path))


def test_bundles_named_by_content_never_delete_what_the_site_did_not_write(runs, tiny_split_dir, tmp_path):
    """#29: a bundle named `...tar.gz` made a second `site` run rmtree the whole --out (.git
    included), and `lab.test-crossfade.tar.gz` and `lab.test-cut.tar.gz` extracted to one folder,
    one row silently lost."""
    a = pack(
        submission(runs, tmp_path / "a", "crossfade", id="lab-fade", name="Lab fade"),
        tmp_path / "lab.test-crossfade.tar.gz",
    )
    b = pack(submission(runs, tmp_path / "b", "cut", id="lab-cut", name="Lab cut"), tmp_path / "lab.test-cut.tar.gz")
    dots = tmp_path / "...tar.gz"
    shutil.copyfile(a, dots)
    out = tmp_path / "www"
    (out / ".git").mkdir(parents=True)
    (out / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (out / "notes.txt").write_text("mine")
    for _ in range(2):  # the second run replaces what the first extracted, and only that
        index = build_site([dots, a, b], out, splits=[tiny_split_dir])
        assert (out / ".git" / "HEAD").read_text() == "ref: refs/heads/main\n" and (out / "notes.txt").exists()
        page = index.read_text()
        assert "Lab fade" in page and "Lab cut" in page
    subs = sorted(p.name for p in (out / SUBMISSIONS).iterdir())
    assert subs == sorted([MARKER] + [_sha16(a), _sha16(b)])  # `...` and `a` are one content: one folder


def _sha16(path: Path) -> str:
    from texmorph.hashing import file_sha256

    return file_sha256(path)[:16]


def test_a_submissions_folder_the_site_did_not_make_is_left_alone(runs, tiny_split_dir, tmp_path):
    bundle = pack(submission(runs, tmp_path / "a", id="lab-fade"), tmp_path / "a.tar.gz")
    out = tmp_path / "www"
    (out / SUBMISSIONS / _sha16(bundle)).mkdir(parents=True)
    (out / SUBMISSIONS / _sha16(bundle) / "precious.txt").write_text("not the site's")
    with pytest.raises(TexmorphError, match=f"was not made by `texmorph site` \\(no {MARKER} in it\\)"):
        build_site([bundle], out, splits=[tiny_split_dir])
    assert (out / SUBMISSIONS / _sha16(bundle) / "precious.txt").read_text() == "not the site's"


def test_the_site_does_not_write_through_a_link_in_its_folder(runs, tmp_path):
    root, split = runs
    out = tmp_path / "www"
    outside = tmp_path / "outside"
    outside.mkdir()
    out.mkdir()
    (out / "static").symlink_to(outside, target_is_directory=True)
    with pytest.raises(TexmorphError, match="it is a link"):
        build_site([root], out, splits=[split.root])
    assert not any(outside.iterdir())


# ---------------------------------------------------------------------------- results are not trusted


def test_an_edited_bundle_is_refused_with_its_reason_and_shown_nowhere(runs, tiny_split_dir, tmp_path, capsys):
    """#29: a bundle whose results.json was edited (MSE-SSIM 1.23e-05, predictions_sha256 zeroed) was
    shown in bold as the best row; re-scored it is 0.003."""
    zeroed = submission(runs, tmp_path / "zeroed", id="cheat-zeroed", name="Cheat zeroed")
    edit_results(zeroed, lambda d: (d["aggregate"].update(mse_ssim=1.23e-05), d.update(predictions_sha256="0" * 64)))
    kept = submission(runs, tmp_path / "kept", id="cheat-kept", name="Cheat kept")  # the hash left as it was
    edit_results(kept, lambda d: d["aggregate"].update(mse_ssim=1.23e-05))
    honest = submission(runs, tmp_path / "honest", "cut", id="honest-cut", name="Honest cut")
    bundles = [pack(f, tmp_path / f"{f.name}.tar.gz") for f in (zeroed, kept, honest)]
    out = tmp_path / "www"
    with pytest.warns(LeaderboardWarning, match="refused"):
        index = build_site(bundles, out, splits=[tiny_split_dir])
    page = index.read_text()
    tables = page.split("Refused submissions")[0]
    assert "Honest cut" in tables and "Cheat" not in tables
    assert "zeroed.tar.gz" in page and "records predictions_sha256 &#39;0000000000000000&#39;" in page
    assert "kept.tar.gz" in page and "aggregate mse_ssim: recorded 1.23e-05, re-scored" in page
    assert not (out / SUBMISSIONS / _sha16(bundles[0])).exists()  # a refused bundle's frames are not published
    assert not list(out.glob("method-cheat-*.html"))
    # `leaderboard` reads bundles itself, with the same checks
    rc = main(["leaderboard", *map(str, bundles), "--split", str(tiny_split_dir), "--format", "csv"])
    captured = capsys.readouterr()
    assert rc == 0 and "honest-cut," in captured.out and "cheat" not in captured.out
    assert main(["leaderboard", str(bundles[1]), "--split", str(tiny_split_dir)]) == 2
    err = capsys.readouterr().err
    assert f"submission {str(bundles[1])!r} refused: 1 recorded value(s) differ" in err


def test_a_bundle_row_is_the_re_scored_one_and_needs_no_results_inside(runs, tiny_split_dir, tmp_path):
    root, split = runs
    folder = submission(
        runs,
        tmp_path / "plain",
        "cut",
        scored=False,
        id="their-cut",
        name="Their cut",
        description="A hard cut at t = 0.5, from the lab's own code.",
        paper="https://example.org/p",
        code="https://example.org/c",
        inputs=["endpoints"],
    )
    given = {split.id: split}
    doc = read_bundle(pack(folder, tmp_path / "plain.tar.gz"), tmp_path / "x", given)
    ref = json.loads((root / "cut" / split.id / "results.json").read_text())
    assert doc["aggregate"]["mse_ssim"] == pytest.approx(ref["aggregate"]["mse_ssim"], rel=1e-9)
    assert doc["rescored"]["recorded_results"] is False and doc["_path"] == str(tmp_path / "plain.tar.gz")
    # the card comes from the submission, not from this process's registry (which has no 'their-cut')
    index = build_site([tmp_path / "plain.tar.gz"], tmp_path / "www", splits=[tiny_split_dir])
    card = next(index.parent.glob("method-their-cut-*.html")).read_text()
    assert "A hard cut at t = 0.5, from the lab&#39;s own code." in card
    assert '<a href="https://example.org/c">' in card and '<a href="https://example.org/p">' in card
    assert "the ground-truth endpoint images at each evaluation camera (declared: endpoints)" in card
    assert "re-scored here from the frames of the submitted bundle plain.tar.gz" in card


def test_a_bundle_whose_split_is_not_here_is_refused_not_trusted(runs, tmp_path, monkeypatch):
    monkeypatch.setenv("TEXMORPH_HOME", str(tmp_path / "empty-home"))
    bundle = pack(submission(runs, tmp_path / "a", id="lab-fade"), tmp_path / "a.tar.gz")
    with pytest.raises(RefusedSubmission, match="its frames cannot be re-scored here: .*'tiny'"):
        read_bundle(bundle, tmp_path / "x")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LeaderboardWarning)
        with pytest.raises(TexmorphError, match="no texmorph results found .*\n  submission .*a.tar.gz.* refused"):
            render_leaderboard(bundle)


def test_a_multiview_claim_on_ground_truth_frames_is_flagged(runs, tiny_split_dir, tmp_path):
    """#29: a multiview submission whose end frames are the held-out evaluation images (PSNR 100 dB)
    was accepted as a 3D method. The cross-fade's end frames are exactly those images."""
    bundle = pack(
        submission(
            runs,
            tmp_path / "copy",
            id="copycat",
            name="Copycat",
            track="multiview",
            inputs=["source_views", "target_views"],
        ),
        tmp_path / "copy.tar.gz",
    )
    md = render_leaderboard([bundle, runs[0]], splits=[tiny_split_dir])
    rows = {ln.split(" | ")[0].lstrip("| "): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert rows["Copycat ¶"] and not any("¶" in k for k in rows if not k.startswith("Copycat"))
    index = build_site([bundle], tmp_path / "www", splits=[tiny_split_dir])
    card = next(index.parent.glob("method-copycat-*.html")).read_text()
    assert "reproduce the held-out evaluation images" in card


def test_leaderboard_finds_what_score_wrote_beside_a_bundle(runs, tiny_split_dir, tmp_path, capsys):
    """#28: `score X.tar.gz` writes X.results.json beside it; `leaderboard DIR` did not find it."""
    subs = tmp_path / "subs"
    subs.mkdir()
    bundle = pack(submission(runs, tmp_path / "a", scored=False, id="lab-fade"), subs / "lab.tar.gz")
    assert main(["score", str(bundle), "--split", str(tiny_split_dir), "--metrics", "mse_ssim", "--no-progress"]) == 0
    assert (subs / "lab.results.json").is_file() and (subs / "lab.results-sheets").is_dir()
    capsys.readouterr()
    assert main(["leaderboard", str(subs), "--format", "csv", "--metrics", "mse_ssim"]) == 0
    assert capsys.readouterr().out.splitlines()[1].startswith("lab-fade,")
