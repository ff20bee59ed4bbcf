"""Birds (goose, duck): their own family, facing +X, +Z up.

Body and breast ellipsoids, an S-curved neck tube, head with beak and eyes, flattened
wings folded on the sides, a raised tail, thin legs with flat webbed feet. Plumage is a
solid texture (feather scallops, colour zones by height and along the neck).
"""

from __future__ import annotations

import numpy as np

from ..solid import Noise3, stripes
from ..textures import Atlas
from .geometry import Part, Solid, TexturedShape, assemble, capsule, ellipsoid, tube

__all__ = ["goose", "duck", "VERSION", "LABELS"]

VERSION = "1"
LABELS = ("body", "neck", "head", "wing", "leg", "tail")


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _bird(
    rng: np.random.Generator,
    category: str,
    seed: int,
    body,
    neck_len: float,
    neck_r: float,
    head_r: float,
    beak_len: float,
    leg_len: float,
    paint,
) -> TexturedShape:
    noise = Noise3(rng)
    bx, by, bz = body
    zc = leg_len + 0.8 * bz
    parts: list[tuple[Part, object, bool]] = []

    def add(part: Part, h: int, w: int, key: str | None = None):
        lab = key or part.label
        parts.append((part, Solid(h, w, lambda P, N: paint(lab, P, N, noise)), True))

    R_body = _rot("y", -8)
    add(
        ellipsoid([0, 0, 0], [bx, by, bz], "body", segments=64, rings=40).transformed(R_body, np.array([0, 0, zc])),
        240,
        480,
    )
    add(
        ellipsoid([0.45 * bx, 0, zc + 0.05 * bz], [0.55 * bx, 0.95 * by, 0.95 * bz], "body", segments=40, rings=28),
        128,
        256,
        "breast",
    )
    base = np.array([0.75 * bx, 0, zc + 0.45 * bz])
    top = base + np.array([0.12 * neck_len, 0, neck_len])
    path = [
        base - [0.1 * bx, 0, 0.15 * bz],
        base + [0.18 * neck_len, 0, 0.3 * neck_len],
        base + [0.0, 0, 0.65 * neck_len],
        top,
    ]
    add(tube(path, [neck_r * 1.5, neck_r * 1.05, neck_r, neck_r * 0.95], "neck", 24, 40), 96, 320)
    head_c = top + np.array([0.35 * head_r, 0, 0.3 * head_r])
    add(ellipsoid(head_c, [1.35 * head_r, 0.85 * head_r, head_r], "head", segments=32, rings=24), 96, 192)
    b0 = head_c + np.array([1.0 * head_r, 0, -0.2 * head_r])
    add(
        capsule(b0, b0 + np.array([beak_len, 0, -0.2 * beak_len]), 0.45 * head_r, 0.18 * head_r, "head", 20, 16),
        48,
        96,
        "beak",
    )
    for sy in (1, -1):
        add(
            ellipsoid(
                head_c + np.array([0.55 * head_r, sy * 0.7 * head_r, 0.25 * head_r]),
                [0.14 * head_r] * 3,
                "head",
                segments=12,
                rings=8,
            ),
            16,
            32,
            "eye",
        )
        wing = ellipsoid([0, 0, 0], [0.85 * bx, 0.14 * by, 0.55 * bz], "wing", segments=40, rings=24)
        R = _rot("y", -12) @ _rot("x", sy * 12)
        add(wing.transformed(R, np.array([-0.12 * bx, sy * 0.9 * by, zc + 0.25 * bz])), 96, 256)
        hip = np.array([0.05 * bx, sy * 0.4 * by, zc - 0.6 * bz])
        foot = np.array([0.1 * bx, sy * 0.42 * by, 0.02])
        add(capsule(hip, foot, 0.07 * by, 0.045 * by, "leg", 12, 16), 32, 64, "leg")
        add(
            ellipsoid(foot + [0.16 * bx, 0, 0.0], [0.2 * bx, 0.22 * by, 0.02], "leg", segments=16, rings=10),
            32,
            64,
            "foot",
        )
    tail = ellipsoid([0, 0, 0], [0.35 * bx, 0.45 * by, 0.12 * bz], "tail", segments=24, rings=16)
    add(tail.transformed(_rot("y", -25), np.array([-1.05 * bx, 0, zc + 0.35 * bz])), 64, 128)
    return assemble(parts, LABELS, Atlas(1024), category, seed, f"texmorph_datasets.shapes:{category}", VERSION)


def _feathers(P: np.ndarray, noise: Noise3, colour, edge, period: float = 0.07) -> np.ndarray:
    """Rows of scalloped feathers: darker centres, pale edges, along the body axis."""
    x = P[..., 0] + 0.4 * np.abs(P[..., 2] - P[..., 2].mean()) + 0.03 * noise(P, 8.0)
    sc = stripes(x + 0.02 * np.sin(P[..., 1] * 60 + P[..., 2] * 60), period, 0.15, 0.2)
    c = np.asarray(colour, float) * (0.9 + 0.2 * noise(P, 20.0))[..., None]
    return c * (1 - sc[..., None]) + np.asarray(edge, float) * sc[..., None]


def goose(seed: int = 0) -> TexturedShape:
    """A goose: long S-neck, heavy body; Canada (black neck, white chin strap), greylag
    (grey-brown, orange beak) or domestic white plumage."""
    rng = np.random.default_rng([seed, 401])
    style = int(rng.integers(3))
    body = (rng.uniform(0.58, 0.7), rng.uniform(0.28, 0.33), rng.uniform(0.3, 0.35))
    beak_c = np.array([0.12, 0.1, 0.1]) if style == 0 else np.array([0.95, 0.55, 0.15])
    leg_c = np.array([0.12, 0.1, 0.1]) if style == 0 else np.array([0.95, 0.6, 0.35])
    body_c = [np.array([0.5, 0.4, 0.3]), np.array([0.55, 0.52, 0.48]), np.array([0.95, 0.94, 0.9])][style]

    def paint(label, P, N, noise):
        if label == "eye":
            return np.broadcast_to(np.array([0.04, 0.03, 0.03]), P.shape).copy()
        if label == "beak":
            return beak_c * (0.9 + 0.1 * noise(P, 20.0))[..., None]
        if label in ("leg", "foot"):
            return leg_c * (0.9 + 0.1 * noise(P, 20.0))[..., None]
        if style == 0 and label in ("neck", "head"):
            c = np.broadcast_to(np.array([0.08, 0.07, 0.07]), P.shape).copy()
            if label == "head":  # white chin strap on the cheeks
                strap = np.clip((np.abs(N[..., 1]) - 0.55) / 0.1, 0, 1) * (N[..., 2] < 0.4)
                c = c * (1 - strap[..., None]) + np.array([0.95, 0.94, 0.9]) * strap[..., None]
            return c
        if label in ("neck", "head", "breast"):
            return body_c * (1.05 + 0.1 * noise(P, 12.0))[..., None]
        edge = np.clip(body_c * 1.35 + 0.1, 0, 1)
        c = _feathers(P, noise, body_c * (0.85 if label in ("wing", "tail") else 1.0), edge)
        belly = np.clip(-N[..., 2] * 2 - 0.6, 0, 1)
        return c * (1 - belly[..., None]) + np.array([0.92, 0.9, 0.85]) * belly[..., None]

    return _bird(
        rng,
        "goose",
        seed,
        body,
        rng.uniform(0.65, 0.85),
        rng.uniform(0.075, 0.09),
        rng.uniform(0.11, 0.13),
        rng.uniform(0.16, 0.2),
        rng.uniform(0.28, 0.36),
        paint,
    )


def duck(seed: int = 0) -> TexturedShape:
    """A duck: compact body, short neck, flat bill; mallard drake (green head, white collar,
    chestnut breast, grey flanks) or white Pekin plumage."""
    rng = np.random.default_rng([seed, 402])
    style = int(rng.integers(2))
    body = (rng.uniform(0.55, 0.65), rng.uniform(0.3, 0.36), rng.uniform(0.28, 0.32))

    def paint(label, P, N, noise):
        n = (0.9 + 0.15 * noise(P, 15.0))[..., None]
        if label == "eye":
            return np.broadcast_to(np.array([0.04, 0.03, 0.03]), P.shape).copy()
        if label == "beak":
            return np.array([0.85, 0.75, 0.2] if style == 0 else [0.98, 0.65, 0.2]) * n
        if label in ("leg", "foot"):
            return np.array([0.98, 0.55, 0.2]) * n
        if style == 1:
            return np.clip(np.array([0.96, 0.95, 0.9]) * n, 0, 1)
        if label == "head":
            return np.array([0.05, 0.35, 0.15]) * n * (1.0 + 0.5 * np.clip(N[..., 1:2] ** 2, 0, 1))
        if label == "neck":
            z = P[..., 2]
            ring = np.clip((np.abs(z - np.quantile(z, 0.55)) < 0.02) * 1.0, 0, 1)
            green = np.clip(((z - np.quantile(z, 0.55)) / 0.02), 0, 1)
            c = np.array([0.45, 0.25, 0.15]) * (1 - green[..., None]) + np.array([0.05, 0.35, 0.15]) * green[..., None]
            return (c * (1 - ring[..., None]) + ring[..., None] * 0.95) * n
        if label == "breast":
            return np.array([0.45, 0.25, 0.15]) * n
        if label in ("wing", "tail"):
            return _feathers(P, noise, np.array([0.42, 0.38, 0.34]), np.array([0.75, 0.72, 0.68]), 0.06)
        return np.array([0.7, 0.7, 0.68]) * n * (0.95 + 0.1 * stripes(P[..., 2], 0.015, 0.5, 0.3))[..., None]

    return _bird(
        rng,
        "duck",
        seed,
        body,
        rng.uniform(0.28, 0.36),
        rng.uniform(0.09, 0.11),
        rng.uniform(0.13, 0.15),
        rng.uniform(0.14, 0.18),
        rng.uniform(0.18, 0.24),
        paint,
    )
