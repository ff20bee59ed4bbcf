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


def ring_cameras(
    n: int, size: int, radius: float = 2.7, fov: float = 45.0, elevation: float = 25.0, offset_deg: float = 0.0
) -> list[Camera]:
    cams = []
    for k in range(n):
        az = np.radians(offset_deg + 360.0 * k / n)
        el = np.radians(elevation * (1 if k % 2 else -0.6))
        eye = radius * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        cams.append(Camera.look_at(eye, width=size, height=size, fov_x_deg=fov))
    return cams


def render_rgba(g, cam: Camera) -> np.ndarray:
    """Straight-alpha RGBA ``[H, W, 4]`` of Gaussians ``g`` seen by ``cam`` (CPU rasterizer)."""
    from texmorph_gaussians import render

    with torch.no_grad():
        out = render(g, cam, background=(0.0, 0.0, 0.0), backend="cpu")
    a = out.alpha.numpy()
    rgb = np.where(a[..., None] > 1e-6, out.rgb.numpy() / np.maximum(a[..., None], 1e-6), 0.0)
    return np.concatenate([np.clip(rgb, 0, 1), a[..., None]], -1)


def write_tiny_capture(root: Path, n_views: int = 8, size: int = 32, seed: int = 0) -> Path:
    """A capture of an 'object' made of 300 opaque-ish random Gaussians, rendered with our
    rasterizer (straight-alpha RGBA PNG + transforms_train.json)."""
    from texmorph.imageio import write_rgba
    from texmorph_gaussians import Gaussians

    g = Gaussians.random(300, seed=seed, radius=0.55, scale_range=(0.04, 0.12))
    g.logit_opacities += 2.0
    frames = []
    for k, cam in enumerate(ring_cameras(n_views, size)):
        write_rgba(root / "images" / f"{k:03d}.png", render_rgba(g, cam))
        frames.append({"file_path": f"images/{k:03d}.png", **cam.to_json()})
    (root / "transforms_train.json").write_text(json.dumps({"frames": frames}))
    return root


def tray_views(size: int = 64):
    """A concave 'tray' of small opaque Gaussians: a checkered floor at z = -0.3 (radius
    0.6) and a plain wall up to z = 0.25, seen from 16 cameras above and below. Returns the
    cameras, the straight-alpha images and the Gaussians."""
    from texmorph_gaussians import Gaussians

    rng = np.random.default_rng(0)
    r = 0.6 * np.sqrt(rng.random(6000))
    th = rng.random(6000) * 2 * np.pi
    floor = np.stack([r * np.cos(th), r * np.sin(th), np.full(6000, -0.3)], 1)
    check = ((np.floor(floor[:, 0] / 0.15) + np.floor(floor[:, 1] / 0.15)) % 2)[:, None]
    fcol = check * [0.9, 0.2, 0.1] + (1 - check) * [0.1, 0.3, 0.9]
    th = rng.random(4000) * 2 * np.pi
    wall = np.stack([0.6 * np.cos(th), 0.6 * np.sin(th), rng.uniform(-0.3, 0.25, 4000)], 1)
    pts = np.concatenate([floor, wall])
    cols = np.concatenate([fcol, np.tile([0.8, 0.8, 0.7], (4000, 1))])
    g = Gaussians.from_points(
        torch.as_tensor(pts, dtype=torch.float32),
        torch.as_tensor(cols, dtype=torch.float32),
        torch.full((pts.shape[0],), 0.02),
        opacity=0.95,
        sh_degree=0,
    )
    cams, imgs = [], []
    for k in range(16):
        az, el = 2 * np.pi * k / 16, np.radians([75, 55, 35, -40][k % 4])
        eye = 2.7 * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        cams.append(Camera.look_at(eye, width=size, height=size, fov_x_deg=45))
        imgs.append(render_rgba(g, cams[-1]))
    return cams, np.stack(imgs).astype(np.float32), g


def mitsuba_tray(size: int = 64, n_views: int = 16, spp: int = 16):
    """A textured tray (floor disk of radius 0.6 at z = -0.3 with random colour cells, a
    plain cream wall up to z = 0.25) rendered by Mitsuba (the dataset renderer, ambient
    light) from ``n_views`` cameras above and below, no two at one elevation. Returns the
    cameras, the straight-alpha images ``[V, H, W, 4]`` and Mitsuba's z-depths ``[V, H, W]``."""
    import trimesh
    from PIL import Image

    from texmorph_datasets.render import AMBIENT, ObjectRenderer, RenderSettings

    rng = np.random.default_rng(0)
    # texture: random cells on the left half (the floor's uv), cream on the right (the wall)
    tex = np.empty((128, 128, 3), np.uint8)
    cells = rng.integers(20, 236, (8, 4, 3))
    tex[:, :64] = np.kron(cells, np.ones((16, 16, 1), np.int64)).astype(np.uint8)
    tex[:, 64:] = (215, 205, 180)
    n_seg, n_ring = 48, 8
    th = np.linspace(0, 2 * np.pi, n_seg, endpoint=False)
    verts, uvs, faces = [[0.0, 0.0, -0.3]], [[0.25, 0.5]], []
    for r in range(1, n_ring + 1):
        rad = 0.6 * r / n_ring
        for t in th:
            x, y = rad * np.cos(t), rad * np.sin(t)
            verts.append([x, y, -0.3])
            uvs.append([0.25 + x / 0.6 * 0.24, 0.5 + y / 0.6 * 0.49])
    ring = lambda r, k: 1 + (r - 1) * n_seg + k % n_seg  # noqa: E731
    for k in range(n_seg):
        faces.append([0, ring(1, k), ring(1, k + 1)])
    for r in range(1, n_ring):
        for k in range(n_seg):
            a, b, c, d = ring(r, k), ring(r, k + 1), ring(r + 1, k + 1), ring(r + 1, k)
            faces += [[a, d, c], [a, c, b]]
    base = len(verts)
    for z in (-0.3, 0.25):  # the wall: a cylinder of the outer ring's radius
        for t in th:
            verts.append([0.6 * np.cos(t), 0.6 * np.sin(t), z])
            uvs.append([0.75, 0.5])
    for k in range(n_seg):
        a, b = base + k, base + (k + 1) % n_seg
        c, d = b + n_seg, a + n_seg
        faces += [[a, b, c], [a, c, d]]
    vis = trimesh.visual.TextureVisuals(uv=np.array(uvs), image=Image.fromarray(tex))
    mesh = trimesh.Trimesh(np.array(verts), np.array(faces), visual=vis, process=False)
    r = ObjectRenderer(mesh, RenderSettings(spp=spp, seed=1, max_depth=2, lighting=AMBIENT))
    cams, imgs, depths = [], [], []
    for k in range(n_views):
        az = 2 * np.pi * k / n_views + rng.uniform(-0.15, 0.15)
        el = np.radians([75, 55, 35, -40][k % 4] + rng.uniform(-8, 8))
        eye = 2.7 * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        cams.append(Camera.look_at(eye, width=size, height=size, fov_x_deg=45))
        res = r.render(cams[-1], index=k)
        imgs.append(res.rgba)
        depths.append(res.depth)
    return cams, np.stack(imgs).astype(np.float32), np.stack(depths)


def top_centre(P: np.ndarray, occ: np.ndarray, grid: int) -> float:
    """Median, over the voxel columns within 0.3 of the tray's axis, of their highest
    occupied voxel's z (a lid near the rim, or the floor once carved)."""
    z = np.where(occ, P[:, 2], -np.inf).reshape(grid, grid, grid).max(2)
    c = np.hypot(P[:, 0], P[:, 1]).reshape(grid, grid, grid)[..., 0] < 0.3
    return float(np.median(z[c]))


def mask_coverage(P: np.ndarray, occ: np.ndarray, grid: int, cam: Camera, img: np.ndarray) -> float:
    """Fraction of the mask pixels of ``img`` whose 2x2 cell (as the carvers count) holds the
    projection of a surface voxel of ``occ``."""
    from texmorph_gaussians.fitting.init import surface_voxels

    s = P[surface_voxels(occ.reshape(grid, grid, grid)).reshape(-1)]
    uv = cam.project(s)
    cov = np.zeros((cam.height // 2 + 1, cam.width // 2 + 1), bool)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    cov[(uv[ok, 1] // 2).astype(int), (uv[ok, 0] // 2).astype(int)] = True
    i, j = np.nonzero(img[..., 3] > 0.5)
    return float(cov[i // 2, j // 2].mean())
