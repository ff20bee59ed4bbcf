"""The user's path on the real, Mitsuba-rendered `test` split, through the real CLI."""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from texmorph_testing import texmorph_cli

pytestmark = pytest.mark.slow


def independent_crossfade(export: Path, pred: Path) -> None:
    """A third party's cross-fade: reads only the exported files (json, PIL, numpy; no texmorph)."""
    split = json.loads((export / "split.json").read_text())
    pred.mkdir()
    for pair in split["pairs"]:
        cams = json.loads((export / pair["id"] / "eval" / "cameras.json").read_text())["cameras"]
        for cam in cams:
            a = np.asarray(Image.open(export / pair["id"] / "eval" / "source" / f"{cam}.png"), np.float64) / 255
            b = np.asarray(Image.open(export / pair["id"] / "eval" / "target" / f"{cam}.png"), np.float64) / 255
            for k, t in enumerate(split["times"]):
                alpha = (1 - t) * a[..., 3:] + t * b[..., 3:]
                prem = (1 - t) * a[..., 3:] * a[..., :3] + t * b[..., 3:] * b[..., :3]
                rgb = np.where(alpha > 0, prem / np.maximum(alpha, 1e-12), 0)
                out = np.clip(np.rint(np.concatenate([rgb, alpha], -1) * 255), 0, 255).astype(np.uint8)
                (pred / pair["id"] / cam).mkdir(parents=True, exist_ok=True)
                Image.fromarray(out, "RGBA").save(pred / pair["id"] / cam / f"{k:03d}.png")
    (pred / "predictions.json").write_text(
        json.dumps(
            {
                "format": "texmorph-predictions",
                "format_version": 1,
                "split": split["id"],
                "times": split["times"],
                "track": "image-pair",
                "method": {"id": "my-crossfade", "name": "Independent cross-fade"},
            }
        )
    )


def test_eval_export_score_leaderboard(test_split, texmorph_home, tmp_path):
    env = {"TEXMORPH_HOME": str(texmorph_home)}
    runs = tmp_path / "runs"

    r = texmorph_cli("eval", "--method", "crossfade", "--split", "test", "--out", str(runs), env=env)
    assert r.returncode == 0, r.stderr
    assert "Cross-fade [image-pair] on test" in r.stdout and "MSE-SSIM" in r.stdout
    res = json.loads((runs / "crossfade" / "test" / "results.json").read_text())
    assert res["format"] == "texmorph-results" and res["split"]["sha256"] == test_split.sha256
    assert set(res["per_pair"]) == {p.id for p in test_split.pairs} and not res["pairs_failed"]
    assert res["metrics"]["mse_ssim"] == {
        "version": "1",
        "higher_is_better": False,
        "aggregation": "mean",
        "label": "MSE-SSIM",
        "latex": "MSE-SSIM",
        "fmt": ".3f",
        "unit": "",
        "description": "Structural stability: mean squared deviation of "
        "SSIM(F[k], GA/GB) from the ideal linear trajectory",
    }
    assert res["aggregate"]["endpoint_psnr"] >= 99  # the cross-fade reproduces its endpoints exactly

    again = texmorph_cli("eval", "--method", "crossfade", "--split", "test", "--out", str(runs), env=env)
    assert again.returncode == 0 and "resumed: 2 finished pair(s)" in again.stderr
    assert "(unchanged)" in again.stdout

    r = texmorph_cli("eval", "--method", "cut", "--split", "test", "--out", str(runs), "--no-progress", env=env)
    assert r.returncode == 0, r.stderr
    cut = json.loads((runs / "cut" / "test" / "results.json").read_text())
    assert cut["aggregate"]["delta_e_max"] > res["aggregate"]["delta_e_max"]
    assert cut["aggregate"]["mse_ssim"] > res["aggregate"]["mse_ssim"]
    assert res["aggregate"]["ghosting"] > cut["aggregate"]["ghosting"]  # what ghosting is for

    export = tmp_path / "export"
    r = texmorph_cli("export", "--split", "test", "--out", str(export), env=env)
    assert r.returncode == 0, r.stderr
    assert (export / "README.txt").is_file()
    assert json.loads((export / "split.json").read_text())["sha256"] == test_split.sha256
    pred = tmp_path / "pred"
    independent_crossfade(export, pred)
    ours_dir = runs / "crossfade" / "test" / "predictions"
    worst = max(
        int(
            np.abs(
                np.asarray(Image.open(f), np.int16) - np.asarray(Image.open(ours_dir / f.relative_to(pred)), np.int16)
            ).max()
        )
        for f in pred.rglob("*.png")
    )
    assert worst <= 1  # the two cross-fades agree up to 8-bit rounding (in fact exactly, both round once)
    r = texmorph_cli("score", str(pred), "--split", "test", env=env)
    assert r.returncode == 0, r.stderr
    theirs = json.loads((pred / "results.json").read_text())
    for metric, ours in res["aggregate"].items():
        if metric in ("seconds", "peak_memory_mb"):
            continue
        # optical flow amplifies a 1/255 difference (ΔE max moves by ~0.5 %), hence equal frames above
        assert theirs["aggregate"][metric] == pytest.approx(ours, rel=1e-6, abs=1e-9), metric
    r = texmorph_cli("score", str(pred), "--split", "test", env=env)
    assert r.returncode == 2 and "--overwrite" in r.stderr

    md = texmorph_cli("leaderboard", str(tmp_path), "--format", "markdown")
    assert md.returncode == 0, md.stderr
    assert "Cross-fade" in md.stdout and "Hard cut" in md.stdout and "**" in md.stdout and "↓" in md.stdout
    tex = texmorph_cli("leaderboard", str(tmp_path), "--format", "latex")
    assert "\\toprule" in tex.stdout and "\\bottomrule" in tex.stdout
    csv = texmorph_cli("leaderboard", str(tmp_path), "--format", "csv")
    assert csv.stdout.count("\n") >= 4  # header + crossfade, cut, independent cross-fade


def test_build_and_listing(texmorph_home, test_split, tmp_path):
    r = texmorph_cli("ls", "splits")
    assert r.returncode == 0 and "test" in r.stdout and "mini" in r.stdout and "broken" not in r.stdout
    r = texmorph_cli("build", "--split", "test", "--data-dir", str(texmorph_home))
    assert r.returncode == 0 and test_split.sha256 in r.stdout  # already built: reused, same hash
    from texmorph.splits import verify_split

    assert verify_split(test_split.root) == test_split.sha256


def test_test_method_on_builtins(texmorph_home, test_split):
    for method in ("crossfade", "cut", "flow-morph"):
        r = texmorph_cli("test-method", method, "--data-dir", str(texmorph_home))
        assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout + r.stderr
