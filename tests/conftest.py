"""Shared fixtures.

``tiny_split``: a hand-drawn split (discs and squares with a texture pattern, 32x32,
2 pairs, 2 cameras, K = 5) written in the real split layout; cheap, for the core
(validation, scoring, runner) tests.
``test_split``: the real built-in ``test`` split rendered with Mitsuba, built once per
session into a temporary TEXMORPH_HOME.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from texmorph_ci_gate import pytest_runtest_makereport  # noqa: F401  (the hook: a skip for want of a CI tool fails under CI)
from texmorph_testing import write_tiny_split


@pytest.fixture(scope="session")
def tiny_split_dir(tmp_path_factory) -> Path:
    return write_tiny_split(tmp_path_factory.mktemp("tiny") / "tiny")


@pytest.fixture()
def tiny_split(tiny_split_dir):
    from texmorph.types import Split

    return Split.load(tiny_split_dir)


@pytest.fixture(scope="session")
def texmorph_home(tmp_path_factory) -> Path:
    home = tmp_path_factory.mktemp("texmorph_home")
    return home


@pytest.fixture(scope="session")
def test_split(texmorph_home):
    """The built-in `test` split, really rendered (once per session)."""
    from texmorph.registry import registry
    from texmorph.splits import build_split
    from texmorph.types import Split

    root = build_split(registry.split("test"), texmorph_home)
    return Split.load(root)


@pytest.fixture()
def home_env(texmorph_home, monkeypatch):
    monkeypatch.setenv("TEXMORPH_HOME", str(texmorph_home))
    return texmorph_home


@pytest.fixture(scope="session")
def example_env(texmorph_home) -> Path:
    """The virtualenv that docs/examples/my-morph/my-morph.toml declares in [env] (numpy and Pillow
    from the package registry), made once per session by `texmorph install-method` in the session's
    TEXMORPH_HOME; the external skeletons of `texmorph new-method` declare the same environment, so
    they find it there. Returns the environment's folder."""
    from texmorph.external import environment_dir, load_method_file
    from texmorph_testing import EXAMPLE_TOML, texmorph_cli

    r = texmorph_cli("install-method", str(EXAMPLE_TOML), env={"TEXMORPH_HOME": str(texmorph_home)})
    if r.returncode != 0 and "pip" in r.stderr:
        pytest.skip(f"could not install numpy and Pillow into a virtualenv (no package registry?): {r.stderr[-300:]}")
    assert r.returncode == 0, r.stdout + r.stderr
    return environment_dir(load_method_file(EXAMPLE_TOML).program.environment, texmorph_home)
