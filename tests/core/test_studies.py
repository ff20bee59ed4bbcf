"""`texmorph eval --seeds`, `--sweep` and `texmorph leaderboard --compare` on the real `test` split.

The seeded method is a cross-fade whose intermediate frames are shown at a time jittered by a seeded
offset of at most ``jitter``: with jitter 0 every seed renders the same frames (the CI over identical
seeds is zero-width), with jitter > 0 the seeds differ, and each seed's sequence is further from the
ideal trajectory than the cross-fade's, so the comparison has a known sign.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from texmorph import MethodSpec
from texmorph.cli import main
from texmorph.imageio import read_rgba
from texmorph.registry import registry

METRICS = "mse_ssim,mse_ssim_paper,ssim_ab,ei,ghosting,coverage_min,endpoint_psnr,seconds"


@dataclass(frozen=True)
class JitterConfig:
    seed: int = 0  # draws each intermediate frame's time offset
    jitter: float = 0.0  # the largest offset


class JitteredCrossfade:
    """An image-pair method with a seed: the cross-fade at t + jitter * u, u uniform in [-1, 1] drawn from
    (seed, frame), for the intermediate frames."""

    def __init__(self, spec, config):
        self.config = config

    def prepare(self, inputs, workdir, progress):
        self.inputs = inputs
        self.ends = {
            cid: (read_rgba(a, dtype=np.float64), read_rgba(b, dtype=np.float64))
            for cid, (a, b) in inputs.endpoints.items()
        }

    def render(self, camera, t):
        from texmorph_methods.image_pair import premultiplied_blend

        a, b = self.ends[self.inputs.camera_id(camera)]
        if 0.0 < t < 1.0:
            u = np.random.default_rng([self.config.seed, int(round(t * 1000))]).uniform(-1.0, 1.0)
            t = min(1.0, max(0.0, t + self.config.jitter * u))
        return premultiplied_blend(a, b, t)

    def summary(self):
        # a report as SemMorph3D's training writes one, with a known value: the sweep's share table averages it
        return {"grad_norm_ratio": {"jitter": self.config.jitter + self.config.seed}}


SPEC = MethodSpec(
    id="jitter-test",
    name="Jittered cross-fade",
    version="1",
    description="test method",
    track="image-pair",
    implementation=f"{__name__}:JitteredCrossfade",
    inputs=("endpoints",),
    config=JitterConfig,
)


@pytest.fixture(autouse=True)
def registered():
    registry.methods.add(SPEC)
    yield
    registry.methods.remove(SPEC.id)


def _eval(split, out, *args) -> int:
    return main(["eval", "--split", str(split.root), "--out", str(out), "--metrics", METRICS, "--no-progress", *args])


def _doc(path: Path) -> dict:
    return json.loads(path.read_text())


def test_seeds_are_refused_for_a_method_without_a_seed(test_split, home_env, tmp_path, capsys):
    assert _eval(test_split, tmp_path, "--method", "crossfade", "--seeds", "0,1") == 2
    err = capsys.readouterr().err
    assert "method 'crossfade' has no config field 'seed'" in err and "options: space" in err
    assert not (tmp_path / "crossfade").exists()
    for bad in ("0,x", "1,1", ","):
        assert _eval(test_split, tmp_path, "--method", "jitter-test", "--seeds", bad) == 2
    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--seeds", "0,1", "--set", "seed=2") == 2
    assert "--seeds both set the seed" in capsys.readouterr().err


@pytest.mark.slow
def test_seeds_write_one_results_file_with_every_seed_and_resume(test_split, home_env, tmp_path, capsys):
    from texmorph_leaderboard import table

    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--set", "jitter=0.3", "--seeds", "0,1,2") == 0
    printed = capsys.readouterr().out
    assert "x 3 seeds" in printed and "95 % CI" in printed
    root = tmp_path / "jitter-test" / test_split.id
    assert sorted(p.name for p in root.glob("seed-*")) == ["seed-0", "seed-1", "seed-2"]
    assert not any((root / f"seed-{s}" / "results.json").exists() for s in range(3))  # one results file
    doc = _doc(root / "results.json")
    assert doc["format_version"] == 2 and doc["seeds"] == [0, 1, 2] and doc["method"]["config"]["seed"] == [0, 1, 2]
    pid = test_split.pairs[0].id
    per_seed = [doc["per_seed"][str(s)]["per_pair"][pid]["mse_ssim"] for s in range(3)]
    assert len(set(per_seed)) == 3  # the seeds differ
    assert doc["per_pair"][pid]["mse_ssim"] == pytest.approx(np.mean(per_seed)) and doc["per_pair"][pid]["seeds"] == 3
    assert doc["aggregate"]["mse_ssim"] == pytest.approx(
        np.mean([doc["per_pair"][p.id]["mse_ssim"] for p in test_split.pairs])
    )
    lo, hi = doc["ci"]["intervals"]["mse_ssim"]
    assert lo < doc["aggregate"]["mse_ssim"] < hi
    assert "coverage_min" not in doc["ci"]["intervals"] and "ssim_ab" not in doc["ci"]["intervals"]
    for s in range(3):
        assert json.loads((root / f"seed-{s}" / "run.json").read_text())["config"]["seed"] == s
    # the leaderboard shows the mean with its interval, and pairs x seeds
    md = table([dict(doc, _path=str(root / "results.json"))], "markdown", ["mse_ssim", "ssim_ab", "coverage_min"])
    assert "Pairs × seeds" in md and f"| {len(test_split.pairs)} × 3 |" in md and " ± " in md
    assert "| s\\_AB |" in md  # no arrow: a figure of the pair
    # resumable: the same command reuses every seed's pairs
    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--set", "jitter=0.3", "--seeds", "0,1,2") == 0
    err = capsys.readouterr().err
    assert err.count("seed ") >= 3 and "resumed" in err
    # a plain run into the same folder is refused, as any run of another config
    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--set", "jitter=0.3") == 2
    assert "holds a run with a different config" in capsys.readouterr().err


def test_identical_seeds_give_a_zero_width_interval(test_split, home_env, tmp_path, capsys):
    pid = test_split.pairs[0].id
    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--seeds", "0,1,2", "--pairs", pid) == 0
    doc = _doc(tmp_path / "jitter-test" / test_split.id / "results.json")
    for m in ("mse_ssim", "mse_ssim_paper", "ei", "ghosting", "endpoint_psnr"):
        lo, hi = doc["ci"]["intervals"][m]
        assert lo == hi == doc["aggregate"][m], m
    lo, hi = doc["ci"]["intervals"]["seconds"]  # the time of each run is its own
    assert lo <= doc["aggregate"]["seconds"] <= hi
    from texmorph_leaderboard import table

    md = table([doc], "markdown", ["mse_ssim", "ei"])
    assert "± 0.000" in md and "± 0.0 " in md


@pytest.mark.slow
def test_a_sweep_of_two_values_gives_two_rows(test_split, home_env, tmp_path, capsys):
    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--sweep", "jitter=0,0.3") == 0
    out = capsys.readouterr().out
    base = tmp_path / "jitter-test" / test_split.id
    sweep = json.loads((base / "sweep.json").read_text())
    assert sorted(sweep["runs"].values(), key=str) == [{"jitter": "0"}, {"jitter": "0.3"}]
    folders = sorted(p.parent for p in base.glob("*/results.json"))
    assert [p.name for p in folders] == sorted(sweep["runs"]) and len(folders) == 2
    rows = [ln for ln in out.splitlines() if ln.startswith("| Jittered cross-fade")]
    assert len(rows) == 2 and any(r"\[jitter=0.0\]" in r for r in rows) and any(r"\[jitter=0.3\]" in r for r in rows)
    # resumable, and the leaderboard of the folder has the same two rows
    assert _eval(test_split, tmp_path, "--method", "jitter-test", "--sweep", "jitter=0,0.3") == 0
    capsys.readouterr()
    assert main(["leaderboard", str(tmp_path), "--metrics", "mse_ssim"]) == 0
    board = capsys.readouterr().out
    assert len([ln for ln in board.splitlines() if ln.startswith("| Jittered cross-fade")]) == 2
    # with seeds: a row per config, each with its interval
    assert (
        _eval(test_split, tmp_path / "s", "--method", "jitter-test", "--sweep", "jitter=0,0.3", "--seeds", "0,1") == 0
    )
    out = capsys.readouterr().out
    assert out.count(" × 2 |") == 2 and " ± " in out
    # the gradient-share table reads every seed's reports: the mean of jitter + seed over pairs x seeds
    runs = len(test_split.pairs) * 2
    assert f"| jitter=0.0 | {runs} | 0.5000 |" in out and f"| jitter=0.3 | {runs} | 0.8000 |" in out, out
    # bad sweeps are refused before anything runs
    for bad in (
        ["--sweep", "nope=1,2"],
        ["--sweep", "jitter=1,1"],
        ["--sweep", "jitter=0,1", "--set", "jitter=2"],
        ["--sweep", "seed=0,1", "--seeds", "0,1"],
        ["--sweep", "jitter"],
    ):
        assert _eval(test_split, tmp_path / "bad", "--method", "jitter-test", *bad) == 2, bad
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_compare_recovers_the_paired_difference(test_split, home_env, tmp_path, capsys):
    runs = tmp_path / "runs"
    assert _eval(test_split, runs, "--method", "crossfade") == 0
    assert _eval(test_split, runs / "jit", "--method", "jitter-test", "--set", "jitter=0.3", "--seeds", "0,1,2") == 0
    assert _eval(test_split, runs / "zero", "--method", "jitter-test", "--seeds", "0,1,2") == 0
    capsys.readouterr()
    cross = _doc(runs / "crossfade" / test_split.id / "results.json")
    jit = _doc(runs / "jit" / "jitter-test" / test_split.id / "results.json")
    # the cross-fade against the jittered one: matched on the pairs (the cross-fade has no seed); the difference
    # is the mean over pairs of (cross-fade - the mean over the three seeds), read off the two files here
    assert (
        main(
            [
                "leaderboard",
                str(runs / "crossfade"),
                str(runs / "jit"),
                "--compare",
                "crossfade",
                "jitter-test",
                "--format",
                "csv",
                "--metrics",
                "mse_ssim,ei",
            ]
        )
        == 0
    )
    rows = {r.split(",")[3]: r.split(",") for r in capsys.readouterr().out.strip().splitlines()[1:]}
    want = np.mean(
        [
            cross["per_pair"][p.id]["mse_ssim"]
            - np.mean([jit["per_seed"][str(s)]["per_pair"][p.id]["mse_ssim"] for s in range(3)])
            for p in test_split.pairs
        ]
    )
    assert float(rows["mse_ssim"][7]) == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert rows["mse_ssim"][13] == "pairs (seed means)" and want < 0  # the cross-fade is nearer the ideal line
    # two seeded rows with the same seeds: matched on pairs x seeds; every one of the 6 differences has the
    # same sign, so the exact permutation p is 2 / 2^6
    zero = runs / "zero" / "jitter-test" / test_split.id / "results.json"
    jit_path = runs / "jit" / "jitter-test" / test_split.id / "results.json"
    assert (
        main(
            [
                "leaderboard",
                str(zero),
                str(jit_path),
                "--compare",
                "jitter-test@" + _hash(zero),
                "jitter-test@" + _hash(jit_path),
                "--metrics",
                "mse_ssim,ei",
            ]
        )
        == 0
    )
    md = capsys.readouterr().out
    z = _doc(zero)
    diffs = [
        z["per_seed"][str(s)]["per_pair"][p.id]["mse_ssim"] - jit["per_seed"][str(s)]["per_pair"][p.id]["mse_ssim"]
        for s in range(3)
        for p in test_split.pairs
    ]
    assert all(d < 0 for d in diffs)
    assert f"{len(test_split.pairs)} pairs × 3 seeds matched" in md
    assert "A beats B on MSE-SSIM by" in md and "paired permutation p = 0.0312" in md
    # an ambiguous name is refused with the rows it could mean
    assert main(["leaderboard", str(zero), str(jit_path), "--compare", "jitter-test", "crossfade"]) == 2
    assert "names 2 rows" in capsys.readouterr().err


def _hash(results: Path) -> str:
    import hashlib

    config = _doc(results)["method"]["config"]
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:8]
