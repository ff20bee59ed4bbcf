"""3D Gaussian splatting engine shared by the point-based methods.

* :class:`Gaussians` — the container (3DGS parametrisation);
* :func:`render` — gsplat on CUDA, our differentiable rasterizer on the CPU;
* :func:`fit` — 3DGS fitting of a :class:`~texmorph.types.Capture`;
* :func:`read_ply` / :func:`write_ply` — the standard 3DGS PLY layout.

docs/gaussians.md describes the design, the semantics and the measured figures.
"""

from .model import Gaussians, eval_sh, rgb_to_sh, sh_to_rgb
from .ply import ply_comments, read_ply, write_ply
from .render import RenderOutput, render

__all__ = [
    "Gaussians",
    "render",
    "RenderOutput",
    "eval_sh",
    "rgb_to_sh",
    "sh_to_rgb",
    "read_ply",
    "write_ply",
    "ply_comments",
    "fit",
    "FitConfig",
    "PRESETS",
    "fit_cached",
    "evaluate",
    "fit_and_evaluate",
    "FitReport",
]


#: the fitting's names, imported on first use (they pull in scipy, the stereo and the training loop)
_LAZY = {
    "fit": "fitting",
    "FitConfig": "fitting",
    "PRESETS": "fitting",
    "fit_cached": "cache",
    "evaluate": "evaluation",
    "fit_and_evaluate": "evaluation",
    "FitReport": "evaluation",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(name)
