"""The external-method adapter for real: a program in a second virtual environment (numpy and
Pillow only, nothing from texmorph) runs through `texmorph eval`, resumes, times out, crashes."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from texmorph import TexmorphError
from texmorph.external import load_method_file
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph_testing import texmorph_cli

PROGRAM = Path(__file__).with_name("blend_program.py")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="session")
def other_env(example_env) -> Path:
    """A second virtual environment with only numpy and Pillow (from the package registry): the one
    texmorph made for the README's example ([env] of docs/examples/my-morph)."""
    check = subprocess.run(
        [str(example_env / "bin" / "python"), "-c", "import texmorph"], capture_output=True, cwd=example_env
    )
    assert check.returncode != 0, "the second environment must not see texmorph"
    return example_env


def spec_file(
    tmp: Path, env: Path, mode: str = "ok", timeout: float = 120, granularity: str = "pair", mid: str = "ext-blend"
) -> Path:
    f = tmp / f"{mid}-{mode}-{granularity}.toml"
    f.write_text(f'''id = "{mid}"
name = "External blend"
version = "1"
track = "image-pair"
description = "a numpy cross-fade in its own venv"
granularity = "{granularity}"

[run]
venv = "{env}"
command = ["{{python}}", "{PROGRAM}", "--task", "{{task}}", "--mode", "{mode}"]
timeout_s = {timeout}
env = {{ OMP_NUM_THREADS = "1" }}
''')
    return f


def metrics():
    return registry.metric_specs(["mse_ssim", "ei", "coverage"])


def test_runs_scores_and_resumes_like_a_builtin(other_env, tiny_split, tmp_path):
    spec = load_method_file(spec_file(tmp_path, other_env))
    assert spec.track == "image-pair" and spec.inputs == ("endpoints",)
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False)
    assert out.failed == []
    ref = evaluate(registry.method("crossfade"), tiny_split, tmp_path / "ref", metrics(), show_progress=False)
    for k in ("mse_ssim", "ei", "coverage"):
        assert out.results["aggregate"][k] == pytest.approx(ref.results["aggregate"][k], rel=1e-3, abs=1e-4)
    work = out.results_path.parent / "work"
    logs = sorted(work.glob("*/run-*/log.txt"))
    assert len(logs) == len(tiny_split.pairs) and "blend_program: pair" in logs[0].read_text()
    # the program saw copies of the endpoints only: no input views of A or B
    inp = logs[0].parent / "input"
    assert (inp / "eval" / "cameras.json").is_file() and not (inp / "source").exists()
    assert json.loads((logs[0].parent / "task.json").read_text())["times"] == list(tiny_split.times)
    again = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False)
    assert sorted(again.resumed) == sorted(p.id for p in tiny_split.pairs)
    assert sorted(work.glob("*/run-*/log.txt")) == logs  # nothing ran again


def test_a_crash_fails_its_pairs_with_the_log_tail(other_env, tiny_split, tmp_path):
    spec = load_method_file(spec_file(tmp_path, other_env, "crash"))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False)
    assert sorted(out.failed) == sorted(p.id for p in tiny_split.pairs)
    err = out.results["per_pair"][tiny_split.pairs[0].id]["error"]
    assert "exited with status 3" in err and "out of memory (pretend)" in err


def test_a_hanging_program_is_killed_at_its_timeout(other_env, tiny_split, tmp_path):
    spec = load_method_file(spec_file(tmp_path, other_env, "hang", timeout=2))
    t0 = time.perf_counter()
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    assert time.perf_counter() - t0 < 60
    assert "timed out after 2 s" in out.results["per_pair"]["disc-square"]["error"]
    ps = subprocess.run(["pgrep", "-f", str(PROGRAM)], capture_output=True, text=True)
    assert (
        "--mode hang"
        not in subprocess.run(
            ["ps", "-o", "args=", "-p", ps.stdout.replace("\n", ",") or "0"], capture_output=True, text=True
        ).stdout
    )


def test_missing_frames_are_named(other_env, tiny_split, tmp_path):
    spec = load_method_file(spec_file(tmp_path, other_env, "lazy"))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    err = out.results["per_pair"]["disc-square"]["error"]
    assert "exited without writing output/ring-00/004.png" in err


def test_per_view_granularity_runs_once_per_camera(other_env, tiny_split, tmp_path):
    spec = load_method_file(spec_file(tmp_path, other_env, granularity="view"))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    assert out.failed == []
    runs = sorted((out.results_path.parent / "work" / "disc-square").glob("run-*"))
    assert len(runs) == len(tiny_split.pair("disc-square").cameras)
    assert json.loads((runs[0] / "task.json").read_text())["cameras"] == ["ring-00"]


def test_listed_and_checked_like_the_others(other_env, tiny_split_dir, tmp_path):
    f = spec_file(tmp_path, other_env, mid="ext-listed")
    env = {"TEXMORPH_METHOD_FILES": str(f)}
    ls = texmorph_cli("ls", "methods", env=env)
    assert ls.returncode == 0 and "ext-listed" in ls.stdout and "a numpy cross-fade in its own venv" in ls.stdout
    tm = texmorph_cli("test-method", str(f), "--split", str(tiny_split_dir))
    assert tm.returncode == 0 and "FAIL" not in tm.stdout, tm.stdout + tm.stderr


@pytest.mark.parametrize(
    "text, match",
    [
        ('id = "x"\ntrack = "image-pair"\n', "missing 'run'"),
        ('id = "x"\ntrack = "3d"\n[run]\ncommand = ["a"]\n', r"track must be one of \['multiview', 'image-pair'\]"),
        ('id = "x"\ntrack = "image-pair"\ncolour = 1\n[run]\ncommand = ["a"]\n', r"unknown keys \['colour'\]"),
        ('id = "x"\ntrack = "image-pair"\n[run]\ncommand = "python run.py"\n', "must be a list"),
        (
            'id = "x"\ntrack = "image-pair"\n[run]\ncommand = ["{python}", "m.py"]\n',
            "gives no interpreter: add an \\[env\\] table",
        ),
        ('id = "x"\ntrack = "multiview"\ngranularity = "view"\n[run]\ncommand = ["a"]\n', "granularity"),
        ('id = "x"\ntrack = "image-pair"\n[run]\ncommand = ["a"]\ntimeout_s = -1\n', "timeout_s must be a positive"),
    ],
)
def test_bad_spec_files_say_what_is_wrong(tmp_path, text, match):
    f = tmp_path / "m.toml"
    f.write_text(text)
    with pytest.raises(TexmorphError, match=match):
        load_method_file(f)


def test_a_missing_interpreter_is_a_clear_pair_error(tiny_split, tmp_path):
    f = tmp_path / "m.toml"
    f.write_text(
        'id = "nowhere"\ntrack = "image-pair"\n[run]\npython = "/no/such/python"\n'
        'command = ["{python}", "m.py", "{task}"]\n'
    )
    out = evaluate(
        load_method_file(f), tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"]
    )
    assert "cannot start '/no/such/python'" in out.results["per_pair"]["disc-square"]["error"]
