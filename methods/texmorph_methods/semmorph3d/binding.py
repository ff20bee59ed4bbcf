"""Mesh-anchored Gaussians (paper Eq. 1 and 4).

Each Gaussian is bound to its nearest face f = (V1, V2, V3) with normal n_f: its mean is
``mu = w1 V1 + w2 V2 + w3 V3 + d n_f``, where (w1, w2, w3) are the barycentric
coordinates of the mean's orthogonal projection onto the face's plane and d its signed
distance to that plane. The projection may fall slightly outside the triangle (a Gaussian
nearest to an edge); the coordinates are then not clamped, so that the binding reproduces
every mean exactly and the Gaussian keeps its place as the face moves. When the vertices
deform, ``mu(t) = sum_i w_i V_i(t) + d n_f(t)``: the paper's Eq. 4 with the offset kept
(Eq. 4 as printed drops ``d n_f``, which would flatten every Gaussian onto the mesh).

That projection binding (``mode="projection"``, the paper's) has a failure the morph shows:
a Gaussian nearest to a thin sliver face (decimated meshes have them) projects onto the
sliver's plane far outside the triangle, with barycentric coordinates of -20 (on `mini`'s
dog, 3.5 % of the Gaussians have a coordinate below -2), so that as the sliver opens up
in the morph the Gaussian is thrown far off the surface: the detached blobs under the
dog's belly. ``mode="closest"`` binds each mean to its closest point q on the mesh (the
coordinates of q, inside the triangle) and keeps the rest ``mu - q`` in the face's
orthonormal frame (first edge, normal x edge, normal): a normal offset ``d`` and an
in-plane ``tangent``, carried rigidly by the face's frame,
``mu(t) = sum_i w_i V_i(t) + R_f(t) (tangent_1, tangent_2, d)``. It reproduces every mean
too, equals the projection binding wherever the projection lies inside its face (the
tangent is 0 there), and a Gaussian off its face's corner stays within its distance to the
mesh of the face however the face deforms.

Optionally (``face_rotations``) the Gaussians' rotations follow their face's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from texmorph.errors import TexmorphError
from texmorph_gaussians.geometry.mesh import Mesh, closest_points

__all__ = ["Binding", "BIND_MODES", "bind", "face_frames", "rotmat_to_quat", "quat_multiply"]


@dataclass(frozen=True, eq=False)
class Binding:
    """Gaussians bound to a mesh: face ``[N]``, barycentric ``[N, 3]``, normal offset ``[N]`` and,
    for the closest-point binding, an in-plane offset ``tangent [N, 2]``."""

    face: torch.Tensor  # [N] int64, index into the mesh's faces
    bary: torch.Tensor  # [N, 3] barycentric coordinates of the anchor point on the face's plane (sum 1)
    offset: torch.Tensor  # [N] signed distance along the face normal
    faces: torch.Tensor  # [F, 3] int64, the mesh's faces
    tangent: torch.Tensor | None = None  # [N, 2] in the face's frame (first edge, normal x edge); None: 0

    @property
    def n(self) -> int:
        return int(self.face.shape[0])

    def positions(self, vertices: torch.Tensor) -> torch.Tensor:
        """Means ``[..., N, 3]`` for vertices ``[..., V, 3]`` (Eq. 1 / 4, offset kept)."""
        tri = vertices[..., self.faces[self.face], :]  # [..., N, 3, 3]
        if self.tangent is None:
            n = _unit_normals(tri)
            return (self.bary[..., None] * tri).sum(-2) + self.offset[:, None] * n
        local = torch.cat([self.tangent, self.offset[:, None]], 1)  # [N, 3] in the face frame
        return (self.bary[..., None] * tri).sum(-2) + (_tri_frames(tri) @ local[:, :, None])[..., 0]

    def with_offset(self, offset: torch.Tensor) -> "Binding":
        """The same binding with another normal offset ``[N]`` (what refinement optimises)."""
        return Binding(self.face, self.bary, offset, self.faces, self.tangent)

    def state(self) -> dict[str, torch.Tensor]:
        d = {"face": self.face, "bary": self.bary, "offset": self.offset, "faces": self.faces}
        if self.tangent is not None:
            d["tangent"] = self.tangent
        return d

    @classmethod
    def from_state(cls, d: dict[str, torch.Tensor]) -> "Binding":
        return cls(d["face"], d["bary"], d["offset"], d["faces"], d.get("tangent"))

    def vertex_weights(self, n_vertices: int, gaussian_weight: torch.Tensor | None = None) -> torch.Tensor:
        """Sparse ``[V, N]`` row-normalised weights that average Gaussians onto vertices
        (barycentric weights clamped to [0, 1], times ``gaussian_weight [N]`` if given, e.g.
        the opacities); a vertex without Gaussians gets none."""
        w = self.bary.clamp(0, 1)
        w = w / w.sum(1, keepdim=True).clamp_min(1e-12)
        if gaussian_weight is not None:
            w = w * gaussian_weight.to(w.dtype)[:, None]
        rows = self.faces[self.face].reshape(-1)
        cols = torch.arange(self.n).repeat_interleave(3)
        vals = w.reshape(-1).to(torch.float32)
        keep = vals > 0  # a Gaussian off the face's corner: no weight on that vertex
        rows, cols, vals = rows[keep], cols[keep], vals[keep]
        tot = torch.zeros(n_vertices).index_add_(0, rows, vals)
        vals = vals / tot[rows].clamp_min(1e-12)
        return torch.sparse_coo_tensor(
            torch.stack([rows, cols]), vals, (n_vertices, self.n), check_invariants=True
        ).coalesce()


def _unit_normals(tri: torch.Tensor) -> torch.Tensor:
    n = torch.linalg.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :], dim=-1)
    return n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


#: the ways of binding a mean to its face (module docstring)
BIND_MODES = ("projection", "closest")


def bind(mesh: Mesh, means: np.ndarray | torch.Tensor, mode: str = "projection") -> Binding:
    """Bind ``means [N, 3]`` to the nearest faces of ``mesh``: by the orthogonal projection onto
    the face's plane (``"projection"``, the paper's Eq. 1) or by the closest point on the face
    with the rest kept in its frame (``"closest"``); module docstring."""
    if mode not in BIND_MODES:
        raise TexmorphError(f"bind: unknown mode {mode!r}; expected one of {', '.join(BIND_MODES)}")
    mu = np.asarray(means.detach().cpu().numpy() if isinstance(means, torch.Tensor) else means, dtype=np.float64)
    if mu.ndim != 2 or mu.shape[1] != 3:
        raise TexmorphError(f"bind: means must be [N, 3], got {list(mu.shape)}")
    q, _, face = closest_points(mesh, mu)
    tri = mesh.vertices[mesh.faces[face]]  # [N, 3, 3]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n = np.cross(e1, e2)
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    if (nn[:, 0] <= 1e-15).any():
        raise TexmorphError(f"bind: {int((nn[:, 0] <= 1e-15).sum())} Gaussians are nearest to zero-area faces")
    n = n / nn
    if mode == "projection":
        d = ((mu - tri[:, 0]) * n).sum(1)
        p = mu - d[:, None] * n - tri[:, 0]  # projection, relative to V1
    else:
        p = q - tri[:, 0]  # the closest point, relative to V1 (on the face)
    # barycentric coordinates of p in (e1, e2): solve the 2x2 normal equations
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    p1, p2 = (p * e1).sum(1), (p * e2).sum(1)
    det = d11 * d22 - d12 * d12
    b2 = (d22 * p1 - d12 * p2) / det
    b3 = (d11 * p2 - d12 * p1) / det
    bary = np.stack([1 - b2 - b3, b2, b3], 1)
    tangent = None
    if mode == "closest":
        bary = np.clip(bary, 0.0, 1.0)  # q is on the face: only rounding leaves it
        bary /= bary.sum(1, keepdims=True)
        frames = _tri_frames(torch.as_tensor(tri)).numpy()  # [N, 3, 3], columns: edge, normal x edge, normal
        local = np.einsum("nji,nj->ni", frames, mu - (bary[..., None] * tri).sum(1))
        d, tangent = local[:, 2], torch.as_tensor(local[:, :2], dtype=torch.float32)
    return Binding(
        torch.as_tensor(face, dtype=torch.int64),
        torch.as_tensor(bary, dtype=torch.float32),
        torch.as_tensor(d, dtype=torch.float32),
        torch.as_tensor(mesh.faces, dtype=torch.int64),
        tangent,
    )


def _tri_frames(tri: torch.Tensor) -> torch.Tensor:
    """Orthonormal frames ``[..., 3, 3]`` of triangles ``[..., 3, 3]`` (columns: first edge, normal x
    edge, normal)."""
    e1 = tri[..., 1, :] - tri[..., 0, :]
    e1 = e1 / e1.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    n = _unit_normals(tri)
    return torch.stack([e1, torch.linalg.cross(n, e1, dim=-1), n], -1)


def face_frames(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Orthonormal frames ``[..., F, 3, 3]`` (columns: first edge, normal x edge, normal)."""
    return _tri_frames(vertices[..., faces, :])


def rotmat_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Unit quaternions ``[..., 4]`` (wxyz) of rotation matrices ``[..., 3, 3]`` (Shepperd's method)."""
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = torch.stack(
        [
            torch.stack(
                [1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
            ),
            torch.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
                ],
                -1,
            ),
        ],
        -2,
    )  # [..., 4, 4]: candidate k is 4 q_k q (well conditioned when q_k is largest)
    diag = torch.stack(
        [
            1 + tr,
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        -1,
    )
    k = diag.argmax(-1)
    q = torch.gather(cands, -2, k[..., None, None].expand(*k.shape, 1, 4))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a * b`` of wxyz quaternions ``[..., 4]``."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )
