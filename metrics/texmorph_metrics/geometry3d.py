"""3D metrics of a method's own outputs: endpoint geometry and correspondence.

``chamfer_endpoints``: the geometry a method exports at t = 0 (``geometry/000.ply``) and
at t = 1 (``geometry/<K-1>.ply``) against the ground-truth meshes of A and B. A mesh is
sampled uniformly by area (20 000 points, seed 0); a point cloud is used as it is. The
chamfer distance of point sets P and Q is ``(mean_p min_q |p-q| + mean_q min_p |p-q|) / 2``
(Euclidean, not squared), divided by the ground-truth object's radius (its farthest vertex
from the origin, 0.95 for the procedural objects), so 0.01 is 1 % of the object's size.
``chamfer_endpoints`` is the mean of the t = 0 and t = 1 values. The sampling and the chamfer
distance are the core's (:mod:`texmorph.surface`), the ones the methods' benches use too.

``part_transfer``: each source point of ``correspondence.npz`` gets the part of the nearest
sample of A's ground-truth mesh, its ``target_points`` entry the part of the nearest
sample of B's (50 000 samples, seed 0, labels from ``parts.json``); the score is the
fraction of source points whose two part names agree, over the source points whose part
name B also has. ``part_transfer_floor`` is what the identity map scores (each source
point labelled by B's part nearest to the same position): the procedural objects share a
frame, so a correspondence must beat this floor to show that it learned something;
``part_transfer_margin`` is the difference.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.metric import PairData
from texmorph.surface import chamfer, sample_surface

__all__ = ["chamfer_endpoints", "part_transfer", "SAMPLES", "LABEL_SAMPLES"]

SAMPLES = 20_000
LABEL_SAMPLES = 50_000


@lru_cache(maxsize=16)
def _mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.load(path, force="mesh", process=False)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _points_of(path: Path) -> np.ndarray:
    """Surface samples of a submitted PLY (mesh) or its points (point cloud)."""
    import trimesh

    try:
        m = trimesh.load(str(path), process=False)
    except Exception as e:  # a broken file fails this pair's geometry metrics with its name
        raise TexmorphError(f"{path}: cannot read the geometry ({type(e).__name__}: {e})") from e
    faces = getattr(m, "faces", None)
    if faces is not None and len(faces):
        return sample_surface(np.asarray(m.vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64), SAMPLES, 0)[
            0
        ]
    pts = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise TexmorphError(f"{path}: no vertices found")
    return pts


def _gt(path: Path) -> tuple[np.ndarray, float]:
    v, f = _mesh(str(path))
    return sample_surface(v, f, SAMPLES, 0)[0], float(np.linalg.norm(v, axis=1).max())


def chamfer_endpoints(pair: PairData) -> dict[str, float]:
    """``chamfer_t0``, ``chamfer_t1`` and their mean ``chamfer_endpoints`` (module docstring)."""
    K = len(pair.times)
    out: dict[str, float] = {}
    for key, k, gt_path in (("chamfer_t0", 0, pair.source_mesh), ("chamfer_t1", K - 1, pair.target_mesh)):
        if k in pair.geometry and gt_path is not None:
            gt, radius = _gt(gt_path)
            out[key] = chamfer(_points_of(pair.geometry[k]), gt) / radius
    if "chamfer_t0" in out and "chamfer_t1" in out:
        out["chamfer_endpoints"] = 0.5 * (out["chamfer_t0"] + out["chamfer_t1"])
    return out


@lru_cache(maxsize=16)
def _labelled_samples(mesh_path: str, parts_path: str) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    v, f = _mesh(mesh_path)
    d = json.loads(Path(parts_path).read_text())
    labels, face_labels = tuple(d["labels"]), np.asarray(d["face_labels"], dtype=np.int64)
    if len(face_labels) != len(f):
        raise TexmorphError(f"{parts_path}: {len(face_labels)} face labels for a mesh of {len(f)} faces ({mesh_path})")
    pts, fi = sample_surface(v, f, LABEL_SAMPLES, 0)
    return pts, face_labels[fi], labels


def _label(points: np.ndarray, mesh: Path, parts: Path) -> tuple[np.ndarray, tuple[str, ...]]:
    from scipy.spatial import cKDTree

    pts, lab, names = _labelled_samples(str(mesh), str(parts))
    _, nn = cKDTree(pts).query(points, k=1)
    return lab[nn], names


def part_transfer(pair: PairData) -> dict[str, float]:
    """``part_transfer``, ``part_transfer_floor`` and ``part_transfer_margin`` (module docstring)."""
    with np.load(pair.correspondence) as d:
        missing = [k for k in ("source_points", "target_points") if k not in d]
        if missing:
            raise TexmorphError(f"{pair.correspondence}: missing arrays {missing}; has {sorted(d.files)}")
        src, tgt = np.asarray(d["source_points"], np.float64), np.asarray(d["target_points"], np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or src.shape != tgt.shape or len(src) == 0:
        raise TexmorphError(
            f"{pair.correspondence}: source_points and target_points must both be [N, 3] with N > 0, "
            f"got {list(src.shape)} and {list(tgt.shape)}"
        )
    la, names_a = _label(src, pair.source_mesh, pair.source_parts)
    lb, names_b = _label(tgt, pair.target_mesh, pair.target_parts)
    lf, _ = _label(src, pair.target_mesh, pair.target_parts)
    name_a = np.asarray(names_a, dtype=object)[la]
    shared = np.isin(name_a, np.asarray(names_b, dtype=object))
    if not shared.any():
        return {}  # no part names in common: the question does not apply to this pair
    nb = np.asarray(names_b, dtype=object)
    acc = float(np.mean(name_a[shared] == nb[lb][shared]))
    floor = float(np.mean(name_a[shared] == nb[lf][shared]))
    return {"part_transfer": acc, "part_transfer_floor": floor, "part_transfer_margin": acc - floor}
