"""Seeded solid (3D) textures, evaluated at surface points and baked into UV bitmaps.

A solid texture is a function of the 3D point, so patterns run continuously across
parts and UV seams (a giraffe's patches cross from the neck onto the body; wood grain
wraps around a table leg). Every function takes points ``P [..., 3]`` (and a seeded
``numpy.random.Generator`` or a :class:`Noise3`) and returns values ``[...]`` or colours
``[..., 3]`` in [0, 1], float sRGB.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Noise3", "voronoi", "stripes", "wood", "photo_tile", "PHOTOS"]


class Noise3:
    """3D value noise on a periodic random lattice (``size^3`` cells), smoothstep-trilinear.

    >>> n = Noise3(np.random.default_rng(0))
    >>> v = n(np.zeros((4, 3)))
    >>> bool(((v >= 0) & (v <= 1)).all())
    True
    """

    def __init__(self, rng: np.random.Generator, size: int = 32):
        self.size = int(size)
        self.lattice = rng.random((self.size,) * 3)
        self.offset = rng.uniform(0, self.size, 3)

    def __call__(self, P: np.ndarray, scale: float = 1.0) -> np.ndarray:
        p = np.asarray(P, dtype=np.float64) * scale + self.offset
        i0 = np.floor(p).astype(np.int64)
        t = p - i0
        t = t * t * (3 - 2 * t)
        n = self.size
        i0 %= n
        i1 = (i0 + 1) % n
        L = self.lattice
        out = 0.0
        for dx, wx in ((0, 1 - t[..., 0]), (1, t[..., 0])):
            ix = i0[..., 0] if dx == 0 else i1[..., 0]
            for dy, wy in ((0, 1 - t[..., 1]), (1, t[..., 1])):
                iy = i0[..., 1] if dy == 0 else i1[..., 1]
                for dz, wz in ((0, 1 - t[..., 2]), (1, t[..., 2])):
                    iz = i0[..., 2] if dz == 0 else i1[..., 2]
                    out = out + wx * wy * wz * L[ix, iy, iz]
        return out

    def fbm(self, P: np.ndarray, scale: float = 1.0, octaves: int = 4) -> np.ndarray:
        """Fractal sum of octaves, normalised to [0, 1]."""
        total, amp, norm = 0.0, 1.0, 0.0
        for o in range(octaves):
            total = total + amp * self(P, scale * 2**o)
            norm += amp
            amp *= 0.5
        return total / norm


def voronoi(P: np.ndarray, sites: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distances to the nearest and second-nearest ``sites [S, 3]`` and the nearest's index."""
    from scipy.spatial import cKDTree

    p = np.asarray(P, dtype=np.float64)
    d, i = cKDTree(sites).query(p.reshape(-1, 3), k=2)
    shape = p.shape[:-1]
    return d[:, 0].reshape(shape), d[:, 1].reshape(shape), i[:, 0].reshape(shape)


def stripes(x: np.ndarray, period: float, duty: float = 0.5, soft: float = 0.08) -> np.ndarray:
    """Soft periodic stripes of coordinate ``x``: 1 on the stripe, 0 between."""
    ph = np.mod(np.asarray(x) / period, 1.0)
    d = np.abs(ph - 0.5) * 2  # 0 at the stripe centre, 1 at its edge of the period
    return 1.0 - np.clip((d - duty) / soft + 0.5, 0.0, 1.0)


def wood(
    P: np.ndarray,
    noise: Noise3,
    axis: int,
    colour: np.ndarray,
    ring_scale: float = 18.0,
    centre: np.ndarray | None = None,
) -> np.ndarray:
    """Wood grain: rings around a log axis (``axis`` 0/1/2) warped by noise, plus fine fibre."""
    p = np.asarray(P, dtype=np.float64)
    c = np.zeros(3) if centre is None else np.asarray(centre, float)
    q = p - c
    others = [k for k in range(3) if k != axis]
    r = np.sqrt(q[..., others[0]] ** 2 + 1.7 * q[..., others[1]] ** 2)
    warp = noise.fbm(p * np.array([1.0 if k != axis else 0.15 for k in range(3)]), 3.0, 3)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (r * ring_scale + 2.5 * warp))
    fibre = noise(p * np.array([40.0 if k != axis else 2.0 for k in range(3)]), 1.0)
    t = 0.55 * rings**3 + 0.25 * fibre
    col = np.asarray(colour, float)
    return np.clip(col * (1.05 - 0.45 * t)[..., None], 0, 1)


#: scikit-image's bundled photographs used as texture content (public domain or CC0; see
#: docs/datasets.md): name -> skimage.data function name.
PHOTOS = ("astronaut", "chelsea", "coffee", "rocket", "hubble_deep_field", "immunohistochemistry")


def photo_tile(name: str, h: int, w: int) -> np.ndarray:
    """A bundled scikit-image photograph resized (cover + centre crop) to ``[h, w, 3]`` float sRGB."""
    import skimage.data
    from PIL import Image

    if name not in PHOTOS:
        raise ValueError(f"unknown photo {name!r}; available: {', '.join(PHOTOS)}")
    img = np.asarray(getattr(skimage.data, name)())
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, -1)
    ih, iw = img.shape[:2]
    s = max(h / ih, w / iw)
    nh, nw = max(h, int(round(ih * s))), max(w, int(round(iw * s)))
    im = Image.fromarray(img[..., :3].astype(np.uint8)).resize((nw, nh), Image.LANCZOS)
    y0, x0 = (nh - h) // 2, (nw - w) // 2
    return np.asarray(im, dtype=np.float64)[y0 : y0 + h, x0 : x0 + w] / 255.0
