"""3D Gaussians as files, with numpy only: the 3DGS PLY a method writes per t
(``<pair>/gaussians/<k>.ply``, docs/formats.md) and the compact form the viewer loads.

The PLY is the layout of the original 3DGS code (``texmorph_gaussians.ply`` writes
it): one ``vertex`` element of float properties ``x y z``, ``f_dc_0..2`` (SH degree 0),
``opacity`` (a logit), ``scale_0..2`` (log scales), ``rot_0..3`` (a wxyz quaternion), and
optionally normals and ``f_rest_*``. This module reads it without torch, checks it as input
from a stranger (:func:`inspect_gaussians_ply` reads the header only, and the size must match
it), and reduces it to what a web page can load (:func:`compact`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import TexmorphError

__all__ = [
    "GaussianCloud",
    "inspect_gaussians_ply",
    "read_gaussians_ply",
    "compact",
    "reduce_gaussians_ply",
    "SH_C0",
    "REQUIRED",
    "MAX_GAUSSIANS_BYTES",
    "VIEW_MAX_GAUSSIANS",
]

#: The zeroth SH basis: colour = 0.5 + SH_C0 * f_dc.
SH_C0 = 0.28209479177387814
#: The properties the viewer needs (the others, normals and f_rest_*, may be present).
REQUIRED = (
    "x",
    "y",
    "z",
    "f_dc_0",
    "f_dc_1",
    "f_dc_2",
    "opacity",
    "scale_0",
    "scale_1",
    "scale_2",
    "rot_0",
    "rot_1",
    "rot_2",
    "rot_3",
)
#: Largest ``gaussians/<k>.ply`` the validator accepts: 64 MiB, about 650 000 Gaussians of SH degree 1
#: (26 floats each) or 270 000 of degree 3.
MAX_GAUSSIANS_BYTES = 64 << 20
_HEADER_MAX = 1 << 16
_TYPES = {"float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


@dataclass(frozen=True)
class GaussianCloud:
    """Gaussians as arrays: ``means [N, 3]``, ``quats [N, 4]`` (wxyz, normalised), ``scales [N, 3]``
    (linear), ``opacities [N]`` (in [0, 1]), ``colours [N, 3]`` (the SH degree-0 colour, in [0, 1])."""

    means: np.ndarray
    quats: np.ndarray
    scales: np.ndarray
    opacities: np.ndarray
    colours: np.ndarray

    @property
    def n(self) -> int:
        return int(self.means.shape[0])


def _header(path: Path, raw: bytes) -> tuple[int, np.dtype, int]:
    """(vertex count, record dtype, body offset) of a 3DGS PLY whose first bytes are ``raw``."""
    end = raw.find(b"end_header\n")
    if not raw.startswith(b"ply\n") or end < 0:
        raise TexmorphError(
            f"{path}: not a PLY file (no 'ply' magic, or no 'end_header' in its first {_HEADER_MAX} bytes)"
        )
    lines = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt, count, props, elements = None, None, [], []
    for ln in lines[1:]:
        parts = ln.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format" and len(parts) >= 2:
            fmt = parts[1]
        elif parts[0] == "element" and len(parts) == 3:
            elements.append(parts[1])
            if parts[1] == "vertex" and len(elements) == 1 and parts[2].isdigit():
                count = int(parts[2])
        elif parts[0] == "property" and len(elements) == 1:
            if len(parts) != 3 or parts[1] not in _TYPES:
                raise TexmorphError(
                    f"{path}: vertex property {' '.join(parts[1:])!r} is not a float; a 3DGS PLY "
                    "has float properties only"
                )
            props.append((parts[2], _TYPES[parts[1]]))
        else:
            raise TexmorphError(f"{path}: unexpected PLY header line {ln[:80]!r}")
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise TexmorphError(f"{path}: PLY format {fmt!r}; expected binary_little_endian (as 3DGS writes)")
    if elements[:1] != ["vertex"] or count is None:
        raise TexmorphError(f"{path}: the first PLY element must be 'vertex' with a count, got {elements}")
    if len(elements) > 1:
        raise TexmorphError(f"{path}: a 3DGS PLY has one element ('vertex'), got {elements}")
    names = [n for n, _ in props]
    missing = [n for n in REQUIRED if n not in names]
    if missing or len(set(names)) != len(names):
        raise TexmorphError(
            f"{path}: not a 3DGS PLY: missing properties {missing} (or duplicated ones); has {names[:20]}"
        )
    endian = "<" if fmt == "binary_little_endian" else ">"
    return count, np.dtype([(n, endian + t) for n, t in props]), end + len(b"end_header\n")


def inspect_gaussians_ply(path: str | os.PathLike) -> int:
    """The number of Gaussians in a 3DGS PLY, from its header; raises :class:`TexmorphError` when the
    file is not one, or its size is not what its header says (truncated, or data appended)."""
    path = Path(path)
    with open(path, "rb") as f:
        raw = f.read(_HEADER_MAX)
    count, dt, body = _header(path, raw)
    size = path.stat().st_size
    if size != body + count * dt.itemsize:
        raise TexmorphError(
            f"{path}: {size} bytes, but its header says {body} + {count} x {dt.itemsize} = {body + count * dt.itemsize}"
        )
    return count


def read_gaussians_ply(path: str | os.PathLike) -> GaussianCloud:
    """The Gaussians of a 3DGS PLY (checked as :func:`inspect_gaussians_ply` does); non-finite values
    are refused."""
    path = Path(path)
    inspect_gaussians_ply(path)
    raw = path.read_bytes()
    count, dt, body = _header(path, raw[:_HEADER_MAX])
    rec = np.frombuffer(raw, dtype=dt, count=count, offset=body)

    def col(*names: str) -> np.ndarray:
        return (
            np.stack([np.asarray(rec[n], dtype=np.float64) for n in names], axis=1)
            if count
            else np.zeros((0, len(names)))
        )

    means, dc = col("x", "y", "z"), col("f_dc_0", "f_dc_1", "f_dc_2")
    logit, log_s, q = (
        col("opacity")[:, 0],
        col("scale_0", "scale_1", "scale_2"),
        col("rot_0", "rot_1", "rot_2", "rot_3"),
    )
    if not all(np.isfinite(a).all() for a in (means, dc, logit, log_s, q)):
        raise TexmorphError(f"{path}: non-finite values in a Gaussian")
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(norm > 1e-12, q / np.maximum(norm, 1e-12), np.array([1.0, 0, 0, 0]))
    return GaussianCloud(
        means=means,
        quats=q,
        scales=np.exp(np.clip(log_s, -30, 10)),
        opacities=1.0 / (1.0 + np.exp(-np.clip(logit, -60, 60))),
        colours=np.clip(0.5 + SH_C0 * dc, 0.0, 1.0),
    )


def compact(cloud: GaussianCloud, max_gaussians: int) -> GaussianCloud:
    """At most ``max_gaussians`` of ``cloud``: the most visible ones (opacity times the area of the
    two largest axes), the faint and the tiny dropped first, so that a page loads in seconds."""
    if cloud.n <= max_gaussians:
        return cloud
    s = np.sort(cloud.scales, axis=1)
    weight = cloud.opacities * s[:, 2] * s[:, 1]
    keep = np.sort(np.argpartition(-weight, max_gaussians - 1)[:max_gaussians])
    return GaussianCloud(
        cloud.means[keep], cloud.quats[keep], cloud.scales[keep], cloud.opacities[keep], cloud.colours[keep]
    )


#: The most Gaussians per t that `texmorph eval` keeps in ``gaussians/<k>.ply`` (the most visible; a
#: fit of the GPU preset has up to a million): the output is for viewers, and a run's disk use stays
#: at most about 7 MB per t (SH degree 0: 17 floats per Gaussian).
VIEW_MAX_GAUSSIANS = 100_000
_VIEW_PROPS = (
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "f_dc_0",
    "f_dc_1",
    "f_dc_2",
    "opacity",
    "scale_0",
    "scale_1",
    "scale_2",
    "rot_0",
    "rot_1",
    "rot_2",
    "rot_3",
)


def reduce_gaussians_ply(
    src: str | os.PathLike, dst: str | os.PathLike, max_gaussians: int = VIEW_MAX_GAUSSIANS
) -> int:
    """Write ``dst``: the 3DGS PLY ``src`` with at most ``max_gaussians`` Gaussians (the most visible,
    as :func:`compact` picks them) and SH degree 0 (the view-independent colour; ``f_rest_*``
    dropped), the kept values bit for bit. Returns the number written."""
    src, dst = Path(src), Path(dst)
    inspect_gaussians_ply(src)
    raw = src.read_bytes()
    count, dt, body = _header(src, raw[:_HEADER_MAX])
    rec = np.frombuffer(raw, dtype=dt, count=count, offset=body)
    if count > max_gaussians:
        logit = np.clip(rec["opacity"].astype(np.float64), -60, 60)
        s = np.sort(np.stack([rec[f"scale_{i}"].astype(np.float64) for i in range(3)], 1), axis=1)
        weight = -np.logaddexp(0, -logit) + s[:, 2] + s[:, 1]  # log(opacity · s_max · s_mid), as compact()
        keep = np.sort(np.argpartition(-weight, max_gaussians - 1)[:max_gaussians])
        rec = rec[keep]
    out = np.zeros(len(rec), dtype=np.dtype([(n, "<f4") for n in _VIEW_PROPS]))
    for n in _VIEW_PROPS:
        if n in (dt.names or ()):
            out[n] = rec[n]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment texmorph 3D Gaussians (3DGS layout), SH degree 0, "
        f"at most {max_gaussians} of {count}\nelement vertex {len(out)}\n"
        + "".join(f"property float {n}\n" for n in _VIEW_PROPS)
        + "end_header\n"
    )
    from .imageio import atomic_write_bytes

    dst.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(dst, header.encode("ascii") + out.tobytes())
    return len(out)
