"""Shared helpers of the Gaussian-splatting tests: random scenes, tiny captures."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from texmorph.types import Camera


def fresh_seed() -> int:
    """A new seed every run (printed by the tests on failure so a case can be replayed);
    GAUSSIANS_TEST_SEED pins it."""
    env = os.environ.get("GAUSSIANS_TEST_SEED")
    return int(env) if env else int.from_bytes(os.urandom(4), "little")


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.detach().double(), b.detach().double()
    den = float(b.norm())
    return float((a - b).norm()) / den if den > 0 else float(a.norm())


def ring_cameras(n: int, size: int, radius: float = 2.7, fov: float = 45.0, elevation: float = 25.0,
                 offset_deg: float = 0.0) -> list[Camera]:
    cams = []
    for k in range(n):
        az = np.radians(offset_deg + 360.0 * k / n)
        el = np.radians(elevation * (1 if k % 2 else -0.6))
        eye = radius * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        cams.append(Camera.look_at(eye, width=size, height=size, fov_x_deg=fov))
    return cams


def render_rgba(g, cam: Camera) -> np.ndarray:
    """Straight-alpha RGBA ``[H, W, 4]`` of Gaussians ``g`` seen by ``cam`` (CPU rasterizer)."""
    from texmorph_methods.gaussians import render

    with torch.no_grad():
        out = render(g, cam, background=(0.0, 0.0, 0.0), backend="cpu")
    a = out.alpha.numpy()
    rgb = np.where(a[..., None] > 1e-6, out.rgb.numpy() / np.maximum(a[..., None], 1e-6), 0.0)
    return np.concatenate([np.clip(rgb, 0, 1), a[..., None]], -1)


def write_tiny_capture(root: Path, n_views: int = 8, size: int = 32, seed: int = 0) -> Path:
    """A capture of an 'object' made of 300 opaque-ish random Gaussians, rendered with our
    rasterizer (straight-alpha RGBA PNG + transforms_train.json)."""
    from texmorph.imageio import write_rgba
    from texmorph_methods.gaussians import Gaussians

    g = Gaussians.random(300, seed=seed, radius=0.55, scale_range=(0.04, 0.12))
    g.logit_opacities += 2.0
    frames = []
    for k, cam in enumerate(ring_cameras(n_views, size)):
        write_rgba(root / "images" / f"{k:03d}.png", render_rgba(g, cam))
        frames.append({"file_path": f"images/{k:03d}.png", **cam.to_json()})
    (root / "transforms_train.json").write_text(json.dumps({"frames": frames}))
    return root
