"""Seeded procedural texture bitmaps (numpy only) and a texture atlas.

Every generator takes a ``numpy.random.Generator`` and an image size and returns a float
sRGB image ``[H, W, 3]`` in [0, 1]. Row 0 is the *top* of the image, which is texture
coordinate ``v = 1`` in the OBJ / trimesh convention used by the shapes (``v`` points
up); :func:`uv_grid` gives the ``(u, v)`` of every pixel centre in that convention.

Textures are periodic in ``u`` where the shape wraps around (revolved surfaces), so no
seam shows: :func:`value_noise` wraps its lattice horizontally.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "uv_grid",
    "value_noise",
    "fbm",
    "mix",
    "ceramic_glaze",
    "apple_skin",
    "orange_skin",
    "pear_skin",
    "banana_skin",
    "stem_bark",
    "fur",
    "patches",
    "Atlas",
    "Chart",
    "to_uint8",
]


def to_uint8(img: np.ndarray) -> np.ndarray:
    """float [0, 1] -> uint8, rounded."""
    return np.clip(np.rint(np.asarray(img, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def uv_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """``(u, v)`` of every pixel centre, each ``[h, w]``; ``v = 1`` at the top row."""
    u = (np.arange(w) + 0.5) / w
    v = 1.0 - (np.arange(h) + 0.5) / h
    return np.broadcast_to(u[None, :], (h, w)).copy(), np.broadcast_to(v[:, None], (h, w)).copy()


def value_noise(
    h: int, w: int, cells: tuple[int, int], rng: np.random.Generator, periodic_x: bool = True
) -> np.ndarray:
    """Smooth value noise ``[h, w]`` in [0, 1] on a lattice of ``cells = (cy, cx)`` cells.

    Bicubic (smoothstep) interpolation of a random lattice; with ``periodic_x`` the
    lattice wraps horizontally so the left and right image edges meet seamlessly.
    """
    cy, cx = max(1, int(cells[0])), max(1, int(cells[1]))
    lattice = rng.random((cy + 1, cx + (0 if periodic_x else 1)))
    y = (np.arange(h) + 0.5) / h * cy
    x = (np.arange(w) + 0.5) / w * cx
    y0 = np.minimum(np.floor(y).astype(int), cy - 1)
    x0 = np.floor(x).astype(int)
    ty, tx = y - y0, x - x0
    ty, tx = ty * ty * (3 - 2 * ty), tx * tx * (3 - 2 * tx)
    if periodic_x:
        x0, x1 = x0 % cx, (x0 + 1) % cx
    else:
        x0 = np.minimum(x0, cx - 1)
        x1 = x0 + 1
    a = lattice[y0][:, x0]
    b = lattice[y0][:, x1]
    c = lattice[y0 + 1][:, x0]
    d = lattice[y0 + 1][:, x1]
    top = a + (b - a) * tx[None, :]
    bot = c + (d - c) * tx[None, :]
    return top + (bot - top) * ty[:, None]


def fbm(
    h: int, w: int, cells: tuple[int, int], rng: np.random.Generator, octaves: int = 4, periodic_x: bool = True
) -> np.ndarray:
    """Fractal sum of :func:`value_noise` octaves, normalised to [0, 1]."""
    total = np.zeros((h, w))
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        f = 2**o
        total += amp * value_noise(h, w, (cells[0] * f, cells[1] * f), rng, periodic_x)
        norm += amp
        amp *= 0.5
    return total / norm


def mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per-pixel blend of colours ``a`` and ``b`` (``[3]`` or ``[h, w, 3]``) by ``t`` ``[h, w]``."""
    t = np.clip(t, 0.0, 1.0)[..., None]
    return np.asarray(a) * (1 - t) + np.asarray(b) * t


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _band(v: np.ndarray, centre: float, half_width: float, soft: float = 0.004) -> np.ndarray:
    return 1.0 - _smoothstep(half_width, half_width + soft, np.abs(v - centre))


GLAZES = (  # (glaze, decoration) sRGB colours of classic ceramics
    ((0.93, 0.91, 0.85), (0.12, 0.25, 0.55)),  # cream with cobalt blue
    ((0.72, 0.82, 0.74), (0.25, 0.40, 0.32)),  # celadon with dark green
    ((0.95, 0.94, 0.92), (0.70, 0.20, 0.15)),  # white with iron red
    ((0.30, 0.42, 0.60), (0.93, 0.88, 0.70)),  # blue with cream
)


def ceramic_glaze(h: int, w: int, rng: np.random.Generator, rim_v: float, centre_v: float) -> np.ndarray:
    """Glazed ceramic for a revolved vessel: ``u`` = angle, ``v`` = profile arclength.

    ``rim_v`` is the ``v`` of the lip (bands and a repeated motif go there), ``centre_v``
    the ``v`` where the inner centre medallion starts (rings toward ``v = 1``).
    """
    glaze, deco = (np.array(c) for c in GLAZES[int(rng.integers(len(GLAZES)))])
    u, v = uv_grid(h, w)
    speckle = fbm(h, w, (16, 32), rng, octaves=3)
    img = mix(glaze, glaze * 0.88, speckle)
    dots = rng.random((h, w)) > 0.985
    img[dots] *= 0.8
    # two thin bands either side of the lip, and the lip itself
    deco_mask = _band(v, rim_v, 0.012) + _band(v, rim_v - 0.07, 0.006) + _band(v, rim_v + 0.07, 0.006)
    # a wavy garland repeated around the vessel, just inside the lip
    reps = int(rng.integers(6, 13))
    wave = rim_v + 0.13 + 0.025 * np.sin(2 * np.pi * reps * u)
    deco_mask += np.abs(v - wave) < 0.008
    petal_v = rim_v - 0.15
    petal = ((np.cos(2 * np.pi * reps * u) > 0.6) & (np.abs(v - petal_v) < 0.03)).astype(float)
    deco_mask += petal
    # concentric rings in the centre medallion
    rings = (np.sin((v - centre_v) * 2 * np.pi * 12) > 0.7) & (v > centre_v)
    deco_mask += rings * 0.8
    deco_mask = np.clip(deco_mask, 0, 1) * (0.85 + 0.15 * speckle)
    return np.clip(mix(img, deco, deco_mask), 0, 1)


def apple_skin(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """Red/yellow-green apple skin with vertical streaks and light lenticel speckles."""
    u, v = uv_grid(h, w)
    red = np.array([0.70, 0.08, 0.07]) * rng.uniform(0.85, 1.1)
    green = np.array([0.78, 0.72, 0.25])
    blush = fbm(h, w, (3, 4), rng, octaves=3)
    streak = fbm(h, w, (2, 48), rng, octaves=2)
    t = np.clip(0.35 + 0.9 * (blush - 0.5) + 0.5 * (v - 0.3) + 0.35 * (streak - 0.5), 0, 1)
    img = mix(green, red, t)
    spots = value_noise(h, w, (h // 3, w // 3), rng) > 0.9
    img[spots] = img[spots] * 0.6 + 0.4 * np.array([0.95, 0.9, 0.6])
    pole = np.minimum(v, 1 - v)  # darker russet toward both ends
    img = mix(np.array([0.35, 0.25, 0.1]), img, _smoothstep(0.0, 0.08, pole))
    return np.clip(img, 0, 1)


def orange_skin(h: int, w: int, rng: np.random.Generator, colour=(0.96, 0.52, 0.06)) -> np.ndarray:
    """Orange (or lemon: another ``colour``) peel: tone variation, fine dark pores."""
    u, v = uv_grid(h, w)
    base = np.array(colour) * rng.uniform(0.92, 1.05)
    tone = fbm(h, w, (4, 8), rng, octaves=3)
    img = mix(base, base * np.array([0.9, 0.75, 0.5]), tone * 0.8)
    pores = value_noise(h, w, (h // 2, w // 2), rng)
    img = img * (1 - 0.25 * _smoothstep(0.6, 0.9, pores))[..., None]
    pole = np.minimum(v, 1 - v)
    img = mix(np.array([0.55, 0.45, 0.1]), img, _smoothstep(0.0, 0.05, pole))
    return np.clip(img, 0, 1)


def pear_skin(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """Pear skin: green to yellow with a soft blush, dense brown lenticel speckle, russet top."""
    u, v = uv_grid(h, w)
    green = np.array([0.62, 0.72, 0.22]) * rng.uniform(0.9, 1.1)
    yellow = np.array([0.86, 0.78, 0.3])
    t = fbm(h, w, (3, 5), rng, octaves=3)
    img = mix(green, yellow, 0.3 + 0.8 * (t - 0.5) + 0.3 * v)
    blush = fbm(h, w, (2, 3), rng, octaves=2)
    img = mix(img, np.array([0.75, 0.35, 0.15]), 0.5 * _smoothstep(0.6, 0.8, blush))
    spots = value_noise(h, w, (h // 2, w // 2), rng) > 0.82
    img[spots] = img[spots] * 0.55 + 0.45 * np.array([0.45, 0.32, 0.12])
    img = mix(img, np.array([0.5, 0.35, 0.15]), 0.8 * _smoothstep(0.82, 0.98, v))
    return np.clip(img, 0, 1)


def banana_skin(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """Banana peel along ``v`` (tube arclength): yellow, green-tinged toward the stem end
    (``v = 1``), brown sugar spots by ripeness, dark tips."""
    u, v = uv_grid(h, w)
    ripe = rng.uniform(0.0, 1.0)
    yellow = np.array([0.96, 0.82, 0.18])
    img = mix(yellow, np.array([0.55, 0.7, 0.2]), (1 - ripe) * _smoothstep(0.55, 0.95, v))
    ridge = 0.5 + 0.5 * np.cos(2 * np.pi * 5 * u)
    img = img * (0.9 + 0.1 * ridge)[..., None]
    spots = value_noise(h, w, (h // 4, w // 6), rng)
    img = mix(img, np.array([0.4, 0.25, 0.08]), _smoothstep(0.92 - 0.12 * ripe, 0.97 - 0.12 * ripe, spots))
    tips = 1 - _smoothstep(0.0, 0.04, np.minimum(v, 1 - v))
    return np.clip(mix(img, np.array([0.2, 0.14, 0.06]), tips), 0, 1)


def stem_bark(h: int, w: int, rng: np.random.Generator, colour=(0.36, 0.23, 0.10)) -> np.ndarray:
    """Streaky brown (or any ``colour``) for stems and calyxes."""
    streak = fbm(h, w, (2, 12), rng, octaves=2)
    c = np.array(colour)
    return np.clip(mix(c * 0.7, c * 1.2, streak), 0, 1)


def fur(h: int, w: int, rng: np.random.Generator, colour, light=None, light_amount: float = 0.0) -> np.ndarray:
    """Short-hair fur: fine streaky noise along ``v`` over ``colour``; optionally lighter
    ``light`` toward ``v = 0`` (the part's underside) by ``light_amount``."""
    u, v = uv_grid(h, w)
    c = np.array(colour)
    fine = fbm(h, w, (max(2, h // 6), max(4, w // 3)), rng, octaves=2)
    coarse = fbm(h, w, (3, 6), rng, octaves=3)
    img = mix(c * 0.75, c * 1.15, 0.6 * fine + 0.4 * coarse)
    if light is not None and light_amount > 0:
        img = mix(img, np.array(light), light_amount * (1 - _smoothstep(0.15, 0.45, v)))
    return np.clip(img, 0, 1)


def patches(h: int, w: int, rng: np.random.Generator, base, patch, coverage: float = 0.4) -> np.ndarray:
    """Cow-like patches: ``patch`` colour where low-frequency noise exceeds a threshold."""
    n = fbm(h, w, (3, 5), rng, octaves=3)
    thr = np.quantile(n, 1 - coverage)
    mask = _smoothstep(thr - 0.01, thr + 0.01, n)
    img = mix(np.array(base), np.array(patch), mask)
    grain = fbm(h, w, (max(2, h // 6), max(4, w // 3)), rng, octaves=2)
    return np.clip(img * (0.9 + 0.15 * grain)[..., None], 0, 1)


@dataclass(frozen=True)
class Chart:
    """A rectangle of the atlas, in pixels: columns ``x0..x0+w``, rows ``y0..y0+h``."""

    x0: int
    y0: int
    w: int
    h: int


class Atlas:
    """A square texture atlas filled with per-part charts by shelf packing.

    Each chart gets a ``pad``-pixel border (its edge pixels repeated, or wrapped for
    u-periodic charts) so bilinear filtering never bleeds a neighbour's colours in.

    >>> atlas = Atlas(64)
    >>> c = atlas.add(np.zeros((16, 32, 3)))
    >>> atlas.to_atlas_uv(c, np.array([[0.0, 0.0], [1.0, 1.0]])).round(4).tolist()
    [[0.0312, 0.7188], [0.5312, 0.9688]]
    """

    def __init__(self, size: int, pad: int = 2):
        self.size, self.pad = int(size), int(pad)
        self.image = np.zeros((self.size, self.size, 3))
        self._x = self._y = self._shelf_h = 0

    def add(self, tile: np.ndarray, periodic_u: bool = True) -> Chart:
        """Place ``tile`` (``[h, w, 3]``, excluding padding); returns its padded chart."""
        th, tw = tile.shape[:2]
        h, w = th + 2 * self.pad, tw + 2 * self.pad
        if self._x + w > self.size:
            self._x, self._y, self._shelf_h = 0, self._y + self._shelf_h, 0
        if self._y + h > self.size or w > self.size:
            raise ValueError(f"atlas of {self.size}px is full: cannot place a {tw}x{th} tile at shelf y={self._y}")
        p = self.pad
        padded = np.pad(tile, ((p, p), (0, 0), (0, 0)), mode="edge")
        padded = np.pad(padded, ((0, 0), (p, p), (0, 0)), mode="wrap" if periodic_u else "edge")
        self.image[self._y : self._y + h, self._x : self._x + w] = padded
        chart = Chart(self._x, self._y, w, h)
        self._x += w
        self._shelf_h = max(self._shelf_h, h)
        return chart

    def to_atlas_uv(self, chart: Chart, uv: np.ndarray) -> np.ndarray:
        """Map chart-local ``uv`` ``[N, 2]`` in [0, 1]^2 (v up) into atlas ``uv`` (v up)."""
        p, s = self.pad, float(self.size)
        x = chart.x0 + p + uv[:, 0] * (chart.w - 2 * p)
        y = chart.y0 + p + (1.0 - uv[:, 1]) * (chart.h - 2 * p)  # row from the top
        return np.stack([x / s, 1.0 - y / s], axis=-1)
