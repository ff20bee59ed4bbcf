"""Read and write the standard 3DGS PLY layout (binary little-endian, numpy only).

One ``vertex`` element with float32 properties, in this order (as the original 3DGS
code writes them, and as common splat viewers read them)::

    x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 f_rest_0 .. f_rest_{3(K-1)-1} opacity
    scale_0 scale_1 scale_2 rot_0 rot_1 rot_2 rot_3

``opacity`` is the logit, ``scale_*`` the log scales, ``rot_*`` the wxyz quaternion
(not necessarily normalised), ``nx ny nz`` zeros. ``f_rest`` is channel-major: the
``K - 1`` higher-order coefficients of R, then those of G, then B.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from texmorph.imageio import atomic_write_bytes

from .errors import GaussianError
from .model import Gaussians, sh_degree_from_bases

__all__ = ["write_ply", "read_ply", "ply_comments", "ply_property_names"]


def ply_property_names(sh_degree: int) -> list[str]:
    k = (sh_degree + 1) ** 2
    return (
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
        + [f"f_rest_{i}" for i in range(3 * (k - 1))]
        + ["opacity", "scale_0", "scale_1", "scale_2"]
        + [f"rot_{i}" for i in range(4)]
    )


def write_ply(path: str | os.PathLike, gaussians: Gaussians, comments: Sequence[str] = ()) -> Path:
    """Write ``gaussians`` to ``path`` (float32, binary little-endian); returns the path.

    ``comments`` become extra ``comment`` header lines (one line each, ASCII), e.g. the
    ``rasterize_mode`` the Gaussians were fitted with; readers ignore them."""
    for c in comments:
        if "\n" in c or "\r" in c or not c.isascii():
            raise GaussianError(f"write_ply: a comment must be one ASCII line, got {c!r}")
    g = gaussians.detach().to(device="cpu", dtype=torch.float32)
    n, k = g.n, g.sh.shape[1]
    names = ply_property_names(g.sh_degree)
    sh = g.sh.numpy()  # [N, K, 3]
    cols = [
        g.means.numpy(),
        np.zeros((n, 3), np.float32),
        sh[:, 0, :],
        sh[:, 1:, :].transpose(0, 2, 1).reshape(n, 3 * (k - 1)),  # channel-major f_rest
        g.logit_opacities.numpy()[:, None],
        g.log_scales.numpy(),
        g.quats.numpy(),
    ]
    data = np.concatenate(cols, axis=1).astype("<f4")
    if data.shape[1] != len(names):
        raise AssertionError(f"internal: {data.shape[1]} columns for {len(names)} properties")
    rec = np.empty(n, dtype=np.dtype([(nm, "<f4") for nm in names]))
    rec[:] = np.ascontiguousarray(data).view(rec.dtype).reshape(n)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment texmorph 3D Gaussians (3DGS layout)\n"
        + "".join(f"comment {c}\n" for c in comments)
        + f"element vertex {n}\n"
        + "".join(f"property float {nm}\n" for nm in names)
        + "end_header\n"
    )
    path = Path(path)
    atomic_write_bytes(path, header.encode("ascii") + rec.tobytes())
    return path


_PLY_TYPES = {
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
    "uchar": "u1",
    "uint8": "u1",
    "char": "i1",
    "int8": "i1",
    "ushort": "u2",
    "uint16": "u2",
    "short": "i2",
    "int16": "i2",
    "uint": "u4",
    "uint32": "u4",
    "int": "i4",
    "int32": "i4",
}


def ply_comments(path: str | os.PathLike) -> list[str]:
    """The ``comment`` lines of a PLY header, without the keyword (e.g.
    ``["texmorph 3D Gaussians (3DGS layout)", "rasterize_mode antialiased"]``)."""
    path = Path(path)
    with open(path, "rb") as f:
        lines, _ = _header_lines(path, f.read(1 << 16))
    return [ln[8:] for ln in lines if ln.startswith("comment ")]


def _header_lines(path: Path, raw: bytes) -> tuple[list[str], int]:
    """(header lines, offset of the binary body) of a PLY whose first bytes are ``raw``."""
    end = raw.find(b"end_header\n")
    if not raw.startswith(b"ply") or end < 0:
        raise GaussianError(f"{path}: not a PLY file (no 'ply' magic / 'end_header')")
    return raw[:end].decode("ascii", errors="replace").splitlines(), end + len(b"end_header\n")


def read_ply(path: str | os.PathLike, dtype: torch.dtype = torch.float32) -> Gaussians:
    """Read a 3DGS PLY (binary little- or big-endian; extra properties and elements after
    ``vertex`` are ignored). Raises :class:`GaussianError` saying which property is missing."""
    path = Path(path)
    raw = path.read_bytes()
    lines, body = _header_lines(path, raw)
    fmt, elements, current = None, [], None
    for ln in lines:
        parts = ln.split()
        if not parts:
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            current = {"name": parts[1], "count": int(parts[2]), "props": []}
            elements.append(current)
        elif parts[0] == "property":
            if current is None:
                raise GaussianError(f"{path}: property before any element")
            if parts[1] == "list":
                current["props"].append(("list", parts[-1]))
            else:
                if parts[1] not in _PLY_TYPES:
                    raise GaussianError(f"{path}: unsupported PLY property type {parts[1]!r}")
                current["props"].append((_PLY_TYPES[parts[1]], parts[2]))
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise GaussianError(
            f"{path}: PLY format {fmt!r} is not supported; expected binary_little_endian "
            "(as 3DGS writes) or binary_big_endian"
        )
    if not elements or elements[0]["name"] != "vertex":
        raise GaussianError(f"{path}: the first PLY element must be 'vertex', got {[e['name'] for e in elements]}")
    vert = elements[0]
    if any(t == "list" for t, _ in vert["props"]):
        raise GaussianError(f"{path}: list properties in 'vertex' are not supported")
    endian = "<" if fmt == "binary_little_endian" else ">"
    dt = np.dtype([(nm, endian + t) for t, nm in vert["props"]])
    rec = np.frombuffer(raw, dtype=dt, count=vert["count"], offset=body)
    have = set(dt.names)
    n_rest = len([nm for nm in dt.names if nm.startswith("f_rest_")])
    if n_rest % 3:
        raise GaussianError(f"{path}: {n_rest} f_rest_* properties; expected a multiple of 3")
    k = n_rest // 3 + 1
    sh_degree_from_bases(k)
    need = ply_property_names(sh_degree_from_bases(k))
    missing = [nm for nm in need if nm not in have and nm not in ("nx", "ny", "nz")]
    if missing:
        raise GaussianError(f"{path}: not a 3DGS PLY; missing properties {missing}; has {list(dt.names)}")

    def col(*names: str) -> np.ndarray:
        return np.stack([np.asarray(rec[nm], dtype=np.float64) for nm in names], axis=1)

    n = vert["count"]
    means = col("x", "y", "z")
    dc = col("f_dc_0", "f_dc_1", "f_dc_2")
    rest = (
        col(*[f"f_rest_{i}" for i in range(n_rest)]).reshape(n, 3, k - 1).transpose(0, 2, 1)
        if k > 1
        else np.zeros((n, 0, 3))
    )
    sh = np.concatenate([dc[:, None, :], rest], axis=1)
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=dtype)  # noqa: E731
    return Gaussians(
        t(means),
        t(col("rot_0", "rot_1", "rot_2", "rot_3")),
        t(col("scale_0", "scale_1", "scale_2")),
        t(np.asarray(rec["opacity"], dtype=np.float64)),
        t(sh),
    )
