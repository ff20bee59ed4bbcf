"""Shared fixtures for the dataset tests: tiny real renders, no mocks."""

from __future__ import annotations

import numpy as np
import pytest


def _quad_mesh(texture: np.ndarray, size: float = 1.0):
    """A square in z = 0 facing +Z, uv (0, 0) at (-size, -size), (1, 1) at (size, size)."""
    import trimesh
    from PIL import Image

    v = np.array([[-size, -size, 0], [size, -size, 0], [size, size, 0], [-size, size, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    vis = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(texture.astype(np.uint8)))
    return trimesh.Trimesh(v, f, visual=vis, process=False)


@pytest.fixture(scope="session")
def quadrant_texture() -> np.ndarray:
    """64x64 sRGB texture with four distinct quadrant colours (row 0 = top of the image)."""
    t = np.zeros((64, 64, 3), np.uint8)
    t[:32, :32] = (200, 40, 40)  # top-left: red
    t[:32, 32:] = (40, 200, 40)  # top-right: green
    t[32:, :32] = (40, 40, 200)  # bottom-left: blue
    t[32:, 32:] = (128, 128, 128)  # bottom-right: grey
    return t


@pytest.fixture(scope="session")
def quad_mesh():
    """Factory: ``quad_mesh(texture, size)`` -> textured trimesh square facing +Z."""
    return _quad_mesh
