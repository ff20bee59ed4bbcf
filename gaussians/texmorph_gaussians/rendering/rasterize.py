"""EWA projection and the fast differentiable CPU rasterizer (a torch autograd Function over numba kernels).

``project`` is the projection in PyTorch: the twin of :func:`.fused.project_fused`, the
compiled projection that :func:`.frontend.render` uses on the CPU back end (the reference
back end uses ``project``).

Semantics (shared with :mod:`.reference`, the slow dense twin, and documented in
docs/gaussians.md):

* projection: ``Sigma2d = J W Sigma W^T J^T + 0.3 I`` with ``J`` the Jacobian of the
  pinhole projection at the camera-space mean (``x/z`` and ``y/z`` clamped to 1.3x the
  field of view as in 3DGS and gsplat); Gaussians with ``z <= near`` are culled;
* a pair (pixel, Gaussian) contributes iff the pixel centre lies within the 3-sigma
  ellipse (``d^2 <= 9``, Mahalanobis in the 2D covariance) and its
  ``alpha = min(0.99, opacity * exp(-d^2 / 2))`` is at least 1/255;
* pairs are composited front to back in the order of the Gaussians' camera depths;
  a pixel stops at the first pair that would bring its transmittance below 1e-4 (that
  pair is not drawn), as in 3DGS and gsplat;
* ``rgb = sum_i w_i c_i + T bg``, ``alpha = sum_i w_i = 1 - T``,
  ``depth = sum_i w_i z_i / max(alpha, 1e-10)`` with ``w_i = alpha_i prod_{j<i} (1 - alpha_j)``.

The fast path (:mod:`.tiles`, compiled with numba) bins the Gaussians' footprint boxes
(the bounding box of the ellipse where both conditions can hold) into 16 x 16 pixel tiles
in depth order and, per tile, walks them front to back over the pixels of each box: no
pair list and no sort. Its backward recomputes the tile's pairs and walks them back to
front, as 3DGS and gsplat do. All of it in float64, split over :func:`~texmorph_gaussians.threads.kernel_threads`
threads by tile.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import GaussianError
from ..fpstate import flushes_denormals, set_thread_state
from ..threads import kernel_threads

__all__ = [
    "Projected",
    "project",
    "rasterize_fast",
    "RasterOutput",
    "LOW_PASS",
    "ALPHA_MIN",
    "ALPHA_MAX",
    "T_MIN",
    "SIGMA_EXTENT",
    "NEAR_PLANE",
    "DEFAULT_MAX_PAIRS",
    "pair_thresholds",
    "check_camera_mats",
    "check_raster_inputs",
    "run_jobs",
]

LOW_PASS = 0.3  # px^2 added to the projected covariance (3DGS / gsplat eps2d)
ALPHA_MIN = 1.0 / 255.0  # pairs with a smaller alpha are skipped
ALPHA_MAX = 0.99  # alpha is clamped to this
T_MIN = 1e-4  # a pixel stops before its transmittance would drop below this
SIGMA_EXTENT = 3.0  # footprint: the 3-sigma ellipse
NEAR_PLANE = 0.01  # Gaussians with camera depth z <= this are culled
DEFAULT_MAX_PAIRS = 100_000_000  # refuse scenes whose footprint boxes hold more (pixel, Gaussian) pairs


@dataclass(eq=False)
class Projected:
    """Screen-space Gaussians for one camera (all ``[N, ...]``, differentiable)."""

    means2d: torch.Tensor  # [N, 2] pixel coordinates (x right, y down; pixel (i, j) centre at (j+.5, i+.5))
    cov2d: torch.Tensor  # [N, 3] (a, b, c) of [[a, b], [b, c]], low-pass included
    conics: torch.Tensor  # [N, 3] inverse of cov2d, same layout
    depths: torch.Tensor  # [N] camera-space z (OpenCV, > 0 in front)
    valid: torch.Tensor  # [N] bool, z > near and a finite, positive-definite cov2d
    compensation: torch.Tensor  # [N] sqrt(det(cov2d without low-pass) / det(cov2d)) (gsplat "antialiased")


def check_camera_mats(viewmat: torch.Tensor, K: torch.Tensor) -> None:
    if tuple(viewmat.shape) != (4, 4) or tuple(K.shape) != (3, 3):
        raise GaussianError(
            f"project: viewmat must be [4, 4] and K [3, 3], got {list(viewmat.shape)} and {list(K.shape)}"
        )


def project(
    means: torch.Tensor,
    covars: torch.Tensor | None,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    near: float = NEAR_PLANE,
    low_pass: float = LOW_PASS,
    factors: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> Projected:
    """EWA-project world Gaussians: ``means`` ``[N, 3]``, ``covars`` ``[N, 3, 3]``,
    ``viewmat`` ``[4, 4]`` (OpenCV world-to-camera), ``K`` ``[3, 3]``.

    ``factors`` = (rotations ``[N, 3, 3]``, scales ``[N, 3]``) instead of ``covars``: the
    same ``J W Sigma W^T J^T`` from ``Sigma = R diag(s)^2 R^T`` without forming ``Sigma``,
    as the two rows of ``J W R diag(s)`` (elementwise; several times cheaper than the
    batched 3x3 products, forward and backward). What :func:`.frontend.render` uses."""
    n = means.shape[0] if means.ndim == 2 else -1
    if factors is not None:
        rot, sc = factors
        if means.ndim != 2 or means.shape[1] != 3 or tuple(rot.shape) != (n, 3, 3) or tuple(sc.shape) != (n, 3):
            raise GaussianError(
                f"project: need means [N, 3], rotations [N, 3, 3] and scales [N, 3], got "
                f"{list(means.shape)}, {list(rot.shape)} and {list(sc.shape)}"
            )
    elif covars is None or means.ndim != 2 or means.shape[1] != 3 or tuple(covars.shape) != (n, 3, 3):
        raise GaussianError(
            f"project: need means [N, 3] and covars [N, 3, 3], got {list(means.shape)} "
            f"and {None if covars is None else list(covars.shape)}"
        )
    check_camera_mats(viewmat, K)
    R, t = viewmat[:3, :3], viewmat[:3, 3]
    pc = means @ R.T + t
    tx, ty, tz = pc.unbind(-1)
    valid = tz > near
    z = torch.where(valid, tz, torch.ones_like(tz))  # keep culled ones finite (no NaN gradients)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    tan_fovx, tan_fovy = 0.5 * width / fx, 0.5 * height / fy
    lim_x_pos, lim_x_neg = (width - cx) / fx + 0.3 * tan_fovx, cx / fx + 0.3 * tan_fovx
    lim_y_pos, lim_y_neg = (height - cy) / fy + 0.3 * tan_fovy, cy / fy + 0.3 * tan_fovy
    u, v = tx / z, ty / z
    uc = torch.minimum(torch.maximum(u, -lim_x_neg), lim_x_pos)
    vc = torch.minimum(torch.maximum(v, -lim_y_neg), lim_y_pos)
    if factors is None:
        zero = torch.zeros_like(z)
        J = torch.stack([fx / z, zero, -fx * uc / z, zero, fy / z, -fy * vc / z], -1).reshape(-1, 2, 3)
        cov2 = J @ (R @ covars @ R.T) @ J.transpose(1, 2)
        a = cov2[:, 0, 0] + low_pass
        b = cov2[:, 0, 1]
        c = cov2[:, 1, 1] + low_pass
    else:  # the rows of J W (J = [[fx/z, 0, -fx uc/z], [0, fy/z, -fy vc/z]]), then of J W R diag(s)
        ju = (fx / z)[:, None] * R[0] - (fx * uc / z)[:, None] * R[2]  # [N, 3]
        jv = (fy / z)[:, None] * R[1] - (fy * vc / z)[:, None] * R[2]
        mu = (rot * ju[:, :, None]).sum(1) * sc
        mv = (rot * jv[:, :, None]).sum(1) * sc
        a = (mu * mu).sum(-1) + low_pass
        b = (mu * mv).sum(-1)
        c = (mv * mv).sum(-1) + low_pass
    det = a * c - b * b
    valid = valid & (det > 0) & torch.isfinite(det)
    det = torch.where(valid, det, torch.ones_like(det))
    det_raw = (a - low_pass) * (c - low_pass) - b * b
    comp = torch.sqrt(torch.clamp(det_raw / det, min=1e-20, max=1.0))
    conics = torch.stack([c / det, -b / det, a / det], -1)
    means2d = torch.stack([fx * u + cx, fy * v + cy], -1)
    return Projected(means2d, torch.stack([a, b, c], -1), conics, tz, valid, comp)


def pair_thresholds(opacities: torch.Tensor) -> torch.Tensor:
    """Largest ``d^2`` at which a pair can still be drawn: ``min(9, 2 ln(255 o))`` ``[N]``
    (``alpha >= 1/255`` needs ``o exp(-d^2/2) >= 1/255``; <= 0 means never)."""
    return torch.clamp(2.0 * torch.log(opacities.clamp_min(1e-30) / ALPHA_MIN), max=SIGMA_EXTENT**2)


@dataclass(eq=False)
class RasterOutput:
    rgb: torch.Tensor  # [H, W, D] composited features over the background
    alpha: torch.Tensor  # [H, W] accumulated alpha (1 - final transmittance)
    depth: torch.Tensor  # [H, W] expected depth, sum w z / max(alpha, 1e-10)
    n_pairs: int  # pairs drawn (after all cuts)
    n_candidate_pairs: int  # (pixel, Gaussian) pairs in the footprint boxes (what max_pairs bounds)
    touched: torch.Tensor  # [N] bool, the Gaussian's footprint box meets the image (3DGS: radii > 0)


_POOLS: dict = {}  # (process id, thread count) -> ThreadPoolExecutor, made on first use (a fork's own)


def _run_sliced(kernel, tiles_by_cost: np.ndarray, *args) -> None:
    """Run ``kernel(tiles, *args)`` over the tiles, dealt round-robin (costliest first) to
    :func:`~texmorph_gaussians.threads.kernel_threads` Python threads (the kernels release the GIL)."""
    n = max(1, min(kernel_threads(), len(tiles_by_cost)))
    if n == 1:
        kernel(tiles_by_cost, *args)
        return
    pool = _pool(n - 1)
    flush = flushes_denormals()  # the pool's threads compute in the caller's floating-point state (.fpstate)
    futures = [
        pool.submit(_in_state, flush, kernel, np.ascontiguousarray(tiles_by_cost[c::n]), *args) for c in range(1, n)
    ]
    try:
        kernel(np.ascontiguousarray(tiles_by_cost[0::n]), *args)  # the first slice here, while the others run
    finally:
        for f in futures:
            f.result()


def run_jobs(kernel, jobs: list[tuple]) -> None:
    """``kernel(*job)`` for each job, over :func:`~texmorph_gaussians.threads.kernel_threads` Python
    threads (the pool of :func:`_run_sliced`; compiled kernels release the GIL), each job writing its own
    output."""
    n = max(1, min(kernel_threads(), len(jobs)))
    if n == 1:
        for job in jobs:
            kernel(*job)
        return
    flush = flushes_denormals()
    pool = _pool(n)
    for f in [pool.submit(_in_state, flush, kernel, *job) for job in jobs]:
        f.result()


def _pool(n: int):
    """The pool of ``n`` threads of this process (made on first use; a forked child makes its own)."""
    key = (os.getpid(), n)
    if key not in _POOLS:
        from concurrent.futures import ThreadPoolExecutor

        _POOLS[key] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="texmorph-raster")
    return _POOLS[key]


def _in_state(flush_denormal: bool, kernel, *args) -> None:
    """``kernel(*args)`` in a pool thread set to the caller's denormal handling: a thread keeps
    the state of the thread that created it, which may have been another."""
    set_thread_state(flush_denormal)
    kernel(*args)


class _Composite(torch.autograd.Function):
    """Front-to-back compositing over the tiles (:mod:`.tiles`), with a hand-written backward.

    Inputs: ``params`` ``[N, 6]`` (mx, my, conic a, b, c, opacity), ``feats`` ``[N, F]``;
    ``tiling``: the no-grad part (the candidates' ranks in depth order, their thresholds
    and boxes, the tile lists). Output ``[H * W, F + 1]``: ``sum w f`` and ``sum w``.
    """

    @staticmethod
    def forward(ctx, params, feats, tiling, stats):
        from . import tiles as tk

        idx, thr, box, start, entries, tiles, W, H, ntx = tiling
        P = params.detach().index_select(0, idx).double().numpy()
        Fe = feats.detach().index_select(0, idx).double().numpy()
        F = Fe.shape[1]
        out = np.zeros((H * W, F + 1))
        t_final = np.ones(H * W)
        stop = np.zeros(H * W, np.int64)
        drawn = np.zeros(len(start) - 1, np.int64)
        _run_sliced(
            tk.composite_tiles,
            tiles,
            start,
            entries,
            P,
            Fe,
            thr,
            box,
            W,
            H,
            ntx,
            T_MIN,
            ALPHA_MAX,
            out,
            t_final,
            stop,
            drawn,
        )
        stats["n_pairs"] = int(drawn.sum())
        ctx.tiling, ctx.P, ctx.Fe, ctx.t_final, ctx.stop = tiling, P, Fe, t_final, stop
        ctx.shapes = (params.shape, feats.shape, params.dtype, feats.dtype)
        return torch.from_numpy(out).to(feats.dtype)

    @staticmethod
    def backward(ctx, grad_out):
        from . import tiles as tk

        idx, thr, box, start, entries, tiles, W, H, ntx = ctx.tiling
        P, Fe = ctx.P, ctx.Fe
        (n, _), (_, F), pdt, fdt = ctx.shapes
        G = np.ascontiguousarray(grad_out.detach().double().numpy())
        per_entry = np.zeros((len(entries), 6 + F))
        _run_sliced(
            tk.composite_grad_tiles,
            tiles,
            start,
            entries,
            P,
            Fe,
            thr,
            box,
            W,
            H,
            ntx,
            ALPHA_MAX,
            ctx.t_final,
            ctx.stop,
            G,
            per_entry,
        )
        g = torch.from_numpy(tk.reduce_entries(entries, per_entry, len(idx)))
        grad_params = torch.zeros(n, 6, dtype=pdt).index_copy_(0, idx, g[:, :6].to(pdt))
        grad_feats = torch.zeros(n, F, dtype=fdt).index_copy_(0, idx, g[:, 6:].to(fdt))
        return grad_params, grad_feats, None, None


def check_raster_inputs(
    proj: Projected, colors: torch.Tensor, opacities: torch.Tensor, background: torch.Tensor, width: int, height: int
) -> int:
    n = proj.means2d.shape[0]
    if (
        colors.ndim != 2
        or colors.shape[0] != n
        or tuple(opacities.shape) != (n,)
        or tuple(background.shape) != (colors.shape[1],)
    ):
        raise GaussianError(
            f"rasterize: need colors [N, D], opacities [N], background [D] for N = {n} projected Gaussians; "
            f"got colors {list(colors.shape)}, opacities {list(opacities.shape)}, background "
            f"{list(background.shape)}"
        )
    if int(width) <= 0 or int(height) <= 0:
        raise GaussianError(f"rasterize: image size must be positive, got {width}x{height}")
    return n


def rasterize_fast(
    proj: Projected,
    colors: torch.Tensor,
    opacities: torch.Tensor,
    background: torch.Tensor,
    width: int,
    height: int,
    max_pairs: int = DEFAULT_MAX_PAIRS,
) -> RasterOutput:
    """Composite projected Gaussians: ``colors`` ``[N, D]``, ``opacities`` ``[N]`` (in (0, 1)),
    ``background`` ``[D]``. Differentiable in everything but the (discrete) pair selection."""
    check_raster_inputs(proj, colors, opacities, background, width, height)
    W, H = int(width), int(height)
    dt = colors.dtype
    D = colors.shape[1]
    from . import tiles as tk

    with torch.no_grad():
        # 1. candidate Gaussians, in depth order (a stable sort), and their footprint boxes
        thr = pair_thresholds(opacities.detach())
        cand = (proj.valid & (thr > 0)).numpy()
        idx_np = np.flatnonzero(cand)
        idx_np = idx_np[np.argsort(proj.depths.detach().numpy()[idx_np], kind="stable")]
        thr_np = thr.double().numpy()
        box, counts = tk.footprint_boxes(
            idx_np, proj.means2d.detach().double().numpy(), proj.cov2d.detach().double().numpy(), thr_np, W, H
        )
        n_cand = int(counts.sum())
        if n_cand > max_pairs:
            raise GaussianError(
                f"rasterize: {n_cand} (pixel, Gaussian) pairs in the footprints of {len(idx_np)} Gaussians at "
                f"{W}x{H} exceeds max_pairs={max_pairs}; lower the resolution, shrink the Gaussians "
                f"(scale clamp) or raise max_pairs (the time grows with the pairs)"
            )
        # 2. the tile lists (each tile's Gaussians in depth order), costliest tiles first
        ntx, nty = -(-W // tk.TILE), -(-H // tk.TILE)
        start, entries = tk.bin_tiles(box, ntx, nty)
        tiles = np.argsort(-np.diff(start), kind="stable")
        idx = torch.from_numpy(idx_np)
        tiling = (idx, thr_np[idx_np], box, start, entries, tiles, W, H, ntx)
    # 3. the differentiable compositing (transmittance cut inside)
    params = torch.cat([proj.means2d, proj.conics, opacities[:, None]], 1)
    feats = torch.cat([colors, proj.depths[:, None].to(dt)], 1)
    stats: dict = {}
    acc = _Composite.apply(params, feats, tiling, stats)
    acc_alpha = acc[:, D + 1]
    rgb = acc[:, :D] + (1.0 - acc_alpha)[:, None] * background[None, :].to(dt)
    depth = acc[:, D] / acc_alpha.clamp_min(1e-10)
    touched = torch.zeros(proj.means2d.shape[0], dtype=torch.bool)
    touched[torch.from_numpy(idx_np[counts > 0])] = True
    return RasterOutput(
        rgb.reshape(H, W, D), acc_alpha.reshape(H, W), depth.reshape(H, W), stats["n_pairs"], n_cand, touched
    )
