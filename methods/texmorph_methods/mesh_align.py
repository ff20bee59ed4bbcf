"""A mesh put where a capture's silhouettes say it is: a similarity (scale, rotation,
translation) from a mesh's own frame (e.g. a generative model's canonical frame) to the
normalised object frame of the capture, found from the capture's input views only.

The target is the visual hull of the views' alpha masks (its surface voxels). The mesh's
surface samples are centred and scaled to the hull's, turned by each of the 24 rotations
that map axes to axes (a generated object's up and front are an axis of its frame, which
one is unknown), refined by ICP with scale (trimesh), and the candidate whose projected
samples best explain the silhouettes (the F-score of mask precision and coverage over the
views) wins; its scale is then refined on the same score (the hull is larger than the
object where the views leave it concave, so ICP onto it errs large).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from texmorph import Camera, TexmorphError

__all__ = ["Alignment", "align_to_views", "axis_rotations", "silhouette_fscore", "interpolate"]


@dataclass(frozen=True)
class Alignment:
    matrix: np.ndarray  # [4, 4] mesh frame -> object frame: x' = s R x + t
    fscore: float  # silhouette F-score of the winner over the views, in [0, 1]
    candidates: tuple[float, ...] = field(default=())  # F-score of each of the 24 starts (after ICP)

    @property
    def scale(self) -> float:
        return float(np.cbrt(abs(np.linalg.det(self.matrix[:3, :3]))))


def axis_rotations() -> list[np.ndarray]:
    """The 24 proper rotations ``[3, 3]`` that map coordinate axes to coordinate axes."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            R = np.zeros((3, 3))
            R[np.arange(3), perm] = signs
            if np.linalg.det(R) > 0:
                out.append(R)
    return out


def _hull_surface(cameras: Sequence[Camera], images: np.ndarray, grid: int) -> np.ndarray:
    from texmorph_gaussians.fitting.init import surface_voxels, visual_hull

    P, occ = visual_hull(cameras, images, grid)
    surf = surface_voxels(occ.reshape(grid, grid, grid)).reshape(-1)
    if surf.sum() < 20:
        raise TexmorphError(
            f"align_to_views: the views' visual hull has {int(surf.sum())} surface voxels; "
            "are the views' alpha masks empty?"
        )
    return P[surf]


def silhouette_fscore(points: np.ndarray, cameras: Sequence[Camera], images: np.ndarray) -> float:
    """How well ``points`` ``[P, 3]`` (object frame) explain the alpha masks of ``images``
    ``[N, H, W, 4]``: the F-score of precision (points that project inside a mask) and coverage
    (mask pixels that a projected point lands on, in cells of ``cell`` pixels, chosen so that
    the sparse samples can fill them: 1 px at 64 px, 4 px at 256 px), over the views."""
    prec, rec = [], []
    for cam, img in zip(cameras, images):
        mask = img[..., 3] >= 0.5
        x, y, z = cam.project_points(points)
        j, i = np.floor(x).astype(int), np.floor(y).astype(int)
        ok = (z > 0) & (j >= 0) & (j < cam.width) & (i >= 0) & (i < cam.height)
        prec.append(float(mask[i[ok], j[ok]].sum()) / max(len(points), 1))
        c = max(1, min(cam.width, cam.height) // 64)
        Hc, Wc = (cam.height + c - 1) // c, (cam.width + c - 1) // c
        hit = np.zeros((Hc, Wc), bool)
        hit[i[ok] // c, j[ok] // c] = True
        mc = np.zeros((Hc, Wc), bool)
        ii, jj = np.nonzero(mask)
        mc[ii // c, jj // c] = True
        rec.append(float((hit & mc).sum()) / max(int(mc.sum()), 1))
    p, r = float(np.mean(prec)), float(np.mean(rec))
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def align_to_views(
    mesh: Any,
    cameras: Sequence[Camera],
    images: np.ndarray,
    *,
    grid: int = 48,
    samples: int = 3000,
    views: int = 12,
    seed: int = 0,
) -> Alignment:
    """The similarity that puts ``mesh`` (a trimesh mesh) on the silhouettes of ``images``
    ``[N, H, W, 4]`` (straight-alpha RGBA) seen by ``cameras`` (module docstring); at most
    ``views`` of the views, evenly spread, score the candidates."""
    import trimesh

    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 4 or len(images) != len(cameras):
        raise TexmorphError(
            f"align_to_views: expected images [N, H, W, 4] for {len(cameras)} cameras, got {list(images.shape)}"
        )
    target = _hull_surface(cameras, images, grid)
    src = np.asarray(trimesh.sample.sample_surface(mesh, samples, seed=seed)[0], dtype=np.float64)
    c_s, c_t = src.mean(0), target.mean(0)
    r_s = np.sqrt(((src - c_s) ** 2).sum(1).mean())
    r_t = np.sqrt(((target - c_t) ** 2).sum(1).mean())
    if r_s <= 0:
        raise TexmorphError("align_to_views: the mesh has no extent (all its samples coincide)")
    pick = np.unique(np.linspace(0, len(cameras) - 1, min(views, len(cameras))).round().astype(int))
    cams, imgs = [cameras[k] for k in pick], images[pick]
    best, scores = None, []
    for R in axis_rotations():
        init = np.eye(4)
        init[:3, :3] = (r_t / r_s) * R
        init[:3, 3] = c_t - init[:3, :3] @ c_s
        M, _, _ = trimesh.registration.icp(
            src, target, initial=init, threshold=1e-6, max_iterations=30, reflection=False, translation=True, scale=True
        )
        moved = src @ M[:3, :3].T + M[:3, 3]
        f = silhouette_fscore(moved, cams, imgs)
        scores.append(round(f, 4))
        if best is None or f > best[0]:
            best = (f, M)
    # the hull is larger than the object wherever the views leave it concave or unseen, so ICP
    # onto it errs large: the winner's scale about its centre is refined on the silhouettes
    f_best, M = best
    centre = (src @ M[:3, :3].T + M[:3, 3]).mean(0)
    for k in np.linspace(0.80, 1.10, 16):
        S = np.eye(4)
        S[:3, :3] *= k
        S[:3, 3] = centre * (1 - k)
        Mk = S @ M
        f = silhouette_fscore(src @ Mk[:3, :3].T + Mk[:3, 3], cams, imgs)
        if f > f_best:
            f_best, best = f, (f, Mk)
    return Alignment(np.asarray(best[1]), float(best[0]), tuple(scores))


def interpolate(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """The similarity between ``a`` and ``b`` (``[4, 4]``) at weight ``w`` in [0, 1]: scale and
    translation linear, rotation along the shortest arc (slerp)."""
    from scipy.spatial.transform import Rotation, Slerp

    def parts(m: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        s = float(np.cbrt(np.linalg.det(m[:3, :3])))
        return s, m[:3, :3] / s, m[:3, 3]

    sa, Ra, ta = parts(a)
    sb, Rb, tb = parts(b)
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Ra, Rb])))([float(w)]).as_matrix()[0]
    out = np.eye(4)
    out[:3, :3] = ((1 - w) * sa + w * sb) * rot
    out[:3, 3] = (1 - w) * ta + w * tb
    return out
