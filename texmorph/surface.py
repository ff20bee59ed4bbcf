"""Points on a triangle mesh and the chamfer distance of point sets: the one definition that the
3D metrics (``chamfer_endpoints``, ``part_transfer``) and the methods' own checks share, so a
benchmark figure and a method's bench measure the same thing (docs/metrics.md, "3D metrics").

>>> import numpy as np
>>> v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]); f = np.array([[0, 1, 2]])
>>> pts, faces = sample_surface(v, f, 1000, seed=0)
>>> pts.shape, bool((pts[:, 0] + pts[:, 1] <= 1 + 1e-12).all()), chamfer(pts, pts)
((1000, 3), True, 0.0)
"""

from __future__ import annotations

import numpy as np

from .errors import TexmorphError

__all__ = ["sample_surface", "chamfer"]


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniformly by area ``[n, 3]`` on the mesh ``vertices [V, 3]``, ``faces [F, 3]``, and
    the face of each ``[n]`` (seeded: the same points for the same mesh, ``n`` and ``seed``)."""
    v, f = vertices, faces
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    if not area.sum() > 0:
        raise TexmorphError("cannot sample a mesh with zero area")
    rng = np.random.default_rng(seed)
    fi = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)
    return np.einsum("nk,nkd->nd", w, v[f[fi]]), fi


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric chamfer distance of point sets ``a [N, 3]`` and ``b [M, 3]``: the mean of the two mean
    nearest-neighbour Euclidean (not squared) distances, ``(mean_a min_b |a-b| + mean_b min_a |a-b|) / 2``."""
    from scipy.spatial import cKDTree

    da, _ = cKDTree(b).query(a, k=1)
    db, _ = cKDTree(a).query(b, k=1)
    return float(0.5 * (da.mean() + db.mean()))
