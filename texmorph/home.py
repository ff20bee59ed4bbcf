"""Where texmorph keeps its data: built splits, caches, environments, crash logs."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_dir"]


def data_dir(override: str | os.PathLike | None = None) -> Path:
    """``--data-dir``, else ``$TEXMORPH_HOME``, else ``~/.cache/texmorph``."""
    if override:
        return Path(override).expanduser()
    env = os.environ.get("TEXMORPH_HOME")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "texmorph"
