"""The CI gate on skips: under CI (``CI=true``) a test that skips for want of a system tool which
`.ci/run` installs (pdflatex, headless OpenGL for the mesh renderer, Chromium) fails instead, so that a
green CI means the LaTeX tables compiled, the mesh renderer drew and the browser ran. A pytest plugin:
tests/conftest.py imports its hook; ``pytest -p texmorph_ci_gate`` loads it elsewhere."""

from __future__ import annotations

import os

import pytest

#: Skip reasons (substrings) of the tests that need a tool .ci/run installs.
CI_REQUIRED_SKIPS = ("pdflatex not installed", "no headless OpenGL here", "Chromium")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and os.environ.get("CI", "").lower() == "true":
        reason = str(rep.longrepr[2]) if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        if any(k in reason for k in CI_REQUIRED_SKIPS):
            rep.outcome = "failed"
            rep.longrepr = f"CI=true, but this test skipped for want of a tool .ci/run installs: {reason}"
