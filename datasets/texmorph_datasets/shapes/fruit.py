"""Fruit: revolved profiles with lobes (apple, orange, pear, lemon) or a ridged tube (banana),
with a skin texture and a stem."""

from __future__ import annotations

import numpy as np

from ..textures import Atlas, apple_skin, banana_skin, orange_skin, pear_skin, stem_bark
from .geometry import Part, TexturedShape, assemble, capsule, chaikin, resample, revolve, tube

__all__ = ["apple", "orange", "pear", "lemon", "banana", "VERSION"]

VERSION = "1"
LABELS = ("skin", "stem")


def _sphere_profile(
    rings: int, squash: float, top_dimple: float, bottom_dimple: float, widen_top: float
) -> tuple[np.ndarray, np.ndarray]:
    """Profile (r, z) from the bottom pole (theta = 0) to the top pole (theta = pi)."""
    th = np.linspace(0.0, np.pi, rings)
    r = np.sin(th) * (1.0 - widen_top * np.cos(th))
    z = -np.cos(th) * squash
    z = z + bottom_dimple * np.exp(-((th / 0.32) ** 2)) - top_dimple * np.exp(-(((np.pi - th) / 0.32) ** 2))
    r[0] = r[-1] = 0.0
    return np.stack([r, z], -1), th / np.pi


def _fruit(
    rng: np.random.Generator,
    category: str,
    seed: int,
    skin_tile: np.ndarray,
    squash: float,
    top_dimple: float,
    bottom_dimple: float,
    widen_top: float,
    lobes: int,
    lobe_amp: float,
    stem: tuple[float, float, float, tuple[float, float, float]],
) -> TexturedShape:
    """A near-spherical fruit from the parametric sphere profile."""
    prof, s = _sphere_profile(64, squash, top_dimple, bottom_dimple, widen_top)
    return _skin_and_stem(rng, category, seed, prof, s, skin_tile, lobes, lobe_amp, stem, stem_sink=0.05)


def _skin_and_stem(
    rng: np.random.Generator,
    category: str,
    seed: int,
    prof: np.ndarray,
    s: np.ndarray,
    tile: np.ndarray,
    lobes: int,
    lobe_amp: float,
    stem: tuple[float, float, float, tuple[float, float, float]],
    stem_sink: float,
) -> TexturedShape:
    """Revolve the skin profile ``prof [M, 2]`` (r, z) with ``lobes`` radial lobes, add a capsule
    stem (length, radius, lean, bark colour) sunk ``stem_sink`` into the top pole."""
    phase = rng.uniform(0, 2 * np.pi)

    def radial(phi: np.ndarray, ss: np.ndarray) -> np.ndarray:
        return 1.0 + lobe_amp * np.cos(lobes * phi + phase) * np.sin(np.pi * ss)

    v, f, uv, _ = revolve(prof, 96, s, radial)
    body = Part(v, f, uv, "skin")
    top_z = float(prof[-1, 1])
    length, radius, lean, colour = stem
    tip = np.array([lean * rng.uniform(-1, 1), lean * rng.uniform(-1, 1), top_z + length])
    st = capsule([0.0, 0.0, top_z - stem_sink], tip, radius, radius * 0.7, "stem", segments=12, rings=12)
    stem_tile = stem_bark(60, 60, rng, colour)
    return assemble(
        [(body, tile, True), (st, stem_tile, True)],
        LABELS,
        Atlas(512),
        category,
        seed,
        f"texmorph_datasets.shapes:{category}",
        VERSION,
    )


def apple(seed: int = 0) -> TexturedShape:
    """An apple: wider at the top, dimpled at both poles, five faint lobes, woody stem."""
    rng = np.random.default_rng([seed, 201])
    tile = apple_skin(380, 508, rng)
    return _fruit(
        rng,
        "apple",
        seed,
        tile,
        squash=rng.uniform(0.82, 0.9),
        top_dimple=rng.uniform(0.25, 0.32),
        bottom_dimple=rng.uniform(0.12, 0.18),
        widen_top=rng.uniform(0.08, 0.14),
        lobes=5,
        lobe_amp=0.025,
        stem=(0.32, 0.035, 0.08, (0.36, 0.23, 0.10)),
    )


def orange(seed: int = 0) -> TexturedShape:
    """An orange: slightly oblate sphere, shallow navel, short green calyx."""
    rng = np.random.default_rng([seed, 202])
    tile = orange_skin(380, 508, rng)
    return _fruit(
        rng,
        "orange",
        seed,
        tile,
        squash=rng.uniform(0.9, 0.96),
        top_dimple=0.06,
        bottom_dimple=0.04,
        widen_top=0.0,
        lobes=9,
        lobe_amp=0.008,
        stem=(0.06, 0.07, 0.01, (0.30, 0.42, 0.12)),
    )


def _revolved(
    rng: np.random.Generator,
    category: str,
    seed: int,
    control: np.ndarray,
    tile: np.ndarray,
    lobes: int,
    lobe_amp: float,
    stem: tuple[float, float, float, tuple[float, float, float]],
) -> TexturedShape:
    """A fruit from a profile ``control [M, 2]`` of (r, z) from the bottom pole to the top."""
    prof, s = resample(chaikin(control, 4), 72)
    prof[0, 0] = prof[-1, 0] = 0.0
    return _skin_and_stem(rng, category, seed, prof, s, tile, lobes, lobe_amp, stem, stem_sink=0.04)


def pear(seed: int = 0) -> TexturedShape:
    """A pear: round bottom bulb narrowing to a neck (seeded bulb, neck and length), speckled
    green-yellow skin with a blush, long woody stem."""
    rng = np.random.default_rng([seed, 203])
    tile = pear_skin(380, 508, rng)
    b, n, L = rng.uniform(0.5, 0.62), rng.uniform(0.22, 0.32), rng.uniform(1.15, 1.45)
    control = np.array(
        [
            [0.0, 0.0],
            [0.3 * b, 0.0],
            [0.9 * b, 0.1],
            [b, 0.3],
            [0.85 * b, 0.5],
            [n * 1.2, 0.72 * L],
            [n, 0.88 * L],
            [0.5 * n, L],
            [0.0, L - 0.02],
        ]
    )
    return _revolved(rng, "pear", seed, control, tile, 3, 0.02, (0.3, 0.03, 0.1, (0.34, 0.24, 0.12)))


def lemon(seed: int = 0) -> TexturedShape:
    """A lemon: prolate, with a nipple at each end; yellow pored peel, small green calyx."""
    rng = np.random.default_rng([seed, 204])
    tile = orange_skin(380, 508, rng, colour=(0.97, 0.85, 0.2))
    r, L, nip = rng.uniform(0.42, 0.5), rng.uniform(1.1, 1.35), rng.uniform(0.05, 0.1)
    control = np.array(
        [
            [0.0, -nip],
            [0.08, 0.0],
            [0.35 * r, 0.08 * L],
            [0.85 * r, 0.25 * L],
            [r, 0.5 * L],
            [0.85 * r, 0.75 * L],
            [0.35 * r, 0.92 * L],
            [0.08, L],
            [0.0, L + nip],
        ]
    )
    return _revolved(rng, "lemon", seed, control, tile, 0, 0.0, (0.04, 0.05, 0.0, (0.35, 0.45, 0.15)))


def banana(seed: int = 0) -> TexturedShape:
    """A banana: a five-ridged tube along a seeded arc, tapering to a dark tip, with a stem."""
    rng = np.random.default_rng([seed, 205])
    bend, L, r = rng.uniform(0.6, 1.0), rng.uniform(1.8, 2.3), rng.uniform(0.17, 0.21)
    t = np.linspace(0, 1, 24)
    ang = (t - 0.5) * bend
    R = L / bend
    path = np.stack([R * np.sin(ang), np.zeros_like(t), R * (1 - np.cos(ang))], -1)
    radii = r * np.sin(np.pi * (0.08 + 0.84 * t)) ** 0.5
    body = tube(path, radii, "skin", 40, 60, cap_rings=4, ridges=5, ridge_amp=0.06)
    tile = banana_skin(380, 508, rng)
    end = path[-1]
    d = path[-1] - path[-2]
    d /= np.linalg.norm(d)
    st = capsule(end - 0.05 * d, end + rng.uniform(0.18, 0.25) * d, 0.05, 0.04, "stem", 12, 12)
    return assemble(
        [(body, tile, True), (st, stem_bark(60, 60, rng, (0.45, 0.5, 0.2)), True)],
        LABELS,
        Atlas(512),
        "banana",
        seed,
        "texmorph_datasets.shapes:banana",
        VERSION,
    )
