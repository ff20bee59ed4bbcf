"""Tableware: plates and bowls as revolved profiles with a glazed ceramic texture.

The profile runs from the outer bottom centre, out along the underside and foot ring,
up the outer wall, over the lip and back down the inside to the inner centre, so the
vessel has real thickness. Texture ``v`` follows that arclength: the underside is near
``v = 0``, the lip in the middle, the inner centre at ``v = 1``.
"""

from __future__ import annotations

import numpy as np

from ..textures import Atlas, ceramic_glaze
from .geometry import Part, TexturedShape, assemble, chaikin, resample, revolve

__all__ = ["plate", "bowl", "VERSION"]

VERSION = "1"
LABELS = ("base", "wall", "rim")


def _vessel(control: np.ndarray, rng: np.random.Generator, category: str, seed: int, generator: str,
            base_r: float, rim_r: float, segments: int = 96, rings: int = 120) -> TexturedShape:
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
    return assemble([(part, tile, True)], LABELS, Atlas(size), category, seed, generator, VERSION,
                     {"rim_v": rim_v})


def plate(seed: int = 0) -> TexturedShape:
    """A dinner plate: flat well, foot ring, sloped flange (radius 1, height ~0.13)."""
    rng = np.random.default_rng([seed, 101])
    h = rng.uniform(0.10, 0.16)
    well = rng.uniform(0.55, 0.65)
    t = 0.025  # wall thickness
    control = np.array([
        [0.0, 0.012], [well - 0.08, 0.012], [well - 0.06, 0.0], [well - 0.02, 0.0], [well, 0.018],
        [0.97, h - 0.01], [1.0, h], [0.985, h + t * 0.6],
        [0.95, h - 0.005 + t * 0.2], [well + 0.02, 0.012 + t * 1.2], [well - 0.04, 0.012 + t], [0.0, 0.012 + t],
    ])
    return _vessel(control, rng, "plate", seed, "texmorph_datasets.shapes:plate", base_r=well, rim_r=0.9)


def bowl(seed: int = 0) -> TexturedShape:
    """A bowl: foot ring, rounded wall, rolled lip (radius 1, height ~0.6)."""
    rng = np.random.default_rng([seed, 102])
    h = rng.uniform(0.55, 0.7)
    foot = rng.uniform(0.36, 0.44)
    t = 0.035
    control = np.array([
        [0.0, 0.02], [foot - 0.04, 0.02], [foot - 0.02, 0.0], [foot + 0.02, 0.0], [foot + 0.05, 0.05],
        [0.8, 0.18], [0.97, h * 0.65], [1.0, h], [0.985, h + t * 0.7],
        [0.96, h - 0.01], [0.93, h * 0.65], [0.76, 0.2], [foot, 0.02 + t * 1.4], [0.0, 0.02 + t * 1.3],
    ])
    return _vessel(control, rng, "bowl", seed, "texmorph_datasets.shapes:bowl", base_r=foot + 0.05,
                   rim_r=0.93)
