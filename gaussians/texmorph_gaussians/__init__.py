"""texmorph's 3D Gaussian splatting engine, shared by the point-based methods.

* :class:`Gaussians` — the container (3DGS parametrisation);
* :func:`render` — gsplat on CUDA, our differentiable rasterizer on the CPU (:mod:`.rendering`);
* :func:`fit` — 3DGS fitting of a :class:`~texmorph.types.Capture`, cached, evaluated on
  held-out views (:mod:`.fitting`);
* :func:`read_ply` / :func:`write_ply` — the standard 3DGS PLY layout;
* :mod:`.geometry` — meshes from fitted Gaussians;
* :class:`GaussianError` — bad input to the engine (a :class:`~texmorph.errors.TexmorphError`).

The engine imports texmorph's core and third-party libraries only; its command is ``texmorph fit``
(:mod:`.cli`). docs/gaussians.md describes the design, the semantics and the measured figures.
"""

import importlib
from typing import Any

#: each public name and the module it lives in, imported on first use: importing the package (e.g. for
#: its ``texmorph fit`` record, :mod:`.commands`) loads nothing heavy; torch comes with the first name
#: used, scipy and the stereo with the fitting's, gsplat only when a render uses it
_WHERE = {
    "Gaussians": "model",
    "eval_sh": "model",
    "rgb_to_sh": "model",
    "sh_to_rgb": "model",
    "GaussianError": "errors",
    "read_ply": "ply",
    "write_ply": "ply",
    "ply_comments": "ply",
    "render": "rendering",
    "RenderOutput": "rendering",
    "fit": "fitting",
    "FitConfig": "fitting",
    "PRESETS": "fitting",
    "fit_cached": "fitting",
    "fit_endpoints": "fitting",
    "EndpointFits": "fitting",
    "evaluate": "fitting",
    "fit_and_evaluate": "fitting",
    "FitReport": "fitting",
}

__all__ = list(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
