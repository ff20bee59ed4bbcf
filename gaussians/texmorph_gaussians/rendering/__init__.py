"""The renderer: ``render(gaussians, camera)``, one interface over three back ends (gsplat on CUDA,
our CPU tile rasterizer, its dense twin).

The modules: :mod:`.frontend` (the back ends behind ``render``), :mod:`.rasterize` (the projection's
PyTorch twin and the CPU rasterizer's autograd Function), :mod:`.fused` (the compiled projection),
:mod:`.tiles` (the rasterizer's numba kernels) and :mod:`.reference` (the dense twin).
"""

from .frontend import (
    BACKENDS,
    RASTERIZE_MODES,
    RenderOutput,
    camera_tensors,
    gaussian_colors,
    project_gaussians,
    render,
    render_rgba,
    resolve_backend,
)

__all__ = [
    "render",
    "render_rgba",
    "RenderOutput",
    "resolve_backend",
    "camera_tensors",
    "gaussian_colors",
    "project_gaussians",
    "BACKENDS",
    "RASTERIZE_MODES",
]
