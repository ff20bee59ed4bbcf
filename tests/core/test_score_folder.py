"""`texmorph score` runs exactly the code the end of `texmorph eval` runs (texmorph.scorefolder.score_folder):
the same predictions give the same results, but for when and where they were computed."""

import json

from texmorph.cli import main

#: what legitimately differs between a run's results and a submission's: the date, and the device, which
#: `eval` knows and a predictions folder does not say
WHEN_AND_WHERE = ("date", "env")


def _science(path):
    doc = json.loads(path.read_text())
    return {k: v for k, v in doc.items() if k not in WHEN_AND_WHERE}, doc


def test_eval_and_score_of_the_same_predictions_write_the_same_results(tiny_split, tiny_split_dir, tmp_path, capsys):
    runs = tmp_path / "runs"
    args = ["--split", str(tiny_split_dir), "--metrics", "mse_ssim,endpoint_psnr,seconds", "--no-progress"]
    assert main(["eval", "--method", "crossfade", "--out", str(runs), *args]) == 0
    run = runs / "crossfade" / tiny_split.id
    assert main(["score", str(run / "predictions"), "--out", str(tmp_path / "scored.json"), *args]) == 0
    (evaluated, eval_doc), (scored, score_doc) = _science(run / "results.json"), _science(tmp_path / "scored.json")
    assert set(evaluated["per_pair"]) == {p.id for p in tiny_split.pairs} and not evaluated["pairs_failed"]
    assert scored == evaluated  # per pair, aggregate, method record and config, metric versions, seconds
    assert (
        eval_doc["env"] == {**score_doc["env"], "device": "cpu"} and score_doc["env"]["device"] == "unknown (submitted)"
    )
    assert {p.name for p in (run / "sheets").glob("*.png")} == {
        p.name for p in (tmp_path / "scored-sheets").glob("*.png")
    }
