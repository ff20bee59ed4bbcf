"""`[env]`: texmorph builds an external method's virtualenv (`python -m venv`, then pip) under the
data folder, keyed by what it is made of, with a progress line, and reuses it (issue 28 §2). The
requirements are two wheels built here, installed with pip offline (PIP_NO_INDEX)."""

from __future__ import annotations

import base64
import hashlib
import json
import sys
import zipfile
from pathlib import Path

import pytest

from texmorph.external import environment_dir, load_method_file
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph_testing import texmorph_cli

PROGRAM = Path(__file__).with_name("spawn_program.py")
pytestmark = pytest.mark.slow


def wheel(folder: Path, name: str, version: str = "1.0") -> Path:
    """A pure-Python wheel of one module ``name`` (written by hand: no build backend needed)."""
    dist = f"{name}-{version}"
    files = {
        f"{name}/__init__.py": f"VALUE = {name!r}\n",
        f"{dist}.dist-info/METADATA": f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n",
        f"{dist}.dist-info/WHEEL": "Wheel-Version: 1.0\nGenerator: texmorph-tests\nRoot-Is-Purelib: true\n"
        "Tag: py3-none-any\n",
    }
    record = []
    for path, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(text.encode())}")
    record.append(f"{dist}.dist-info/RECORD,,")
    files[f"{dist}.dist-info/RECORD"] = "\n".join(record) + "\n"
    out = folder / f"{dist}-py3-none-any.whl"
    with zipfile.ZipFile(out, "w") as z:
        for path, text in files.items():
            z.writestr(path, text)
    return out


@pytest.fixture()
def offline_wheels(tmp_path, monkeypatch) -> Path:
    wheels = tmp_path / "wheels"
    wheels.mkdir()
    wheel(wheels, "tinyreq_a")
    wheel(wheels, "tinyreq_b")
    monkeypatch.setenv("PIP_NO_INDEX", "1")
    monkeypatch.setenv("PIP_FIND_LINKS", str(wheels))
    return wheels


def spec_with_env(folder: Path, mid: str, requirements: list[str], req_file: str | None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "prog.py").write_text(
        "import runpy, sys\n"
        "import tinyreq_a  # only in the environment texmorph built\n"
        f"sys.argv = [{str(PROGRAM)!r}, sys.argv[1], 'cut']\n"
        f"runpy.run_path({str(PROGRAM)!r}, run_name='__main__')\n"
    )
    env = f"requirements = {json.dumps(requirements)}\n"
    if req_file is not None:
        (folder / "reqs.txt").write_text(req_file)
        env += 'requirements_file = "reqs.txt"\n'
    f = folder / f"{mid}.toml"
    f.write_text(
        f'id = "{mid}"\ntrack = "image-pair"\n[env]\n{env}[run]\n'
        'command = ["{python}", "{spec_dir}/prog.py", "{task}"]\n'
    )
    return f


def test_install_method_builds_the_environment_once_and_eval_reuses_it(
    offline_wheels, tiny_split, tmp_path, monkeypatch, capsys
):
    home = tmp_path / "home"
    f = spec_with_env(tmp_path / "m", "env-a", ["tinyreq_a==1.0"], "tinyreq_b\n")
    first = texmorph_cli("install-method", str(f), env={"TEXMORPH_HOME": str(home)})
    assert first.returncode == 0, first.stdout + first.stderr
    assert "creating its environment" in first.stderr and "pip install tinyreq_a==1.0 -r reqs.txt" in first.stderr
    assert "environment ready in" in first.stderr
    spec = load_method_file(f)
    root = environment_dir(spec.program.environment, home)
    marker = root / "texmorph-env.json"
    assert marker.is_file() and (root / "install.log").is_file()
    stamp = marker.stat().st_mtime_ns
    py = root / "bin" / "python"
    assert py.exists() and f"{{python}} = {py}" in first.stdout
    check = texmorph_cli("install-method", str(f), env={"TEXMORPH_HOME": str(home)})
    assert check.returncode == 0 and "environment already there" in check.stdout
    assert "creating" not in check.stderr

    monkeypatch.setenv("TEXMORPH_HOME", str(home))
    out = evaluate(spec, tiny_split, tmp_path / "runs", registry.metric_specs(["coverage"]), show_progress=False)
    assert out.failed == [] and marker.stat().st_mtime_ns == stamp  # reused, not rebuilt
    log = next((out.results_path.parent / "work").glob("*/run-*/log.txt")).read_text()
    assert str(py) in log.splitlines()[0]  # {python} is the environment's interpreter

    # another environment (other requirements): another folder, built by eval on first use
    g = spec_with_env(tmp_path / "n", "env-b", ["tinyreq_a"], None)
    capsys.readouterr()
    out = evaluate(
        load_method_file(g), tiny_split, tmp_path / "runs", registry.metric_specs(["coverage"]), show_progress=False
    )
    assert out.failed == [] and "method 'env-b': creating its environment" in capsys.readouterr().err
    assert len([p for p in (home / "envs").iterdir() if p.is_dir()]) == 2


def test_a_failed_install_says_why_and_leaves_no_half_environment(tmp_path):
    home = tmp_path / "home"
    f = tmp_path / "m.toml"
    f.write_text(
        'id = "env-bad"\ntrack = "image-pair"\n[env]\npython = "/bin/false"\nrequirements = ["x"]\n'
        '[run]\ncommand = ["{python}"]\n'
    )
    r = texmorph_cli("install-method", str(f), env={"TEXMORPH_HOME": str(home)})
    assert r.returncode == 2 and "cannot create a virtualenv with '/bin/false' (exit status 1)" in r.stderr
    assert not environment_dir(load_method_file(f).program.environment, home).exists()


def test_install_method_refuses_what_is_not_an_external_method_with_env(tmp_path):
    r = texmorph_cli("install-method", "crossfade", env={"TEXMORPH_HOME": str(tmp_path)})
    assert r.returncode == 2 and "is not an external method" in r.stderr
    f = tmp_path / "m.toml"
    f.write_text(f'id = "plain"\ntrack = "image-pair"\n[run]\npython = "{sys.executable}"\ncommand = ["{{python}}"]\n')
    r = texmorph_cli("install-method", str(f), env={"TEXMORPH_HOME": str(tmp_path)})
    assert r.returncode == 0 and "declares no [env] table" in r.stdout
