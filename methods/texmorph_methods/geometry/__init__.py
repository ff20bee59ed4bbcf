"""SemMorph3D's geometry (its variants and ``neuromorph`` included; no other method uses it
today): surface extraction from fitted Gaussians, mesh helpers, geodesics on the hybrid
graph and the ARAP energy. Nothing in it is specific to SemMorph3D, so a new mesh-based
method may build on it.

Imports numpy and scipy; torch only where a function needs it (extraction, ARAP).
"""

from .mesh import Mesh, chamfer, closest_points, decimate, largest_component, load_mesh, sample_surface

__all__ = ["Mesh", "chamfer", "closest_points", "decimate", "largest_component", "load_mesh", "sample_surface"]
