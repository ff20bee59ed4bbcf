"""Exit codes and messages for careless input (#29, "Exit codes and messages"): each is rc 2 and
one line, and nothing is built or rendered on the way to the refusal."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from texmorph.cli import main
from texmorph.registry import registry
from texmorph.runner import evaluate
from test_validate import write_valid_predictions


def _one_line_error(capsys, rc: int, command: str, lines: int = 1) -> str:
    """stderr of a refusal: rc 2, ``texmorph CMD: error: ...``, no traceback, ``lines`` lines
    (a refused bundle lists its problems one per line)."""
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err.startswith(f"texmorph {command}: error: ") and "Traceback" not in err, err
    assert len(err.splitlines()) == lines, err
    return err


def test_out_below_a_regular_file_is_bad_input_in_one_line(tiny_split, tiny_split_dir, tmp_path, capsys):
    """#29: `--out` under a regular file gave rc 1 and a traceback (main re-raised OSError)."""
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    err = _one_line_error(capsys, main(["pack", str(pred), "--out", str(afile / "sub.tar.gz")]), "pack")
    assert str(afile) in err and "choose another --out" in err
    rc = main(
        [
            "eval",
            "--method",
            "crossfade",
            "--split",
            str(tiny_split_dir),
            "--out",
            str(afile / "runs"),
            "--metrics",
            "mse_ssim",
            "--no-progress",
        ]
    )
    assert str(afile) in _one_line_error(capsys, rc, "eval")
    runs = tmp_path / "runs"
    evaluate(registry.method("cut"), tiny_split, runs, registry.metric_specs(["mse_ssim"]), show_progress=False)
    rc = main(["site", str(runs), "--out", str(afile / "www"), "--no-progress"])
    assert str(afile) in _one_line_error(capsys, rc, "site")
    assert afile.read_text() == "not a folder"


@pytest.mark.parametrize("command", ["eval", "score", "leaderboard"])
def test_a_metrics_list_that_names_nothing_says_so(tiny_split, tiny_split_dir, tmp_path, capsys, command):
    """#29: `--metrics ,` said "no metrics are registered; is texmorph installed"."""
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    argv = {
        "eval": ["eval", "--method", "crossfade", "--split", str(tiny_split_dir), "--out", str(tmp_path / "r")],
        "score": ["score", str(pred), "--split", str(tiny_split_dir)],
        "leaderboard": ["leaderboard", str(tmp_path)],
    }[command]
    err = _one_line_error(capsys, main(argv + ["--metrics", ","]), command)
    assert "',' names no id" in err and "mse_ssim,delta_e" in err and "registered" not in err
    assert not (tmp_path / "r").exists() and not (pred / "results.json").exists()


def test_morph_refuses_a_bad_seed_and_an_image_pair_method_before_rendering(tmp_path, capsys):
    """#29: `morph procedural:apple:notanint` gave rc 3; `morph --method crossfade` refused only after
    103 s of rendering the two objects."""
    home = tmp_path / "home"
    rc = main(
        [
            "morph",
            "procedural:apple:notanint",
            "procedural:pear",
            "--out",
            str(tmp_path / "o"),
            "--data-dir",
            str(home),
            "--no-progress",
        ]
    )
    err = _one_line_error(capsys, rc, "morph")
    assert "SEED a whole number" in err and "'notanint'" in err
    rc = main(
        [
            "morph",
            "procedural:apple",
            "procedural:pear",
            "--method",
            "crossfade",
            "--out",
            str(tmp_path / "o"),
            "--data-dir",
            str(home),
            "--no-progress",
        ]
    )
    err = _one_line_error(capsys, rc, "morph")
    assert "is on the image-pair track" in err and "semmorph3d" in err
    assert not home.exists() and not (tmp_path / "o").exists()  # nothing rendered, nothing written


def test_build_of_a_damaged_split_refuses_and_names_force(test_split, tmp_path, capsys):
    """#29: `build --split test` on a damaged split said rc 0 and printed the recorded hash."""
    home = tmp_path / "home"
    root = home / "splits" / test_split.root.name
    shutil.copytree(test_split.root, root)
    assert main(["build", "--split", "test", "--data-dir", str(home), "--no-progress"]) == 0
    assert "already built; its files match its sha256" in capsys.readouterr().err
    gt = root / test_split.pairs[0].id / "eval" / "target" / f"{next(iter(test_split.pairs[0].cameras))}.png"
    os.chmod(gt, 0o644)
    gt.write_bytes(gt.read_bytes()[:-30] + bytes(30))
    err = _one_line_error(capsys, main(["build", "--split", "test", "--data-dir", str(home), "--no-progress"]), "build")
    assert "does not match its recorded sha256" in err and str(gt.relative_to(root)) in err
    assert "texmorph build --split test --force" in err


def test_verify_of_a_run_folder_does_not_build_its_split(test_split, tmp_path, capsys):
    """#29: `verify RUNFOLDER` built a missing split silently (minutes of rendering), then verified it."""
    out = evaluate(
        registry.method("crossfade"),
        test_split,
        tmp_path / "runs",
        registry.metric_specs(["mse_ssim"]),
        show_progress=False,
    )
    run = out.results_path.parent
    assert json.loads((run / "run.json").read_text())["split"]["id"] == "test"
    empty = tmp_path / "empty-home"
    err = _one_line_error(capsys, main(["verify", str(run), "--data-dir", str(empty)]), "verify")
    assert "split 'test' is not built; run `texmorph build --split test`" in err
    err = _one_line_error(capsys, main(["verify", "test", "--data-dir", str(empty)]), "verify")
    assert "is not built" in err
    assert not (empty / "splits").exists()
    assert main(["verify", str(run), "--split", str(test_split.root)]) == 0


def test_score_of_a_bundle_with_a_frame_folder_below_a_file_is_one_line(tiny_split, tiny_split_dir, tmp_path, capsys):
    """The same refusal through `validate` (the bundle tests cover `score`): rc 2, one line, the bundle named."""
    import io
    import tarfile

    from texmorph.bundle import pack

    sub = pack(write_valid_predictions(tiny_split, tmp_path / "pred"), tmp_path / "sub.tar.gz")
    bad = tmp_path / "bad.tar.gz"
    with tarfile.open(sub) as tin, tarfile.open(bad, "w:gz") as tout:
        for info in tin:
            data = tin.extractfile(info).read() if info.isreg() else None
            if info.name == "manifest.json":
                m = json.loads(data)
                m["files"]["predictions"] = {"size": 1, "sha256": "0" * 64}
                data = json.dumps(m).encode()
                info.size = len(data)
                tout.addfile(info, io.BytesIO(data))
                f = tarfile.TarInfo("predictions")
                f.size = 1
                tout.addfile(f, io.BytesIO(b"x"))
                continue
            tout.addfile(info, io.BytesIO(data) if data is not None else None)
    err = _one_line_error(capsys, main(["validate", str(bad), "--split", str(tiny_split_dir)]), "validate", lines=3)
    assert str(bad) in err and "member 'predictions' is a file" in err
    assert Path(tmp_path / "pred").is_dir()
