"""The engine's error: bad input to the Gaussian engine (a shape, a config, a file).

A subclass of the core's :class:`~texmorph.errors.TexmorphError`, so the ``texmorph`` command
line reports it as bad input (exit 2, one line) without importing the engine.
"""

from __future__ import annotations

from texmorph.errors import TexmorphError

__all__ = ["GaussianError"]


class GaussianError(TexmorphError):
    """Bad input to the Gaussian engine; the message says what was wrong and what was expected."""
