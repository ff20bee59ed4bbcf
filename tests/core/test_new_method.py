"""`texmorph new-method NAME [--external] [--track ...]` writes a skeleton that passes
`texmorph test-method` as generated, on the real `test` split (issue 28 §4)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys

import pytest

from texmorph.conformance import check_method
from texmorph_testing import texmorph_cli

TRACKS = ["multiview", "image-pair"]


@pytest.mark.parametrize("track", TRACKS)
def test_a_plugin_skeleton_passes_the_checklist_as_generated(track, test_split, tmp_path):
    name = f"new-{track}"
    r = texmorph_cli("new-method", name, "--track", track, "--out", str(tmp_path / name))
    assert r.returncode == 0, r.stdout + r.stderr
    root = tmp_path / name
    assert {"pyproject.toml", "README.md"} <= {p.name for p in root.iterdir()}
    pkg = "texmorph_" + name.replace("-", "_")
    assert f'{name} = "{pkg}.spec:spec"' in (root / "pyproject.toml").read_text()
    sys.path.insert(0, str(root / "src"))
    try:
        spec = importlib.import_module(f"{pkg}.spec").spec
        assert spec.id == name and spec.track == track
        checks = check_method(spec, test_split)
    finally:
        sys.path.remove(str(root / "src"))
        for mod in [m for m in sys.modules if m.startswith(pkg)]:
            del sys.modules[mod]
    assert [c for c in checks if c.status == "fail"] == [], checks
    if track == "image-pair":
        assert any("100.0 dB" in c.detail for c in checks)  # a cross-fade reproduces the endpoints
    else:
        assert any("not an evaluation camera" in c.name and c.status == "pass" for c in checks)


def test_the_generated_plugin_test_passes(test_split, texmorph_home, tmp_path):
    r = texmorph_cli("new-method", "gen-test", "--out", str(tmp_path / "gen-test"))
    assert r.returncode == 0
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "gen-test" / "src"), "TEXMORPH_HOME": str(texmorph_home)}
    t = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
        cwd=tmp_path / "gen-test",
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert t.returncode == 0 and "1 passed" in t.stdout, t.stdout + t.stderr


@pytest.mark.parametrize("track", TRACKS)
def test_an_external_skeleton_passes_test_method_as_generated(track, test_split, example_env, texmorph_home, tmp_path):
    name = f"ext-{track}"
    r = texmorph_cli("new-method", name, "--external", "--track", track, "--out", str(tmp_path / name))
    assert r.returncode == 0, r.stdout + r.stderr
    toml = tmp_path / name / f"{name}.toml"
    assert toml.is_file() and (tmp_path / name / "morph.py").is_file()
    tm = texmorph_cli(
        "test-method",
        str(toml),
        "--split",
        str(test_split.root),
        "--no-progress",
        env={"TEXMORPH_HOME": str(texmorph_home)},
    )
    assert tm.returncode == 0 and "FAIL" not in tm.stdout, tm.stdout + tm.stderr
    assert "creating its environment" not in tm.stderr  # the same [env] as the README example: reused


def test_new_method_refuses_a_bad_name_and_a_folder_in_use(tmp_path):
    r = texmorph_cli("new-method", "My Method", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "Invalid method id" in r.stderr
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "keep.txt").write_text("mine")
    r = texmorph_cli("new-method", "fine", "--out", str(tmp_path / "used"))
    assert r.returncode == 2 and "is not empty" in r.stderr
    assert [p.name for p in (tmp_path / "used").iterdir()] == ["keep.txt"]
