"""A small multiview method for the tests of the 3D viewer and the site: a ball of Gaussians in the
mean colour of A's input views that flattens into a disc in B's mean colour over t, rendered by
the Gaussian engine, with the optional outputs "gaussians" (``export_gaussians``) and "geometry"
(``export_geometry``: the same shape as a coloured mesh)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from texmorph import MethodSpec
from texmorph.imageio import read_rgba

SPEC = MethodSpec(
    id="splat-ball",
    name="Splat ball",
    version="1",
    description="A ball of Gaussians in A's colour that flattens into a disc in B's colour",
    track="multiview",
    implementation=f"{__name__}:SplatBall",
    outputs=("rgba", "gaussians", "geometry"),
)


def _mean_colour(capture) -> np.ndarray:
    """The mean colour of the covered pixels of a capture's input views."""
    acc, w = np.zeros(3), 0.0
    for p in capture.image_paths:
        img = read_rgba(p)
        acc += (img[..., :3] * img[..., 3:]).reshape(-1, 3).sum(0)
        w += float(img[..., 3].sum())
    return acc / max(w, 1e-9)


def _sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


class SplatBall:
    def __init__(self, spec, config):
        self.spec = spec

    def prepare(self, inputs, workdir: Path, progress) -> None:
        s = _sphere(300)
        self.a, self.b = 0.45 * s, s * np.array([0.6, 0.6, 0.12])
        self.ca, self.cb = _mean_colour(inputs.source), _mean_colour(inputs.target)

    def gaussians_at(self, t: float):
        from texmorph_gaussians.model import Gaussians

        means = torch.as_tensor((1 - t) * self.a + t * self.b, dtype=torch.float32)
        cols = torch.as_tensor(np.tile((1 - t) * self.ca + t * self.cb, (len(self.a), 1)), dtype=torch.float32)
        return Gaussians.from_points(means, cols.clamp(0, 1), scale=0.07, opacity=0.8)

    def render(self, camera, t: float) -> np.ndarray:
        from texmorph_gaussians.rendering import render_rgba

        return render_rgba(self.gaussians_at(float(t)), camera)

    def export_gaussians(self, t: float, path: Path) -> None:
        from texmorph_gaussians.ply import write_ply

        write_ply(Path(path), self.gaussians_at(float(t)), comments=[f"splat-ball t={float(t):g}"])

    def export_geometry(self, t: float, path: Path) -> None:
        import trimesh

        t = float(t)
        m = trimesh.creation.icosphere(subdivisions=2)
        v = (1 - t) * 0.45 * m.vertices + t * m.vertices * np.array([0.6, 0.6, 0.12])
        c = np.clip((1 - t) * self.ca + t * self.cb, 0, 1)
        out = trimesh.Trimesh(
            v, m.faces, vertex_colors=np.tile(np.r_[np.round(c * 255), 255], (len(v), 1)), process=False
        )
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        out.export(path)
