"""``render(gaussians, camera)``: one interface, two back ends.

* ``"gsplat"``: ``gsplat.rasterization`` on CUDA (imported only when used; chosen by
  ``backend="auto"`` when ``torch.cuda.is_available()`` and gsplat imports);
* ``"cpu"``: our differentiable rasterizer (:func:`.rasterize.rasterize_fast`);
* ``"reference"``: the dense twin (:func:`.reference.rasterize_reference`), tiny scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from texmorph.types import Camera

from ..errors import GaussianError
from ..model import Gaussians, covariance_3d, eval_sh, num_sh_bases, quat_to_rotmat
from .rasterize import DEFAULT_MAX_PAIRS, LOW_PASS, NEAR_PLANE, Projected, project, rasterize_fast

__all__ = [
    "RenderOutput",
    "render",
    "render_rgba",
    "camera_tensors",
    "gaussian_colors",
    "BACKENDS",
    "RASTERIZE_MODES",
    "resolve_backend",
]

BACKENDS = ("auto", "cpu", "reference", "gsplat")
RASTERIZE_MODES = ("classic", "antialiased")  # gsplat's names; see docs/gaussians.md


@dataclass(eq=False)
class RenderOutput:
    rgb: torch.Tensor  # [H, W, 3] colour composited over the background (sRGB, as trained)
    alpha: torch.Tensor  # [H, W] accumulated alpha
    depth: torch.Tensor  # [H, W] expected camera z-depth (sum w z / alpha; meaningless where alpha ~ 0)
    means2d: torch.Tensor  # [N, 2] projected centres (pixels; gsplat: [1, N, 2]); .retain_grad() before backward
    visible: torch.Tensor  # [N] bool, in front of the camera with a footprint on the image (radii > 0)
    n_pairs: int  # (pixel, Gaussian) pairs drawn (-1 where the back end does not say)
    backend: str  # "cpu", "reference" or "gsplat"


def camera_tensors(
    camera: Camera, dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"
) -> tuple[torch.Tensor, torch.Tensor]:
    """(viewmat ``[4, 4]`` OpenCV world-to-camera, K ``[3, 3]``) as tensors."""
    return (
        torch.as_tensor(camera.opencv_w2c(), dtype=dtype, device=device),
        torch.as_tensor(camera.K, dtype=dtype, device=device),
    )


def gaussian_colors(g: Gaussians, camera: Camera, sh_degree: int) -> torch.Tensor:
    """RGB ``[N, 3]`` seen from ``camera``: ``max(SH(dir) + 0.5, 0)``, dir = unit(mean - camera centre)."""
    campos = torch.as_tensor(camera.position, dtype=g.dtype, device=g.device)
    dirs = g.means - campos
    dirs = dirs / dirs.norm(dim=1, keepdim=True).clamp_min(1e-12)
    return torch.clamp_min(eval_sh(sh_degree, g.sh, dirs) + 0.5, 0.0)


def _gsplat_available() -> bool:
    if not torch.cuda.is_available():
        return False
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise GaussianError(f"Unknown render backend {backend!r}. Available: {', '.join(BACKENDS)}")
    if backend == "auto":
        return "gsplat" if _gsplat_available() else "cpu"
    return backend


def _background(background: Sequence[float] | torch.Tensor, dtype, device) -> torch.Tensor:
    bg = torch.as_tensor(background, dtype=dtype, device=device).reshape(-1)
    if bg.shape != (3,):
        raise GaussianError(f"background must be 3 values (RGB), got shape {list(bg.shape)}")
    return bg


def render(
    gaussians: Gaussians,
    camera: Camera,
    background: Sequence[float] | torch.Tensor = (1.0, 1.0, 1.0),
    sh_degree: int | None = None,
    backend: str = "auto",
    max_pairs: int = DEFAULT_MAX_PAIRS,
    rasterize_mode: str = "antialiased",
) -> RenderOutput:
    """Render ``gaussians`` from ``camera`` (differentiable).

    ``sh_degree`` (default: all stored) uses the first ``(sh_degree + 1)^2`` coefficients.
    ``rasterize_mode`` as gsplat's: ``"antialiased"`` (Mip-Splatting's 2D filter: each
    opacity is also scaled by ``Projected.compensation``, so a footprint thinner than a
    pixel keeps its weight instead of growing; what every fitting preset trains with) or
    ``"classic"`` (3DGS: the 0.3 px low-pass widens a footprint at full opacity; use it for
    splats trained by the original 3DGS code).

    >>> from texmorph.types import Camera
    >>> g = Gaussians.random(200, seed=0)
    >>> out = render(g, Camera.look_at([2.7, 0, 0], width=32, height=24, fov_x_deg=45), backend="cpu")
    >>> tuple(out.rgb.shape), tuple(out.alpha.shape), tuple(out.depth.shape)
    ((24, 32, 3), (24, 32), (24, 32))
    """
    deg = gaussians.sh_degree if sh_degree is None else int(sh_degree)
    if deg > gaussians.sh_degree or deg < 0:
        raise GaussianError(
            f"render: sh_degree={deg} but the Gaussians store degree {gaussians.sh_degree} "
            f"(use 0..{gaussians.sh_degree})"
        )
    if rasterize_mode not in RASTERIZE_MODES:
        raise GaussianError(f"Unknown rasterize_mode {rasterize_mode!r}. Available: {', '.join(RASTERIZE_MODES)}")
    be = resolve_backend(backend)
    bg = _background(background, gaussians.dtype, gaussians.device)
    if be == "gsplat":
        return _render_gsplat(gaussians, camera, bg, deg, rasterize_mode)
    if gaussians.device.type != "cpu":
        raise GaussianError(f"the {be!r} back end runs on the CPU; the Gaussians are on {gaussians.device}")
    viewmat, K = camera_tensors(camera, gaussians.dtype)
    if be == "cpu":  # the compiled projection; the reference back end keeps the PyTorch twin
        from .fused import project_fused

        proj = project_fused(
            gaussians.means, gaussians.quats, gaussians.scales, viewmat, K, camera.width, camera.height
        )
    else:
        proj = project(
            gaussians.means,
            None,
            viewmat,
            K,
            camera.width,
            camera.height,
            factors=(quat_to_rotmat(gaussians.quats), gaussians.scales),
        )
    colors = gaussian_colors(gaussians, camera, deg)
    opac = gaussians.opacities
    if rasterize_mode == "antialiased":
        opac = opac * proj.compensation
    if be == "cpu":
        out = rasterize_fast(proj, colors, opac, bg, camera.width, camera.height, max_pairs=max_pairs)
    else:
        from .reference import rasterize_reference

        out = rasterize_reference(proj, colors, opac, bg, camera.width, camera.height)
    return RenderOutput(out.rgb, out.alpha, out.depth, proj.means2d, out.touched, out.n_pairs, be)


@torch.no_grad()
def render_rgba(gaussians: Gaussians, camera: Camera, device: str = "cpu") -> np.ndarray:
    """What a method returns for a frame: ``[H, W, 4]`` float32, straight-alpha RGB in [0, 1]
    (premultiplied colour divided by coverage where it exceeds 1e-6, else 0) and the
    coverage as alpha; rendered over black on ``device`` ("cpu" or "cuda")."""
    g = gaussians.to("cuda") if device == "cuda" else gaussians
    out = render(g, camera, background=(0.0, 0.0, 0.0))
    alpha = out.alpha.clamp(0, 1).cpu().numpy()
    prem = out.rgb.clamp(0, 1).cpu().numpy()
    rgb = np.divide(prem, alpha[..., None], out=np.zeros_like(prem), where=alpha[..., None] > 1e-6)
    return np.concatenate([np.clip(rgb, 0, 1), alpha[..., None]], -1).astype(np.float32)


def project_gaussians(gaussians: Gaussians, camera: Camera) -> Projected:
    """Our EWA projection of ``gaussians`` for ``camera`` (for tests and tools)."""
    viewmat, K = camera_tensors(camera, gaussians.dtype, gaussians.device)
    return project(
        gaussians.means, covariance_3d(gaussians.quats, gaussians.scales), viewmat, K, camera.width, camera.height
    )


def _render_gsplat(g: Gaussians, camera: Camera, bg: torch.Tensor, deg: int, mode: str) -> RenderOutput:
    """gsplat >= 1.0 ``rasterization`` (untested here: no CUDA on the development machine)."""
    import gsplat

    dev = g.device
    if dev.type != "cuda":
        raise GaussianError(f"the gsplat back end needs the Gaussians on a CUDA device, got {dev} (use g.to('cuda'))")
    viewmat, K = camera_tensors(camera, torch.float32, dev)
    k = num_sh_bases(deg)
    colors, alphas, meta = gsplat.rasterization(
        means=g.means,
        quats=g.quats,
        scales=g.scales,
        opacities=g.opacities,
        colors=g.sh[:, :k],
        viewmats=viewmat[None],
        Ks=K[None],
        width=camera.width,
        height=camera.height,
        near_plane=NEAR_PLANE,
        eps2d=LOW_PASS,
        sh_degree=deg,
        packed=False,
        render_mode="RGB+ED",
        rasterize_mode=mode,
    )
    alpha = alphas[0, ..., 0]
    rgb = colors[0, ..., :3] + (1.0 - alpha)[..., None] * bg  # no `backgrounds=`: D would be 4 here
    depth = colors[0, ..., 3]  # "ED": gsplat already divides by alpha.clamp(min=1e-10)
    means2d = meta["means2d"]  # [1, N, 2]: kept whole, its .grad is what densification reads
    if means2d.requires_grad:
        means2d.retain_grad()
    radii = meta["radii"][0]
    visible = (radii > 0).all(-1) if radii.ndim == 2 else radii > 0
    return RenderOutput(rgb, alpha, depth, means2d, visible, -1, "gsplat")
