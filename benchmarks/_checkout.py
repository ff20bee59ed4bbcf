"""What the benches' ``--baseline`` option needs: the environment of a child process that
imports a given checkout's packages (not whatever is installed in the venv)."""

from __future__ import annotations

import os
from pathlib import Path

#: the checkout these benches live in
HERE = str(Path(__file__).resolve().parents[1])

#: the folders of a checkout that hold its packages (texmorph and the prefixed ones)
PACKAGE_DIRS = ("", "gaussians", "methods", "datasets", "metrics", "leaderboard")


def checkout_env(checkout: str | os.PathLike) -> dict[str, str]:
    """``os.environ`` with ``checkout``'s package folders first on ``PYTHONPATH``."""
    root = os.path.abspath(checkout)
    return dict(os.environ, PYTHONPATH=os.pathsep.join(os.path.join(root, d) for d in PACKAGE_DIRS))
