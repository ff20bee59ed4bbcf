"""Furniture from parts (boxes and cylinders): chairs, tables, stools. +Z up; a chair's
seat faces +X (its back is at -X). Wood is a solid texture (growth rings warped by noise
plus fibre) baked into each part's chart, so the grain runs along each piece."""

from __future__ import annotations

import numpy as np

from ..solid import Noise3, photo_tile, wood
from ..textures import Atlas, fbm, mix
from .geometry import Part, Solid, TexturedShape, assemble, box, cylinder

__all__ = ["chair", "table", "stool", "VERSION", "WOODS"]

VERSION = "1"
WOODS = (
    np.array([0.72, 0.5, 0.3]),
    np.array([0.55, 0.33, 0.18]),
    np.array([0.85, 0.7, 0.5]),
    np.array([0.38, 0.22, 0.12]),
)


def _wood_solid(noise: Noise3, colour: np.ndarray, axis: int, h: int, w: int, centre=None) -> Solid:
    return Solid(h, w, lambda P, N: wood(P, noise, axis, colour, centre=centre))


def _fabric(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Woven upholstery: a coloured twill with a slight mottle (a 2D tile, charts are flat)."""
    c = np.array([(0.6, 0.15, 0.15), (0.2, 0.3, 0.55), (0.3, 0.45, 0.3), (0.75, 0.65, 0.45)][int(rng.integers(4))])
    yy, xx = np.mgrid[0:h, 0:w]
    twill = ((xx + yy) // 3) % 2
    m = fbm(h, w, (4, 6), rng, octaves=2, periodic_x=False)
    return np.clip(mix(c * 0.8, c * 1.1, 0.5 * twill + 0.5 * m), 0, 1)


def chair(seed: int = 0) -> TexturedShape:
    """A chair: box seat (wood or upholstered), four square or round legs, a back of two posts
    with a top rail and slats or a solid panel."""
    rng = np.random.default_rng([seed, 501])
    noise = Noise3(rng)
    col = WOODS[int(rng.integers(len(WOODS)))] * rng.uniform(0.9, 1.1)
    sw, sd, st = rng.uniform(0.42, 0.5), rng.uniform(0.4, 0.5), rng.uniform(0.04, 0.07)
    sh = rng.uniform(0.42, 0.5)
    bh = rng.uniform(0.4, 0.6)
    lr = rng.uniform(0.022, 0.035)
    round_legs = rng.random() < 0.5
    parts: list[tuple[Part, object, bool]] = []
    seat = box([0, 0, sh], [sd, sw, st], "seat")
    if rng.random() < 0.5:
        parts.append((seat, _fabric(rng, 200, 300), False))
    else:
        parts.append((seat, _wood_solid(noise, col, 0, 200, 300), False))
    for sx in (1, -1):
        for sy in (1, -1):
            x, y = sx * (sd - 1.5 * lr), sy * (sw - 1.5 * lr)
            if round_legs:
                leg = cylinder([x, y, 0], [x, y, sh - st], lr, "leg", 16, 8)
            else:
                leg = box([x, y, 0.5 * (sh - st)], [lr, lr, 0.5 * (sh - st)], "leg", 4)
            parts.append((leg, _wood_solid(noise, col, 2, 48, 96), round_legs))
    x = -(sd - 1.5 * lr)
    for sy in (1, -1):  # back posts
        post = box([x, sy * (sw - 1.5 * lr), sh + st + 0.5 * bh], [lr, lr, 0.5 * bh + st], "back", 4)
        parts.append((post, _wood_solid(noise, col, 2, 48, 96), False))
    top = box([x, 0, sh + st + bh - 0.05], [lr * 0.9, sw, 0.05], "back", 6)
    parts.append((top, _wood_solid(noise, col, 1, 48, 192), False))
    if rng.random() < 0.5:  # slats
        n = int(rng.integers(3, 6))
        for k in range(n):
            yk = -sw + 2 * sw * (k + 1) / (n + 1)
            slat = box([x, yk, sh + st + 0.5 * (bh - 0.1)], [lr * 0.6, 0.025, 0.5 * (bh - 0.1)], "back", 4)
            parts.append((slat, _wood_solid(noise, col, 2, 32, 64), False))
    else:
        panel = box([x, 0, sh + st + 0.5 * bh], [lr * 0.6, sw - 2 * lr, 0.35 * bh], "back", 6)
        parts.append((panel, _wood_solid(noise, col, 1, 128, 192), False))
    return assemble(
        parts,
        ("seat", "back", "leg"),
        Atlas(1024),
        "chair",
        seed,
        "texmorph_datasets.shapes:chair",
        VERSION,
        {"round_legs": bool(round_legs)},
    )


def table(seed: int = 0) -> TexturedShape:
    """A table: a rectangular or round top on four legs (square or round, with an apron) or on
    a pedestal; wooden, and on some seeds a photograph inlaid in the top."""
    rng = np.random.default_rng([seed, 502])
    noise = Noise3(rng)
    col = WOODS[int(rng.integers(len(WOODS)))] * rng.uniform(0.9, 1.1)
    H = rng.uniform(0.7, 0.8)
    tt = rng.uniform(0.035, 0.06)
    parts: list[tuple[Part, object, bool]] = []
    photo = ("coffee", "hubble_deep_field", "astronaut")[int(rng.integers(3))] if rng.random() < 0.4 else None
    if rng.random() < 0.6:  # rectangular, four legs and an apron
        L, W = rng.uniform(0.7, 1.0), rng.uniform(0.4, 0.6)
        top = box([0, 0, H - tt], [L, W, tt], "top", 10)

        def top_fn(P, N, L=L, W=W):
            c = wood(P, noise, 0, col)
            if photo is not None:
                inlay = (np.abs(P[..., 0]) < 0.6 * L) & (np.abs(P[..., 1]) < 0.6 * W) & (N[..., 2] > 0.9)
                img = photo_tile(photo, 256, 256)
                iu = np.clip(((P[..., 0] / (0.6 * L)) + 1) / 2 * 255, 0, 255).astype(int)
                iv = np.clip(((P[..., 1] / (0.6 * W)) + 1) / 2 * 255, 0, 255).astype(int)
                c = np.where(inlay[..., None], img[iv, iu], c)
            return c

        parts.append((top, Solid(256, 384, top_fn), False))
        lr = rng.uniform(0.03, 0.05)
        for sx in (1, -1):
            for sy in (1, -1):
                x, y = sx * (L - 2 * lr), sy * (W - 2 * lr)
                if rng.random() < 0.5:
                    leg = cylinder([x, y, 0], [x, y, H - 2 * tt], lr, "leg", 16, 8, radius1=lr * 1.2)
                else:
                    leg = box([x, y, 0.5 * (H - 2 * tt)], [lr, lr, 0.5 * (H - 2 * tt)], "leg", 4)
                parts.append((leg, _wood_solid(noise, col, 2, 48, 96), False))
        for sy in (1, -1):
            parts.append(
                (
                    box([0, sy * (W - 2 * lr), H - 2 * tt - 0.05], [L - 2 * lr, 0.012, 0.05], "top", 6),
                    _wood_solid(noise, col, 0, 48, 192),
                    False,
                )
            )
    else:  # round top on a pedestal
        R = rng.uniform(0.55, 0.8)
        top = cylinder([0, 0, H - 2 * tt], [0, 0, H], R, "top", 64, 4)

        def rtop(P, N, R=R):
            c = wood(P, noise, 1, col)
            if photo is not None:
                inlay = (np.hypot(P[..., 0], P[..., 1]) < 0.6 * R) & (N[..., 2] > 0.9)
                img = photo_tile(photo, 256, 256)
                iu = np.clip(((P[..., 0] / (0.6 * R)) + 1) / 2 * 255, 0, 255).astype(int)
                iv = np.clip(((P[..., 1] / (0.6 * R)) + 1) / 2 * 255, 0, 255).astype(int)
                c = np.where(inlay[..., None], img[iv, iu], c)
            return c

        parts.append((top, Solid(256, 512, rtop), True))
        pr = rng.uniform(0.05, 0.08)
        parts.append(
            (cylinder([0, 0, 0.06], [0, 0, H - 2 * tt], pr, "leg", 24, 12), _wood_solid(noise, col, 2, 64, 128), True)
        )
        parts.append(
            (
                cylinder([0, 0, 0], [0, 0, 0.06], rng.uniform(0.3, 0.45), "leg", 48, 3, radius1=pr * 1.5),
                _wood_solid(noise, col, 0, 64, 256),
                True,
            )
        )
    return assemble(
        parts, ("top", "leg"), Atlas(1024), "table", seed, "texmorph_datasets.shapes:table", VERSION, {"photo": photo}
    )


def stool(seed: int = 0) -> TexturedShape:
    """A stool: a round (or square) seat on three or four splayed legs joined by rungs;
    natural wood or a painted seat."""
    rng = np.random.default_rng([seed, 503])
    noise = Noise3(rng)
    col = WOODS[int(rng.integers(len(WOODS)))] * rng.uniform(0.9, 1.1)
    H = rng.uniform(0.5, 0.8)
    R = rng.uniform(0.18, 0.26)
    n = int(rng.integers(3, 5))
    splay = rng.uniform(0.03, 0.1)
    lr = rng.uniform(0.018, 0.026)
    parts: list[tuple[Part, object, bool]] = []
    paint = np.array([(0.75, 0.15, 0.12), (0.12, 0.35, 0.55), (0.95, 0.8, 0.2)][int(rng.integers(3))])
    painted = rng.random() < 0.4
    if rng.random() < 0.7:
        seat = cylinder([0, 0, H - 0.04], [0, 0, H], R, "seat", 48, 3)
        periodic = True
    else:
        seat = box([0, 0, H - 0.02], [R * 0.9, R * 0.9, 0.02], "seat", 6)
        periodic = False
    if painted:
        parts.append(
            (
                seat,
                Solid(128, 256, lambda P, N: np.clip(paint * (0.92 + 0.1 * noise(P, 30.0))[..., None], 0, 1)),
                periodic,
            )
        )
    else:
        parts.append((seat, _wood_solid(noise, col, 0, 128, 256), periodic))
    feet = []
    for k in range(n):
        a = 2 * np.pi * (k + 0.5) / n
        d = np.array([np.cos(a), np.sin(a), 0.0])
        top = d * 0.7 * R + [0, 0, H - 0.04]
        foot = d * (0.7 * R + splay + 0.1 * H) + [0, 0, 0]
        feet.append((top, foot))
        parts.append(
            (cylinder(foot, top, lr, "leg", 14, 10, radius1=lr * 1.15), _wood_solid(noise, col, 2, 48, 96), True)
        )
    zr = 0.35 * H
    for k in range(n):  # rungs between neighbouring legs
        (t0, f0), (t1, f1) = feet[k], feet[(k + 1) % n]
        s = zr / (H - 0.04)
        p0 = f0 + s * (t0 - f0)
        p1 = f1 + s * (t1 - f1)
        parts.append((cylinder(p0, p1, 0.6 * lr, "leg", 10, 8), _wood_solid(noise, col, 0, 32, 96), True))
    return assemble(
        parts,
        ("seat", "leg"),
        Atlas(1024),
        "stool",
        seed,
        "texmorph_datasets.shapes:stool",
        VERSION,
        {"legs": n, "painted": bool(painted)},
    )
