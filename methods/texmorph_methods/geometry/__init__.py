"""Geometry shared by the mesh-based methods: surface extraction from fitted Gaussians,
mesh helpers, geodesics on the hybrid graph and the ARAP energy.

Imports numpy and scipy; torch only where a function needs it (extraction, ARAP).
"""

from .mesh import Mesh, chamfer, closest_points, decimate, largest_component, load_mesh, sample_surface

__all__ = ["Mesh", "chamfer", "closest_points", "decimate", "largest_component", "load_mesh", "sample_surface"]
