"""The split spec: a cheap record, registered under the ``texmorph.datasets`` entry-point group.

Its ``build`` names the builder as ``"module:function"``; :mod:`texmorph.splits` imports it
only when the split is built.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import TexmorphError, check_id

__all__ = ["SplitSpec"]


@dataclass(frozen=True)
class SplitSpec:
    id: str
    version: str  # bump when the recipe or rendering changes what is built
    description: str
    build: str  # "module:function"
    pairs: int = 0  # number of pairs (for listings)
    resolution: tuple[int, int] = (0, 0)
    K: int = 11
    groups: tuple[str, ...] = ()  # e.g. ("animals", "fruit", "tableware", "cross")
    categories: tuple[str, ...] = ()  # object categories used by the pairs

    def __post_init__(self) -> None:
        check_id("split", self.id)
        if ":" not in self.build:
            raise TexmorphError(f"split {self.id!r}: build must be 'module:function', got {self.build!r}")
