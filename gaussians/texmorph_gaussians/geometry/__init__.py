"""Gaussians to meshes: :mod:`.extract` (a watertight mesh from fitted Gaussians: density,
TSDF or Poisson) and the triangle-mesh helpers it works with, :mod:`.mesh`."""

from .extract import EXTRACTORS, ExtractResult, extract_mesh
from .mesh import Mesh, closest_points, decimate, largest_component, load_mesh

__all__ = [
    "EXTRACTORS",
    "ExtractResult",
    "extract_mesh",
    "Mesh",
    "closest_points",
    "decimate",
    "largest_component",
    "load_mesh",
]
