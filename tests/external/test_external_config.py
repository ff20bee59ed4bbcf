"""The external route as the README says (issue 28 §2): absolute paths whatever the working
folder and `--out`, a `[config]` table that `--set` reaches, plumbing kept out of the config and
away from the results, the program named as the package, `--set timeout_s` checked like the TOML."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

import pytest

from texmorph import TexmorphError
from texmorph.external import load_method_file
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph_testing import EXAMPLE_TOML, texmorph_cli

PROGRAM = Path(__file__).with_name("spawn_program.py")


def metrics():
    return registry.metric_specs(["coverage", "mse_ssim"])


def config_spec(tmp: Path, report: Path) -> Path:
    f = tmp / "spawn-config.toml"
    f.write_text(f'''id = "spawn-config"
name = "Spawn"
version = "2"
track = "image-pair"

[config]
ease = "linear"
steps = 3
scale = 0.5
sizes = [8, 16]
fast = true

[run]
python = "{sys.executable}"
command = ["{{python}}", "{PROGRAM}", "{{task}}", "env", "{{config}}", "--ease={{config.ease}}", "{{config.sizes}}",
           "{{config.fast}}"]
timeout_s = 120
env = {{ REPORT = "{report}" }}
''')
    return f


def test_the_config_table_reaches_the_program_and_the_plumbing_stays_out(tiny_split, tmp_path):
    report = tmp_path / "report.json"
    f = config_spec(tmp_path, report)
    spec = load_method_file(f)
    out = evaluate(
        spec,
        tiny_split,
        tmp_path / "runs",
        metrics(),
        {"ease": "smooth", "sizes": "4,2"},
        show_progress=False,
        pairs=["disc-square"],
    )
    assert out.failed == []
    science = {"ease": "smooth", "steps": 3, "scale": 0.5, "sizes": [4, 2], "fast": True}
    seen = json.loads(report.read_text())
    assert seen["task"]["config"] == science
    assert json.loads(seen["argv"][3]) == science and seen["argv"][4:] == ["--ease=smooth", "4,2", "true"]
    method = out.results["method"]
    assert method["config"] == science and method["provenance"] == {"timeout_s": 120.0}
    assert method["package"] == {
        "name": "Spawn",
        "version": "2",
        "spec_file": f.name,
        "spec_sha256": hashlib.sha256(f.read_bytes()).hexdigest(),
    }
    local = [str(tmp_path), str(tmp_path.resolve()), str(PROGRAM.parent), sys.executable, str(Path.home())]
    for doc in (out.results_path, out.results_path.parent / "predictions" / "predictions.json"):
        text = doc.read_text()
        assert not [p for p in local if p in text], f"{doc.name} holds a local path"


@pytest.mark.parametrize(
    "value, match",
    [
        ("-5", "timeout_s must be a positive, finite number"),
        ("0", "timeout_s must be a positive, finite number"),
        ("inf", "not a finite number"),
        ("nan", "not a finite number"),
    ],
)
def test_set_timeout_is_checked_like_the_toml_reader_checks_it(tmp_path, value, match):
    spec = load_method_file(config_spec(tmp_path, tmp_path / "r.json"))
    with pytest.raises(TexmorphError, match=match) as e:
        spec.make_config({"timeout_s": value})
    assert ".toml" not in str(e.value), "the value came from --set, not from the file"
    assert spec.make_config({"timeout_s": "7"}).timeout_s == 7.0


@pytest.mark.parametrize("value", ["inf", "nan", "-5", "0", '"soon"'])
def test_a_timeout_in_the_toml_must_be_positive_and_finite(tmp_path, value):
    f = tmp_path / "m.toml"
    f.write_text(f'id = "x"\ntrack = "image-pair"\n[run]\ncommand = ["a"]\ntimeout_s = {value}\n')
    with pytest.raises(TexmorphError, match=r"m.toml: \[run\] timeout_s must be a positive, finite number"):
        load_method_file(f)


@pytest.mark.parametrize(
    "extra, match",
    [
        ("[config]\nwhen = 1979-05-27\n", r"\[config\] when = .* must be a bool, an integer"),
        ("[config]\nnested = { a = 1 }\n", r"\[config\] nested"),
        ('[config]\nmixed = [1, "a"]\n', r"\[config\] mixed"),
        ("[config]\nx = inf\n", r"\[config\] x = inf"),
        ("[config]\nBad-Key = 1\n", r"key 'Bad-Key' must match"),
        ("[config]\ntimeout_s = 5\n", r"key 'timeout_s' must match .* not be one of \['timeout_s'\]"),
        ('[env]\nrequirements = "numpy"\n', r"\[env\] requirements must be a list"),
        ('[env]\nrequirements_file = "nope.txt"\n', r"requirements_file .*nope.txt does not exist"),
        ("[env]\ncolour = 1\n", r"unknown keys in \[env\] \['colour'\]"),
    ],
)
def test_bad_config_and_env_tables_say_what_is_wrong(tmp_path, extra, match):
    f = tmp_path / "m.toml"
    f.write_text(f'id = "x"\ntrack = "image-pair"\n{extra}[run]\ncommand = ["a"]\n')
    with pytest.raises(TexmorphError, match=match):
        load_method_file(f)


@pytest.mark.parametrize(
    "run, match",
    [
        (
            'command = ["a", "{config.stepz}"]',
            r"uses \{config.stepz\}, but \[config\] has no 'stepz'; \[config\] keys: "
            r"\['steps'\]",
        ),
        ('command = ["a"]\nenv = { TEXMORPH_HOME = "/data" }', r"env may not set \['TEXMORPH_HOME'\]"),
        ('command = ["{python}"]\npython = "/usr/bin/python3"\nvenv = "v"', "give one of"),
    ],
)
def test_bad_run_tables_say_what_is_wrong(tmp_path, run, match):
    f = tmp_path / "m.toml"
    f.write_text(f'id = "x"\ntrack = "image-pair"\n[config]\nsteps = 3\n[run]\n{run}\n')
    with pytest.raises(TexmorphError, match=match):
        load_method_file(f)


def test_two_set_values_are_two_rows_labelled_by_the_value(tiny_split, tmp_path):
    from texmorph_leaderboard import render_leaderboard

    spec = load_method_file(config_spec(tmp_path, tmp_path / "r.json"))
    for ease in ("linear", "smooth"):
        evaluate(spec, tiny_split, tmp_path / "runs" / ease, metrics(), {"ease": ease}, show_progress=False)
    table = render_leaderboard([tmp_path / "runs"])
    rows = [line for line in table.splitlines() if "Spawn" in line]
    assert len(rows) == 2 and "ease=linear" in rows[0] + rows[1] and "ease=smooth" in rows[0] + rows[1], table
    for res in (tmp_path / "runs").rglob("results.json"):
        assert str(tmp_path) not in res.read_text()


def cut_spec(folder: Path) -> Path:
    """A spec file beside its program, with the interpreter given relative to the file."""
    folder.mkdir(parents=True)
    shutil.copy(PROGRAM, folder / "cut.py")
    (folder / "py").symlink_to(sys.executable)
    f = folder / "cut.toml"
    f.write_text(
        'id = "rel-cut"\ntrack = "image-pair"\n[run]\npython = "./py"\n'
        'command = ["{python}", "{spec_dir}/cut.py", "{task}", "cut"]\n'
    )
    return f


@pytest.mark.parametrize("where", ["spec folder", "elsewhere"])
def test_relative_method_split_and_out_work_from_any_folder(tiny_split_dir, tmp_path, where):
    spec = cut_spec(tmp_path / "specs")
    cwd = spec.parent if where == "spec folder" else tmp_path / "elsewhere" / "deeper"
    cwd.mkdir(parents=True, exist_ok=True)
    r = texmorph_cli(
        "eval",
        "--method",
        os.path.relpath(spec, cwd),
        "--split",
        os.path.relpath(tiny_split_dir, cwd),
        "--out",
        "runs",
        "--metrics",
        "coverage",
        "--no-progress",
        env={"TEXMORPH_HOME": str(tmp_path / "home")},
        cwd=cwd,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    tasks = sorted((cwd / "runs" / "rel-cut" / "tiny" / "work").glob("*/run-*/task.json"))
    assert len(tasks) == 2
    task = json.loads(tasks[0].read_text())
    assert Path(task["input"]).is_absolute() and Path(task["output"]).is_absolute()
    assert str(tmp_path) not in (cwd / "runs" / "rel-cut" / "tiny" / "results.json").read_text()


def test_the_readme_external_example_runs_from_a_relative_out(example_env, test_split, texmorph_home, tmp_path):
    """README: `texmorph install-method docs/examples/my-morph/my-morph.toml` (the fixture ran it), then
    `texmorph eval --method docs/examples/my-morph/my-morph.toml --split test --set ease=smoothstep`, here
    from another folder with a relative --out."""
    r = texmorph_cli(
        "eval",
        "--method",
        os.path.relpath(EXAMPLE_TOML, tmp_path),
        "--split",
        "test",
        "--set",
        "ease=smoothstep",
        "--out",
        "runs",
        "--metrics",
        "coverage,mse_ssim",
        "--no-progress",
        env={"TEXMORPH_HOME": str(texmorph_home)},
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "creating its environment" not in r.stderr  # install-method made it; eval reuses it
    res = json.loads((tmp_path / "runs" / "my-morph" / test_split.id / "results.json").read_text())
    assert res["pairs_failed"] == [] and res["pairs_total"] == len(test_split.pairs)
    assert res["method"]["config"] == {"ease": "smoothstep"}
    assert res["method"]["package"]["name"] == "My morph" and res["method"]["package"]["spec_file"] == "my-morph.toml"


def test_eval_help_says_method_takes_a_toml_file():
    r = texmorph_cli("eval", "--help")
    assert r.returncode == 0 and ".toml" in r.stdout
