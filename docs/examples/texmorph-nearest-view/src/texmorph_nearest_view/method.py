"""The implementation: imported only when the method runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from texmorph import Camera, MethodInputs


class NearestView:
    def __init__(self, spec, config):
        self.spec, self.config = spec, config

    def prepare(self, inputs: MethodInputs, workdir: Path, progress) -> None:
        """Load the input views of both objects (the expensive part, once per pair)."""
        self.views = {}
        for side, capture in (("a", inputs.source), ("b", inputs.target)):
            progress(0, 2, f"loading {side}")
            dirs = np.stack([c.position / np.linalg.norm(c.position) for c in capture.cameras])
            self.views[side] = (dirs, capture.load_images())

    def _nearest(self, side: str, camera: Camera) -> np.ndarray:
        dirs, images = self.views[side]
        d = camera.position / np.linalg.norm(camera.position)
        img = images[int(np.argmax(dirs @ d))]
        if img.shape[:2] != (camera.height, camera.width):
            img = (
                np.asarray(
                    Image.fromarray((img * 255).round().astype(np.uint8)).resize(
                        (camera.width, camera.height), Image.BILINEAR
                    ),
                    dtype=np.float32,
                )
                / 255
            )
        return img

    def render(self, camera: Camera, t: float) -> np.ndarray:
        """[H, W, 4] straight-alpha sRGB in [0, 1] at any camera and any t in [0, 1]."""
        a, b = self._nearest("a", camera), self._nearest("b", camera)
        if not self.config.blend:
            return a if t < 0.5 else b
        alpha = (1 - t) * a[..., 3:] + t * b[..., 3:]
        prem = (1 - t) * a[..., 3:] * a[..., :3] + t * b[..., 3:] * b[..., :3]
        rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
        return np.concatenate([rgb, alpha], axis=-1)
