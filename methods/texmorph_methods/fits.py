"""Where the point-based methods keep their Gaussian fits: ``$TEXMORPH_HOME/gaussians``, one cache
that every method and ``texmorph fit`` share (a split's pairs and methods that start from the same
object fit it once). The engine (:mod:`texmorph_gaussians`) looks up no data folder: the methods
pass it this one.
"""

from __future__ import annotations

from pathlib import Path

from texmorph.home import data_dir
from texmorph_gaussians.fitting.cache import cache_dir_in

__all__ = ["default_cache_dir"]


def default_cache_dir() -> Path:
    """The fit cache of the data folder (``--data-dir`` or ``$TEXMORPH_HOME``, as the runner sets it)."""
    return cache_dir_in(data_dir())
