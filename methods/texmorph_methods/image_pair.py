"""Image-pair baselines: they see only the two ground-truth endpoint images of each view.

They are reference points for every table, not morphs: a cross-fade shows how far a
purely 2D blend gets on each metric (and why ghosting exists), a cut shows what no
transition at all scores.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from texmorph import Camera, MethodInputs, MethodSpec, TexmorphError
from texmorph.imageio import read_rgba
from texmorph.srgb import linear_to_srgb, srgb_to_linear


def premultiplied_blend(a: np.ndarray, b: np.ndarray, t: float, space: str = "srgb") -> np.ndarray:
    """``(1 - t) * A + t * B`` on premultiplied colour, then back to straight alpha.

    ``a``, ``b``: [H, W, 4] straight-alpha sRGB in [0, 1]. With ``space="linear"`` the
    colours are blended in linear light and re-encoded as sRGB.
    """
    ca, cb = a[..., :3].astype(np.float64), b[..., :3].astype(np.float64)
    if space == "linear":
        ca, cb = srgb_to_linear(ca), srgb_to_linear(cb)
    aa, ab = a[..., 3:4].astype(np.float64), b[..., 3:4].astype(np.float64)
    alpha = (1 - t) * aa + t * ab
    prem = (1 - t) * aa * ca + t * ab * cb
    rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
    if space == "linear":
        rgb = linear_to_srgb(rgb)
    return np.concatenate([np.clip(rgb, 0, 1), alpha], axis=-1)


class _EndpointMethod:
    """Loads the two endpoint images of each evaluation camera in ``prepare``."""

    def __init__(self, spec: MethodSpec, config: Any):
        self.spec, self.config = spec, config
        self._ends: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._cams: dict[str, Camera] = {}

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        if not inputs.endpoints:
            raise TexmorphError(f"method {self.spec.id!r} needs the endpoint images (image-pair track)")
        # float64, so that blending and the final rounding to 8 bits happen at full precision
        self._ends = {cid: (read_rgba(pa, dtype=np.float64), read_rgba(pb, dtype=np.float64))
                      for cid, (pa, pb) in inputs.endpoints.items()}
        self._cams = dict(inputs.cameras)

    def endpoints(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        cid = camera.id
        if cid not in self._ends:
            cid = next((c for c, cam in self._cams.items() if cam == camera.with_id(c)), "")
        if cid not in self._ends:
            raise TexmorphError(
                f"method {self.spec.id!r} is image-pair: it can only render at the evaluation cameras "
                f"{sorted(self._ends)}, got camera {camera.id or '(no id)'!r}")
        return self._ends[cid]


class CrossFade(_EndpointMethod):
    def __init__(self, spec: MethodSpec, config: Any):
        super().__init__(spec, config)
        if config.space not in ("srgb", "linear"):
            raise TexmorphError(f"crossfade: space must be 'srgb' or 'linear', got {config.space!r}")

    def render(self, camera: Camera, t: float) -> np.ndarray:
        a, b = self.endpoints(camera)
        return premultiplied_blend(a, b, t, self.config.space)


class Cut(_EndpointMethod):
    def render(self, camera: Camera, t: float) -> np.ndarray:
        a, b = self.endpoints(camera)
        return (a if t < self.config.switch else b).copy()
