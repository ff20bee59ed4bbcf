"""Tableware: plates, bowls, cups (with a handle) and vases as revolved profiles, glazed
(some cups and vases carry a photograph from scikit-image's bundled images).

The profile runs from the outer bottom centre, out along the underside and foot ring,
up the outer wall, over the lip and back down the inside to the inner centre, so the
vessel has real thickness. Texture ``v`` follows that arclength: the underside is near
``v = 0``, the lip in the middle, the inner centre at ``v = 1``.
"""

from __future__ import annotations

import numpy as np

from ..textures import Atlas, ceramic_glaze
from .geometry import Part, TexturedShape, assemble, chaikin, resample, revolve

__all__ = ["plate", "bowl", "cup", "vase", "VERSION", "VERSION_NEW"]

VERSION = "1"  # plate, bowl
VERSION_NEW = "1"  # cup, vase
LABELS = ("base", "wall", "rim")


def _vessel(
    control: np.ndarray,
    rng: np.random.Generator,
    category: str,
    seed: int,
    generator: str,
    base_r: float,
    rim_r: float,
    segments: int = 96,
    rings: int = 120,
) -> TexturedShape:
    prof, s = resample(chaikin(control, 4), rings)
    prof[0, 0] = prof[-1, 0] = 0.0
    v, f, uv, ring = revolve(prof, segments, s)
    # label each face by its profile segment: inside base_r is the base, beyond rim_r the rim
    mid_r = 0.5 * (prof[:-1, 0] + prof[1:, 0])
    seg_label = np.where(mid_r < base_r, 0, np.where(mid_r < rim_r, 1, 2))
    face_labels = seg_label[ring]
    part = Part(v, f, uv, "wall", face_labels, LABELS)
    rim_v = float(s[int(np.argmax(prof[:, 1]))])
    inner = np.nonzero((prof[:, 0] < base_r) & (s > rim_v))[0]
    centre_v = float(s[inner[0]]) if len(inner) else 0.9
    size = 512
    tile = ceramic_glaze(size - 4, size - 4, rng, rim_v=rim_v, centre_v=centre_v)
    return assemble([(part, tile, True)], LABELS, Atlas(size), category, seed, generator, VERSION, {"rim_v": rim_v})


def plate(seed: int = 0) -> TexturedShape:
    """A dinner plate: flat well, foot ring, sloped flange (radius 1, height ~0.13)."""
    rng = np.random.default_rng([seed, 101])
    h = rng.uniform(0.10, 0.16)
    well = rng.uniform(0.55, 0.65)
    t = 0.025  # wall thickness
    control = np.array(
        [
            [0.0, 0.012],
            [well - 0.08, 0.012],
            [well - 0.06, 0.0],
            [well - 0.02, 0.0],
            [well, 0.018],
            [0.97, h - 0.01],
            [1.0, h],
            [0.985, h + t * 0.6],
            [0.95, h - 0.005 + t * 0.2],
            [well + 0.02, 0.012 + t * 1.2],
            [well - 0.04, 0.012 + t],
            [0.0, 0.012 + t],
        ]
    )
    return _vessel(control, rng, "plate", seed, "texmorph_datasets.shapes:plate", base_r=well, rim_r=0.9)


def bowl(seed: int = 0) -> TexturedShape:
    """A bowl: foot ring, rounded wall, rolled lip (radius 1, height ~0.6)."""
    rng = np.random.default_rng([seed, 102])
    h = rng.uniform(0.55, 0.7)
    foot = rng.uniform(0.36, 0.44)
    t = 0.035
    control = np.array(
        [
            [0.0, 0.02],
            [foot - 0.04, 0.02],
            [foot - 0.02, 0.0],
            [foot + 0.02, 0.0],
            [foot + 0.05, 0.05],
            [0.8, 0.18],
            [0.97, h * 0.65],
            [1.0, h],
            [0.985, h + t * 0.7],
            [0.96, h - 0.01],
            [0.93, h * 0.65],
            [0.76, 0.2],
            [foot, 0.02 + t * 1.4],
            [0.0, 0.02 + t * 1.3],
        ]
    )
    return _vessel(control, rng, "bowl", seed, "texmorph_datasets.shapes:bowl", base_r=foot + 0.05, rim_r=0.93)


def _photo_band(
    tile: np.ndarray, s: np.ndarray, prof: np.ndarray, v_lo: float, v_hi: float, photo: str, u0: float, u1: float
) -> np.ndarray:
    """Paste a bundled photograph into ``tile`` over the chart rectangle ``u0..u1 x v_lo..v_hi``
    (a printed decal on the outer wall), with a thin dark frame."""
    from ..solid import photo_tile

    h, w = tile.shape[:2]
    r0, r1 = int(round((1 - v_hi) * h)), int(round((1 - v_lo) * h))
    c0, c1 = int(round(u0 * w)), int(round(u1 * w))
    out = tile.copy()
    out[r0 - 2 : r1 + 2, c0 - 2 : c1 + 2] = 0.15
    out[r0:r1, c0:c1] = photo_tile(photo, r1 - r0, c1 - c0)
    return out


def cup(seed: int = 0) -> TexturedShape:
    """A cup or mug with a handle: revolved wall (straight, tapered or tulip), rolled lip and a
    C-shaped handle; glazed, and on some seeds a photograph printed on the side."""
    from ..solid import PHOTOS
    from .geometry import tube

    rng = np.random.default_rng([seed, 103])
    h = rng.uniform(0.9, 1.3)
    foot = rng.uniform(0.62, 0.85)
    belly = rng.uniform(0.9, 1.05)
    t = 0.05
    control = np.array(
        [
            [0.0, 0.02],
            [foot - 0.06, 0.02],
            [foot - 0.03, 0.0],
            [foot, 0.0],
            [foot + 0.03, 0.04],
            [belly, 0.35 * h],
            [1.0, 0.85 * h],
            [1.0, h],
            [1.0 - t * 0.5, h + t * 0.5],
            [1.0 - t, h - 0.02],
            [1.0 - t, 0.85 * h],
            [belly - t, 0.35 * h],
            [foot - 0.02, 0.06 + t],
            [0.0, 0.06 + t],
        ]
    )
    prof, s = resample(chaikin(control, 4), 120)
    prof[0, 0] = prof[-1, 0] = 0.0
    v, f, uv, ring = revolve(prof, 96, s)
    mid_r = 0.5 * (prof[:-1, 0] + prof[1:, 0])
    mid_z = 0.5 * (prof[:-1, 1] + prof[1:, 1])
    seg_label = np.where(mid_z > h - 0.06, 2, np.where((mid_r < foot) & (mid_z < 0.1 + t), 0, 1))
    body = Part(v, f, uv, "wall", seg_label[ring], ("base", "wall", "rim"))
    rim_v = float(s[int(np.argmax(prof[:, 1]))])
    tile = ceramic_glaze(508, 508, rng, rim_v=rim_v, centre_v=0.95)
    photo = PHOTOS[int(rng.integers(4))] if rng.random() < 0.6 else None
    if photo is not None:
        z_lo, z_hi = 0.25 * h, 0.8 * h
        outer = np.nonzero((prof[:, 1] > z_lo) & (prof[:, 1] < z_hi) & (s < rim_v))[0]
        tile = _photo_band(tile, s, prof, float(s[outer[0]]), float(s[outer[-1]]), photo, 0.08, 0.42)
    # handle: a C through the y = 0 half-plane at +X... placed at -X so the decal (u ~ 0.25) faces +Y
    hz0, hz1 = 0.25 * h, 0.8 * h
    reach = rng.uniform(0.35, 0.5)
    a = np.linspace(-np.pi / 2, np.pi / 2, 15)
    zc, rz = 0.5 * (hz0 + hz1), 0.5 * (hz1 - hz0)
    path = np.stack([-(0.97 + reach * np.cos(a)), np.zeros_like(a), zc + rz * np.sin(a)], -1)
    path[0, 0] = path[-1, 0] = -0.9
    handle = tube(path, rng.uniform(0.055, 0.075), "handle", 16, 40, squash=0.7)
    glaze = tile[10:60, 10:60].mean(axis=(0, 1))
    htile = np.clip(glaze * (0.95 + 0.05 * np.random.default_rng([seed, 1103]).random((48, 160, 1))), 0, 1)
    return assemble(
        [(body, tile, True), (handle, htile, True)],
        ("base", "wall", "rim", "handle"),
        Atlas(1024),
        "cup",
        seed,
        "texmorph_datasets.shapes:cup",
        VERSION_NEW,
        {"rim_v": rim_v, "photo": photo},
    )


def vase(seed: int = 0) -> TexturedShape:
    """A vase: foot, seeded belly, narrow neck and flared lip (a thin-walled revolved profile);
    glazed bands, or a photograph wrapped around the belly on some seeds."""
    from ..solid import PHOTOS

    rng = np.random.default_rng([seed, 104])
    H = rng.uniform(1.8, 2.4)
    foot, belly, neck, lip = (
        rng.uniform(0.3, 0.4),
        rng.uniform(0.55, 0.75),
        rng.uniform(0.16, 0.25),
        rng.uniform(0.25, 0.38),
    )
    bz = rng.uniform(0.3, 0.5) * H
    nz = rng.uniform(0.72, 0.82) * H
    t = 0.03
    control = np.array(
        [
            [0.0, 0.02],
            [foot - 0.03, 0.02],
            [foot, 0.0],
            [foot + 0.02, 0.04],
            [belly, bz],
            [neck, nz],
            [lip, H],
            [lip - 0.5 * t, H + 0.5 * t],
            [lip - t, H - 0.01],
            [neck - t, nz],
            [belly - t, bz],
            [foot - 0.03, 0.06],
            [0.0, 0.06],
        ]
    )
    prof, s = resample(chaikin(control, 4), 140)
    prof[0, 0] = prof[-1, 0] = 0.0
    v, f, uv, ring = revolve(prof, 96, s)
    mid_r = 0.5 * (prof[:-1, 0] + prof[1:, 0])
    mid_z = 0.5 * (prof[:-1, 1] + prof[1:, 1])
    labels = ("base", "body", "neck", "rim")
    seg_label = np.where(
        mid_z > H - 0.06,
        3,
        np.where(mid_z > 0.5 * (bz + nz), 2, np.where((mid_z < 0.07) & (mid_r < foot + 0.02), 0, 1)),
    )
    part = Part(v, f, uv, "body", seg_label[ring], labels)
    rim_v = float(s[int(np.argmax(prof[:, 1]))])
    tile = ceramic_glaze(1020, 508, rng, rim_v=rim_v, centre_v=0.99)
    photo = PHOTOS[int(rng.integers(len(PHOTOS)))] if rng.random() < 0.5 else None
    if photo is not None:
        outer = np.nonzero((prof[:, 1] > 0.15 * H) & (prof[:, 1] < 0.5 * (bz + nz)) & (s < rim_v))[0]
        tile = _photo_band(tile, s, prof, float(s[outer[0]]), float(s[outer[-1]]), photo, 0.05, 0.45)
    return assemble(
        [(part, tile, True)],
        labels,
        Atlas(1024),
        "vase",
        seed,
        "texmorph_datasets.shapes:vase",
        VERSION_NEW,
        {"rim_v": rim_v, "photo": photo},
    )
