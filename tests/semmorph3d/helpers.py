"""Small real meshes and Gaussians for the SemMorph3D and geometry tests."""

from __future__ import annotations

import numpy as np
import torch

from texmorph_gaussians.geometry.mesh import Mesh


def icosphere(subdivisions: int = 2, radius: float = 1.0) -> Mesh:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(np.asarray(m.vertices), np.asarray(m.faces))


def box(extents=(1.0, 0.6, 0.4)) -> Mesh:
    import trimesh

    m = trimesh.creation.box(extents=extents)
    m = m.subdivide().subdivide()
    return Mesh(np.asarray(m.vertices), np.asarray(m.faces))


def tetra() -> Mesh:
    """A regular-ish tetrahedron: 4 vertices, 4 faces, 6 edges (hand-computable)."""
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Mesh(v, f)


def horseshoe(gap_angle_deg: float = 20.0, R: float = 0.7, r: float = 0.12, nu: int = 60, nv: int = 12) -> Mesh:
    """A closed tube bent into a horseshoe whose two capped ends are ``gap_angle_deg`` apart
    on the circle of radius R: near in space, far along the surface. A k-NN edge across
    the gap is the kind of shortcut the hybrid graph must reject."""
    u = np.linspace(0, 2 * np.pi - np.radians(gap_angle_deg), nu)
    v = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    U, V = np.meshgrid(u, v, indexing="ij")
    x = (R + r * np.cos(V)) * np.cos(U)
    y = (R + r * np.cos(V)) * np.sin(U)
    z = r * np.sin(V)
    verts = np.stack([x, y, z], -1).reshape(-1, 3)
    faces = []
    for i in range(nu - 1):
        for j in range(nv):
            a, b = i * nv + j, i * nv + (j + 1) % nv
            c, d = (i + 1) * nv + j, (i + 1) * nv + (j + 1) % nv
            faces += [[a, c, b], [b, c, d]]
    c0 = len(verts)
    c1 = c0 + 1
    ends = [[R * np.cos(u[0]), R * np.sin(u[0]), 0], [R * np.cos(u[-1]), R * np.sin(u[-1]), 0]]
    verts = np.concatenate([verts, ends])
    last = (nu - 1) * nv
    for j in range(nv):
        faces.append([c0, j, (j + 1) % nv])
        faces.append([c1, last + (j + 1) % nv, last + j])
    from texmorph_gaussians.geometry.extract import orient_outward

    return orient_outward(Mesh(verts, np.array(faces)))


def surface_gaussians(mesh: Mesh, n: int = 4000, seed: int = 0, scale: float = 0.02, opacity: float = 0.9):
    """Flat Gaussians on a mesh's surface (tangent discs, thin along the normal), grey."""
    from texmorph_gaussians.model import Gaussians, rgb_to_sh
    from texmorph.surface import sample_surface
    from texmorph_gaussians.geometry.mesh import face_normals
    from texmorph_methods.semmorph3d.binding import rotmat_to_quat

    pts, fi = sample_surface(mesh.vertices, mesh.faces, n, seed)
    nrm = face_normals(mesh.vertices, mesh.faces)[fi]
    a = np.cross(nrm, [0.3, 0.5, 0.8])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(nrm, a)
    R = torch.as_tensor(np.stack([a, b, nrm], -1), dtype=torch.float32)
    q = rotmat_to_quat(R)
    ls = torch.log(torch.tensor([scale, scale, scale * 0.05])).repeat(n, 1)
    logit = torch.full((n,), float(np.log(opacity / (1 - opacity))))
    sh = torch.zeros(n, 1, 3)
    sh[:, 0] = rgb_to_sh(torch.full((n, 3), 0.5))
    return Gaussians(torch.as_tensor(pts, dtype=torch.float32), q, ls, logit, sh)
