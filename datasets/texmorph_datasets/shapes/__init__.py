"""Procedural textured shapes, by category.

Each generator ``f(seed) -> TexturedShape`` returns a normalised mesh (bounding box
centred at the origin, inside the unit sphere, +Z up, animals facing +X) with a real
UV bitmap texture and per-face part labels; the same seed gives identical arrays.

>>> shape = make("plate", seed=0)  # doctest: +SKIP
>>> shape.mesh.visual.uv.shape[1], shape.labels
(2, ('base', 'wall', 'rim'))
"""

from __future__ import annotations

from typing import Callable

from texmorph.errors import UnknownIdError

from .fruit import apple, orange
from .geometry import TexturedShape
from .quadruped import cow, dog
from .tableware import bowl, plate

__all__ = ["GENERATORS", "make", "TexturedShape", "plate", "bowl", "apple", "orange", "dog", "cow"]

#: category -> generator; a later issue adds categories here.
GENERATORS: dict[str, Callable[[int], TexturedShape]] = {
    "plate": plate,
    "bowl": bowl,
    "apple": apple,
    "orange": orange,
    "dog": dog,
    "cow": cow,
}


def make(category: str, seed: int = 0) -> TexturedShape:
    """Generate one object of ``category`` with ``seed``."""
    if category not in GENERATORS:
        raise UnknownIdError("shape category", category, GENERATORS)
    return GENERATORS[category](int(seed))
