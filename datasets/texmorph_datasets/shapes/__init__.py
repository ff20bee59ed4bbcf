"""Procedural textured shapes, by category.

Each generator ``f(seed) -> TexturedShape`` returns a normalised mesh (bounding box
centred at the origin, inside the unit sphere, +Z up, animals facing +X) with a real
UV bitmap texture and per-face part labels; the same seed gives identical arrays.

>>> shape = make("plate", seed=0)
>>> shape.mesh.visual.uv.shape[1], shape.labels
(2, ('base', 'wall', 'rim'))
"""

from __future__ import annotations

from typing import Callable

from texmorph.errors import UnknownIdError

from .bird import duck, goose
from .fruit import apple, banana, lemon, orange, pear
from .furniture import chair, stool, table
from .geometry import TexturedShape
from .quadruped import cow, dog, giraffe, horse, lion, tiger, zebra
from .tableware import bowl, cup, plate, vase

__all__ = ["GENERATORS", "GROUPS", "PART_VOCABULARY", "make", "group_of", "generator_version", "TexturedShape"]

#: category -> generator ``f(seed) -> TexturedShape``.
GENERATORS: dict[str, Callable[[int], TexturedShape]] = {
    "dog": dog,
    "lion": lion,
    "cow": cow,
    "giraffe": giraffe,
    "horse": horse,
    "zebra": zebra,
    "tiger": tiger,
    "goose": goose,
    "duck": duck,
    "apple": apple,
    "orange": orange,
    "pear": pear,
    "lemon": lemon,
    "banana": banana,
    "plate": plate,
    "bowl": bowl,
    "cup": cup,
    "vase": vase,
    "chair": chair,
    "table": table,
    "stool": stool,
}

#: group -> categories (a pair of two categories of one group is intra-group).
GROUPS: dict[str, tuple[str, ...]] = {
    "animals": ("dog", "lion", "cow", "giraffe", "horse", "zebra", "tiger", "goose", "duck"),
    "fruit": ("apple", "orange", "pear", "lemon", "banana"),
    "tableware": ("plate", "bowl", "cup", "vase"),
    "furniture": ("chair", "table", "stool"),
}

#: Every part label a generator may use (parts.json "labels" draw from this list).
PART_VOCABULARY: tuple[str, ...] = (
    "body",
    "leg",
    "neck",
    "head",
    "tail",
    "wing",  # animals (wing: birds)
    "skin",
    "stem",  # fruit
    "base",
    "wall",
    "rim",
    "handle",  # plate, bowl, cup; vase: base, body, neck, rim
    "seat",
    "back",
    "top",  # furniture (with leg)
)


def generator_version(category: str) -> str:
    """The version string of a category's generator (part of the render cache key: bump the
    module's ``VERSION`` whenever a generator's output changes)."""
    import importlib

    if category not in GENERATORS:
        raise UnknownIdError("shape category", category, GENERATORS)
    mod = importlib.import_module(GENERATORS[category].__module__)
    return str(getattr(mod, "VERSION_NEW" if category in ("cup", "vase") else "VERSION"))


def group_of(category: str) -> str:
    """The group of a procedural category (``"animals"``, ``"fruit"``, ...)."""
    for g, cats in GROUPS.items():
        if category in cats:
            return g
    raise UnknownIdError("shape category", category, GENERATORS)


def make(category: str, seed: int = 0) -> TexturedShape:
    """Generate one object of ``category`` with ``seed``."""
    if category not in GENERATORS:
        raise UnknownIdError("shape category", category, GENERATORS)
    return GENERATORS[category](int(seed))
