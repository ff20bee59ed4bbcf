"""Fruit: deformed UV spheres (revolved profiles with lobes) with a skin texture and a stem."""

from __future__ import annotations

import numpy as np

from ..textures import Atlas, apple_skin, orange_skin, stem_bark
from .geometry import Part, TexturedShape, assemble, capsule, revolve

__all__ = ["apple", "orange", "VERSION"]

VERSION = "1"
LABELS = ("skin", "stem")


def _sphere_profile(rings: int, squash: float, top_dimple: float, bottom_dimple: float,
                    widen_top: float) -> tuple[np.ndarray, np.ndarray]:
    """Profile (r, z) from the bottom pole (theta = 0) to the top pole (theta = pi)."""
    th = np.linspace(0.0, np.pi, rings)
    r = np.sin(th) * (1.0 - widen_top * np.cos(th))
    z = -np.cos(th) * squash
    z = z + bottom_dimple * np.exp(-(th / 0.32) ** 2) - top_dimple * np.exp(-((np.pi - th) / 0.32) ** 2)
    r[0] = r[-1] = 0.0
    return np.stack([r, z], -1), th / np.pi


def _fruit(rng: np.random.Generator, category: str, seed: int, skin_tile: np.ndarray, squash: float,
           top_dimple: float, bottom_dimple: float, widen_top: float, lobes: int, lobe_amp: float,
           stem: tuple[float, float, float, tuple[float, float, float]]) -> TexturedShape:
    prof, s = _sphere_profile(64, squash, top_dimple, bottom_dimple, widen_top)
    phase = rng.uniform(0, 2 * np.pi)

    def radial(phi: np.ndarray, ss: np.ndarray) -> np.ndarray:
        return 1.0 + lobe_amp * np.cos(lobes * phi + phase) * np.sin(np.pi * ss)

    v, f, uv, _ = revolve(prof, 96, s, radial)
    body = Part(v, f, uv, "skin")
    top_z = float(prof[-1, 1])
    length, radius, lean, colour = stem
    tip = np.array([lean * rng.uniform(-1, 1), lean * rng.uniform(-1, 1), top_z + length])
    st = capsule([0.0, 0.0, top_z - 0.05], tip, radius, radius * 0.7, "stem", segments=12, rings=12)
    stem_tile = stem_bark(60, 60, rng, colour)
    return assemble([(body, skin_tile, True), (st, stem_tile, True)], LABELS, Atlas(512), category, seed,
                    f"texmorph_datasets.shapes:{category}", VERSION)


def apple(seed: int = 0) -> TexturedShape:
    """An apple: wider at the top, dimpled at both poles, five faint lobes, woody stem."""
    rng = np.random.default_rng([seed, 201])
    tile = apple_skin(380, 508, rng)
    return _fruit(rng, "apple", seed, tile, squash=rng.uniform(0.82, 0.9), top_dimple=rng.uniform(0.25, 0.32),
                  bottom_dimple=rng.uniform(0.12, 0.18), widen_top=rng.uniform(0.08, 0.14), lobes=5,
                  lobe_amp=0.025, stem=(0.32, 0.035, 0.08, (0.36, 0.23, 0.10)))


def orange(seed: int = 0) -> TexturedShape:
    """An orange: slightly oblate sphere, shallow navel, short green calyx."""
    rng = np.random.default_rng([seed, 202])
    tile = orange_skin(380, 508, rng)
    return _fruit(rng, "orange", seed, tile, squash=rng.uniform(0.9, 0.96), top_dimple=0.06,
                  bottom_dimple=0.04, widen_top=0.0, lobes=9, lobe_amp=0.008,
                  stem=(0.06, 0.07, 0.01, (0.30, 0.42, 0.12)))
