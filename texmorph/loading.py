"""``"package.module:attr"`` strings to objects: how every spec names its lazily imported code.

The lowest layer of the specs (method, metric, split, command): they import this, never the
registry, which imports them.
"""

from __future__ import annotations

import importlib
from typing import Any

from .errors import TexmorphError

__all__ = ["import_object"]


def import_object(path: str, what: str = "object") -> Any:
    """Import ``"package.module:attr"``; errors say which plugin failed and why."""
    module, _, attr = path.partition(":")
    if not module or not attr:
        raise TexmorphError(f"{what}: expected 'module:attribute', got {path!r}")
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise TexmorphError(f"{what}: cannot import {module!r} ({type(e).__name__}: {e})") from e
    try:
        obj: Any = mod
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise TexmorphError(f"{what}: module {module!r} has no attribute {attr!r}") from None
    return obj
