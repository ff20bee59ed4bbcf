"""A morph's 3D scene for the viewer (docs/viewer.md): read from a folder of ``gaussians/<k>.ply`` (3DGS PLY
per t) or ``geometry/<k>.ply`` (a mesh or points per t), reduced to what a page loads in seconds (the most
visible Gaussians; meshes by vertex clustering), and packed by :func:`encode_scene` into a compact binary
(17 bytes per Gaussian: position as three 16-bit integers in the scene's box, colour and opacity as
bytes, log scales and the quaternion as bytes) that ``static/viewer.js`` reads. The page around it is
:mod:`texmorph.viewer`'s.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .errors import TexmorphError
from .splats import GaussianCloud, compact, read_gaussians_ply

__all__ = [
    "ViewerScene",
    "scene_from_folder",
    "encode_scene",
    "decode_header",
    "has_3d_output",
    "budget_gaussians",
    "MAGIC",
    "BYTES_PER_GAUSSIAN",
]

MAGIC = b"TMVIEW1\0"
#: position 3 x uint16, colour and opacity 4 x uint8, log scale 3 x uint8, quaternion 4 x uint8 (wxyz)
BYTES_PER_GAUSSIAN = 17


@dataclass(frozen=True)
class _Mesh:
    vertices: np.ndarray  # [V, 3]
    colours: np.ndarray  # [V, 3] in [0, 1]
    faces: np.ndarray  # [F, 3] int; empty: a point cloud


@dataclass
class ViewerScene:
    """What the page shows: per recorded time, Gaussians and/or a mesh, plus the background."""

    times: list[float]
    gaussians: list[GaussianCloud | None]
    meshes: list[_Mesh | None]
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    title: str = ""
    notes: list[str] = field(default_factory=list)  # what was reduced, for the page

    @property
    def n_gaussians(self) -> int:
        return max((g.n for g in self.gaussians if g is not None), default=0)


def has_3d_output(folder: Path) -> bool:
    """Whether a pair's (or a morph's) folder holds Gaussians or geometry per t."""
    return any(
        (Path(folder) / sub).is_dir() and any((Path(folder) / sub).glob("*.ply")) for sub in ("gaussians", "geometry")
    )


def budget_gaussians(megabytes: float, K: int) -> int:
    """Gaussians per t that fit ``megabytes`` of page data over ``K`` times (base64 in a page: 4/3)."""
    return max(500, int(megabytes * 1e6 / (K * BYTES_PER_GAUSSIAN * 4 / 3)))


def _read_mesh(path: Path, max_faces: int) -> _Mesh:
    import trimesh

    try:
        m = trimesh.load(str(path), process=False)
    except Exception as e:  # a stranger's file: any parse failure is bad input
        raise TexmorphError(f"{path}: not a mesh or point cloud trimesh reads ({type(e).__name__}: {e})") from e
    v = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    cols = None
    visual = getattr(m, "visual", None)
    try:
        vc = getattr(visual, "vertex_colors", None) if visual is not None else None
        if vc is None and hasattr(m, "colors"):
            vc = m.colors
        if vc is not None and len(vc) == len(v):
            cols = np.asarray(vc, dtype=np.float64)[:, :3] / 255.0
    except Exception:  # a texture we cannot bake: flat grey
        cols = None
    if cols is None:
        cols = np.full((len(v), 3), 0.7)
    if not np.isfinite(v).all():
        raise TexmorphError(f"{path}: non-finite vertex positions")
    if len(faces) > max_faces:
        v, cols, faces = _cluster(v, cols, faces, max_faces)
    elif not len(faces) and len(v) > max_faces:  # a point cloud: an even subset
        keep = np.linspace(0, len(v) - 1, max_faces).astype(np.int64)
        v, cols = v[keep], cols[keep]
    return _Mesh(v, cols, faces)


def _cluster(v: np.ndarray, c: np.ndarray, f: np.ndarray, max_faces: int) -> tuple[np.ndarray, ...]:
    """Vertex clustering: vertices merged per cell of a grid, coarser until at most ``max_faces``
    faces remain (degenerate ones dropped); positions and colours are the cell means."""
    lo, hi = v.min(0), v.max(0)
    span = np.maximum(hi - lo, 1e-9)
    g = 512
    while True:
        cell = np.minimum((v - lo) / span * g, g - 1).astype(np.int64)
        key = (cell[:, 0] * g + cell[:, 1]) * g + cell[:, 2]
        uniq, inv = np.unique(key, return_inverse=True)
        nf = inv[f]
        nf = nf[(nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])]
        nf = np.unique(np.sort(nf, axis=1), axis=0) if len(nf) else nf
        if len(nf) <= max_faces or g <= 8:
            break
        g //= 2
    # keep the winding of the first face of each merged triple: re-take faces in original order
    faces = inv[f]
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[ok]
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(first)]
    counts = np.bincount(inv, minlength=len(uniq)).astype(np.float64)[:, None]
    nv = np.zeros((len(uniq), 3))
    nc = np.zeros((len(uniq), 3))
    np.add.at(nv, inv, v)
    np.add.at(nc, inv, c)
    return nv / counts, nc / counts, faces


def scene_from_folder(
    folder: str | Path,
    times: Sequence[float],
    *,
    max_gaussians: int = 60_000,
    max_faces: int = 40_000,
    background: Sequence[float] = (1.0, 1.0, 1.0),
    title: str = "",
) -> ViewerScene:
    """The viewer scene of one morph: ``folder/gaussians/<k>.ply`` and ``folder/geometry/<k>.ply``
    for ``k < len(times)`` (either may be absent, not both). At most ``max_gaussians`` Gaussians per t
    (the most visible) and ``max_faces`` triangles (or points) per mesh are kept; the page says so."""
    folder = Path(folder)
    K = len(times)
    if not has_3d_output(folder):
        raise TexmorphError(
            f"{folder}: no gaussians/<k>.ply and no geometry/<k>.ply: the method wrote no 3D "
            "output to look at (image-pair methods have none; docs/viewer.md)"
        )
    gs: list[GaussianCloud | None] = []
    ms: list[_Mesh | None] = []
    notes = []
    reduced = 0
    for k in range(K):
        gp, mp = folder / "gaussians" / f"{k:03d}.ply", folder / "geometry" / f"{k:03d}.ply"
        if gp.is_file():
            cloud = read_gaussians_ply(gp)
            if cloud.n > max_gaussians:
                reduced = max(reduced, cloud.n)
            gs.append(compact(cloud, max_gaussians))
        else:
            gs.append(None)
        ms.append(_read_mesh(mp, max_faces) if mp.is_file() else None)
    if reduced:
        notes.append(f"Gaussians: the {max_gaussians:,} most visible of up to {reduced:,} per t")
    if all(g is None for g in gs) and all(m is None for m in ms):
        raise TexmorphError(
            f"{folder}: none of gaussians/000..{K - 1:03d}.ply or geometry/000..{K - 1:03d}.ply "
            f"exists for the {K} times"
        )
    rgb = (float(background[0]), float(background[1]), float(background[2]))
    return ViewerScene([float(t) for t in times], gs, ms, rgb, title, notes)


def _quantise(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, levels: int) -> np.ndarray:
    span = np.where(hi - lo > 1e-12, hi - lo, 1.0)
    return np.clip(np.rint((x - lo) / span * (levels - 1)), 0, levels - 1)


def encode_scene(scene: ViewerScene) -> bytes:
    """The binary the page decodes: ``MAGIC``, a little-endian uint32 header length, the JSON header,
    then 4-byte-aligned arrays at the offsets the header gives (docs/viewer.md, "Data")."""
    pts = [g.means for g in scene.gaussians if g is not None and g.n] + [
        m.vertices for m in scene.meshes if m is not None and len(m.vertices)
    ]
    if not pts:
        raise TexmorphError("the scene is empty: no Gaussian and no vertex at any t")
    allp = np.concatenate(pts)
    lo, hi = np.percentile(allp, 0.05, axis=0), np.percentile(allp, 99.95, axis=0)  # far outliers are clipped
    pad = 0.02 * float(np.max(hi - lo) or 1.0)
    lo, hi = lo - pad, hi + pad
    logs = [np.log(np.maximum(g.scales, 1e-12)) for g in scene.gaussians if g is not None and g.n]
    s_lo = float(np.percentile(np.concatenate(logs), 0.1)) if logs else 0.0
    s_hi = float(np.percentile(np.concatenate(logs), 99.9)) if logs else 1.0
    s_hi = max(s_hi, s_lo + 1e-3)
    blobs: list[bytes] = []
    offset = 0

    def put(arr: np.ndarray) -> dict[str, int]:
        nonlocal offset
        b = np.ascontiguousarray(arr).tobytes()
        entry = {"offset": offset, "bytes": len(b)}
        b += b"\0" * (-len(b) % 4)
        blobs.append(b)
        offset += len(b)
        return entry

    frames = []
    for t, g, m in zip(scene.times, scene.gaussians, scene.meshes):
        fr: dict[str, Any] = {"t": t}
        if g is not None and g.n:
            fr["gaussians"] = {
                "n": g.n,
                "position": put(_quantise(g.means, lo, hi, 65536).astype("<u2")),
                "rgba": put(
                    np.concatenate([np.rint(g.colours * 255), np.rint(g.opacities[:, None] * 255)], 1)
                    .clip(0, 255)
                    .astype(np.uint8)
                ),
                "scale": put(
                    _quantise(np.log(np.maximum(g.scales, 1e-12)), np.full(3, s_lo), np.full(3, s_hi), 256).astype(
                        np.uint8
                    )
                ),
                "rotation": put(np.rint(g.quats * 127.5 + 127.5).clip(0, 255).astype(np.uint8)),
            }
        if m is not None and len(m.vertices):
            fr["mesh"] = {
                "vertices": len(m.vertices),
                "faces": len(m.faces),
                "position": put(_quantise(m.vertices, lo, hi, 65536).astype("<u2")),
                "rgb": put(np.rint(m.colours * 255).clip(0, 255).astype(np.uint8)),
                "index": put(m.faces.astype("<u4")) if len(m.faces) else None,
            }
        frames.append(fr)
    header = {
        "format": "texmorph-view",
        "format_version": 1,
        "title": scene.title,
        "background": list(scene.background),
        "box": [lo.tolist(), hi.tolist()],
        "log_scale": [s_lo, s_hi],
        "frames": frames,
        "notes": scene.notes,
    }
    hb = json.dumps(header, separators=(",", ":")).encode()
    hb += b" " * (-(len(MAGIC) + 4 + len(hb)) % 4)
    return MAGIC + struct.pack("<I", len(hb)) + hb + b"".join(blobs)


def decode_header(data: bytes) -> dict[str, Any]:
    """The JSON header of :func:`encode_scene`'s binary (what the page reads first)."""
    if data[: len(MAGIC)] != MAGIC:
        raise TexmorphError("not a texmorph viewer scene (bad magic)")
    (n,) = struct.unpack_from("<I", data, len(MAGIC))
    return json.loads(data[len(MAGIC) + 4 : len(MAGIC) + 4 + n])
