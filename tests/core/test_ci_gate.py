"""Under CI=true, a skip for want of pdflatex, headless OpenGL or Chromium is a failure (tests/texmorph_ci_gate.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]


# a skip in the call phase fails the test; one at setup (skipif, a fixture) errors it: neither is green
@pytest.mark.parametrize("ci, expect", [("true", "1 failed, 1 skipped, 1 error"), ("", "3 skipped")])
def test_a_skip_for_want_of_a_ci_tool_fails_under_ci(tmp_path: Path, ci: str, expect: str) -> None:
    (tmp_path / "test_skips.py").write_text(
        "import pytest\n"
        "def test_latex():\n    pytest.skip('pdflatex not installed (apt: texlive-latex-base)')\n"
        "@pytest.mark.skipif(True, reason='no headless OpenGL here: EGL missing')\ndef test_gl():\n    pass\n"
        "def test_other():\n    pytest.skip('needs ../shared/assets')\n"
    )
    env = {**os.environ, "CI": ci, "PYTHONPATH": str(TESTS)}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "texmorph_ci_gate",
            "-p",
            "no:cacheprovider",
            "-c",
            os.devnull,
            str(tmp_path / "test_skips.py"),
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert expect in proc.stdout, proc.stdout[-2000:]
    if ci:
        assert "CI=true, but this test skipped for want of a tool .ci/run installs" in proc.stdout
