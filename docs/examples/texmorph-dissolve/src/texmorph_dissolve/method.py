"""The implementation: imported only when the method runs."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from texmorph import Camera, MethodInputs, TexmorphError
from texmorph.imageio import read_rgba


class Dissolve:
    """Pixel p shows B's endpoint with weight w_p(t) = smoothstep((t - u_p (1 - s)) / s), u_p a
    uniform random number per pixel and s the softness: w = 0 at t = 0 and 1 at t = 1 for every
    pixel, so the endpoints are A's and B's images exactly."""

    def __init__(self, spec, config):
        if not 0 < config.softness <= 1:
            raise TexmorphError(f"dissolve: softness must be in (0, 1], got {config.softness}")
        self.spec, self.config = spec, config

    def prepare(self, inputs: MethodInputs, workdir: Path, progress) -> None:
        """Read the two endpoint images of every evaluation camera (8-bit PNGs, straight alpha)."""
        self.inputs = inputs
        self.ends = {cid: (read_rgba(a), read_rgba(b)) for cid, (a, b) in inputs.endpoints.items()}
        progress(1, 1, f"{len(self.ends)} cameras")

    def _noise(self, cid: str, shape: tuple[int, int]) -> np.ndarray:
        """[H, W] uniform numbers, the same for one camera id and seed in every process."""
        rng = np.random.default_rng([self.config.seed, zlib.crc32(cid.encode())])
        return rng.random(shape)

    def render(self, camera: Camera, t: float) -> np.ndarray:
        """[H, W, 4] straight-alpha sRGB in [0, 1] at an evaluation camera, any t in [0, 1]."""
        cid = self.inputs.camera_id(camera)  # camera.id, or the evaluation camera equal to this one
        if cid not in self.ends:
            raise TexmorphError(
                f"dissolve: no endpoint images at camera {camera.id or '(no id)'!r}; "
                f"an image-pair method renders at the evaluation cameras {sorted(self.ends)}"
            )
        a, b = self.ends[cid]
        s = self.config.softness
        x = np.clip((t - self._noise(cid, a.shape[:2]) * (1 - s)) / s, 0.0, 1.0)
        w = (x * x * (3 - 2 * x))[..., None]
        alpha = (1 - w) * a[..., 3:] + w * b[..., 3:]
        prem = (1 - w) * a[..., 3:] * a[..., :3] + w * b[..., 3:] * b[..., :3]
        rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
        return np.concatenate([rgb, alpha], axis=-1)
