"""Simple four-legged animals from ellipsoid and capsule parts, facing +X, +Z up.

Parts overlap (the mesh is a union of closed surfaces, not a boolean union); each part
has its own chart in a 512x512 atlas, textured with fur noise (dog) or patches (cow).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..textures import Atlas, fur, patches, stem_bark
from .geometry import Part, TexturedShape, assemble, capsule, ellipsoid

__all__ = ["dog", "cow", "VERSION"]

VERSION = "1"
LABELS = ("body", "leg", "neck", "head", "tail")


@dataclass(frozen=True)
class _Build:
    """Proportions in body lengths (scaled per seed)."""

    body: tuple[float, float, float]  # radii
    body_z: float  # body centre height
    leg_r: tuple[float, float]  # top, bottom radius
    hip_x: float
    hip_y: float
    neck_end: tuple[float, float]  # (x, z) of the head joint
    neck_r: float
    head: tuple[float, float, float]
    snout: tuple[float, float, float]
    tail_end: tuple[float, float, float]
    tail_r: float


def _animal(b: _Build, rng: np.random.Generator, tex, category: str, seed: int, extras) -> TexturedShape:
    j = lambda x, a=0.06: x * rng.uniform(1 - a, 1 + a)  # noqa: E731 - per-seed jitter
    bx, by, bz = j(b.body[0]), j(b.body[1]), j(b.body[2])
    zc = b.body_z
    parts: list[tuple[Part, np.ndarray, bool]] = []
    parts.append((ellipsoid([0, 0, zc], [bx, by, bz], "body", segments=48, rings=32), tex("body", 124, 252), True))
    hx, hy = b.hip_x * bx, b.hip_y * by
    for sx in (1, -1):
        for sy in (1, -1):
            top = [sx * hx, sy * hy, zc - 0.3 * bz]
            foot = [sx * hx + 0.03 * sx, sy * hy * 1.05, j(b.leg_r[1], 0.02)]
            parts.append((capsule(top, foot, j(b.leg_r[0], 0.03), b.leg_r[1], "leg", 16, 20), tex("leg", 60, 60), True))
    nx, nz = b.neck_end
    shoulder = [0.75 * bx, 0, zc + 0.2 * bz]
    parts.append((capsule(shoulder, [nx, 0, nz], b.neck_r, b.neck_r * 0.8, "neck", 20, 16), tex("neck", 60, 124), True))
    head_c = np.array([nx + 0.4 * b.head[0], 0, nz + 0.2 * b.head[2]])
    parts.append((ellipsoid(head_c, [j(b.head[0]), b.head[1], b.head[2]], "head", segments=32, rings=20),
                  tex("head", 124, 124), True))
    snout_c = head_c + np.array([b.head[0] * 0.85, 0, -0.35 * b.head[2]])
    parts.append((ellipsoid(snout_c, b.snout, "head", segments=24, rings=16), tex("snout", 60, 60), True))
    tail_root = [-0.92 * bx, 0, zc + 0.35 * bz]
    parts.append((capsule(tail_root, b.tail_end, b.tail_r, b.tail_r * 0.6, "tail", 12, 16), tex("tail", 60, 60), True))
    for p in extras(head_c, b):
        parts.append(p)
    return assemble(parts, LABELS, Atlas(512), category, seed, f"texmorph_datasets.shapes:{category}", VERSION)


def dog(seed: int = 0) -> TexturedShape:
    """A dog-like quadruped: slim body, long legs, upturned tail, floppy ears."""
    rng = np.random.default_rng([seed, 301])
    coat = np.array([0.55, 0.36, 0.18]) * rng.uniform(0.8, 1.15)
    belly = np.array([0.88, 0.80, 0.66])

    def tex(part: str, h: int, w: int) -> np.ndarray:
        if part == "snout":
            return fur(h, w, rng, belly * 0.95)
        return fur(h, w, rng, coat, belly, 0.6 if part in ("body", "neck") else 0.0)

    b = _Build(body=(0.75, 0.26, 0.28), body_z=0.95, leg_r=(0.1, 0.075), hip_x=0.68, hip_y=0.55,
               neck_end=(0.95, 1.35), neck_r=0.15, head=(0.26, 0.19, 0.19), snout=(0.16, 0.1, 0.09),
               tail_end=(-1.12, 0.0, 1.45), tail_r=0.05)

    def ears(head_c: np.ndarray, b: _Build):
        for sy in (1, -1):
            c = head_c + np.array([-0.05, sy * 0.17, 0.02])
            yield (ellipsoid(c, [0.07, 0.035, 0.15], "head", pole="z", segments=16, rings=12),
                   fur(28, 28, rng, coat * 0.6), True)

    return _animal(b, rng, tex, "dog", seed, ears)


def cow(seed: int = 0) -> TexturedShape:
    """A cow-like quadruped: heavy body, short thick legs, horns, patched coat, tufted tail."""
    rng = np.random.default_rng([seed, 302])
    white = np.array([0.93, 0.91, 0.87])
    black = np.array([0.10, 0.09, 0.09]) if rng.random() < 0.6 else np.array([0.45, 0.25, 0.13])

    def tex(part: str, h: int, w: int) -> np.ndarray:
        if part == "snout":
            return fur(h, w, rng, np.array([0.85, 0.62, 0.58]))
        if part == "tail":
            return fur(h, w, rng, black)
        return patches(h, w, rng, white, black, coverage=0.45 if part != "leg" else 0.3)

    b = _Build(body=(0.85, 0.38, 0.38), body_z=1.0, leg_r=(0.13, 0.1), hip_x=0.7, hip_y=0.55,
               neck_end=(0.98, 1.25), neck_r=0.2, head=(0.3, 0.2, 0.2), snout=(0.17, 0.15, 0.12),
               tail_end=(-1.0, 0.0, 0.45), tail_r=0.04)

    def horns_and_ears(head_c: np.ndarray, b: _Build):
        for sy in (1, -1):
            root = head_c + np.array([-0.05, sy * 0.14, 0.12])
            yield (capsule(root, root + np.array([0.0, sy * 0.12, 0.14]), 0.035, 0.015, "head", 10, 10),
                   stem_bark(28, 28, rng, (0.85, 0.8, 0.65)), True)
            ear = head_c + np.array([-0.08, sy * 0.24, 0.04])
            yield (ellipsoid(ear, [0.05, 0.1, 0.04], "head", pole="y", segments=14, rings=10),
                   fur(28, 28, rng, white * 0.9), True)

    return _animal(b, rng, tex, "cow", seed, horns_and_ears)
