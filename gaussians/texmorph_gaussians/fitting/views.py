"""The views a fit sees: cameras and images brought to the fit's resolution (used by the fit,
its initialisation and its evaluation alike)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from texmorph.imageops import resize_rgba
from texmorph.types import Camera

from ..errors import GaussianError

__all__ = ["prepare_views"]


def _scaled_camera(cam: Camera, w: int, h: int) -> Camera:
    """``cam`` for an image resized to ``w`` x ``h``: its intrinsics scaled, its pose unchanged."""
    sx, sy = w / cam.width, h / cam.height
    return Camera(w, h, cam.fx * sx, cam.fy * sy, cam.cx * sx, cam.cy * sy, cam.c2w, cam.id)


def prepare_views(cameras: Sequence[Camera], images: np.ndarray, resolution: int) -> tuple[list[Camera], np.ndarray]:
    """Cameras and straight-alpha images ``[N, H, W, 4]`` downscaled so that the longer side is
    at most ``resolution`` (0: as they are; images are never upscaled)."""
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 4 or len(cameras) != images.shape[0]:
        raise GaussianError(f"need images [N, H, W, 4] for N = {len(cameras)} cameras, got {list(images.shape)}")
    out_c, out_i = [], []
    for cam, img in zip(cameras, images):
        if resolution and max(cam.width, cam.height) > resolution:
            s = resolution / max(cam.width, cam.height)
            w, h = max(1, round(cam.width * s)), max(1, round(cam.height * s))
        else:
            w, h = cam.width, cam.height
        if img.shape[:2] != (cam.height, cam.width):
            raise GaussianError(
                f"image of shape {list(img.shape)} does not match its camera ({cam.width}x{cam.height})"
            )
        out_c.append(_scaled_camera(cam, w, h))
        out_i.append(resize_rgba(img, w, h))
    return out_c, np.stack(out_i)
