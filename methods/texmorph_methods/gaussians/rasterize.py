"""EWA projection and the fast differentiable CPU rasterizer (plain PyTorch autograd).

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

The fast path enumerates only the pairs inside each Gaussian's footprint (the bounding
box of the ellipse where both conditions can hold), sorts them by (pixel, depth) and
composites with a segmented prefix sum of ``log(1 - alpha)`` in float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from texmorph.errors import TexmorphError

__all__ = ["Projected", "project", "rasterize_fast", "RasterOutput", "LOW_PASS", "ALPHA_MIN", "ALPHA_MAX",
           "T_MIN", "SIGMA_EXTENT", "NEAR_PLANE", "DEFAULT_MAX_PAIRS", "pair_thresholds"]

LOW_PASS = 0.3  # px^2 added to the projected covariance (3DGS / gsplat eps2d)
ALPHA_MIN = 1.0 / 255.0  # pairs with a smaller alpha are skipped
ALPHA_MAX = 0.99  # alpha is clamped to this
T_MIN = 1e-4  # a pixel stops before its transmittance would drop below this
SIGMA_EXTENT = 3.0  # footprint: the 3-sigma ellipse
NEAR_PLANE = 0.01  # Gaussians with camera depth z <= this are culled
SPAN_SLACK = 0.1  # px each side of a row's chord: covers the float32 rounding of the exact d^2 test
DEFAULT_MAX_PAIRS = 40_000_000  # refuse scenes beyond this many (pixel, Gaussian) pairs (~ several GB)


@dataclass(eq=False)
class Projected:
    """Screen-space Gaussians for one camera (all ``[N, ...]``, differentiable)."""

    means2d: torch.Tensor  # [N, 2] pixel coordinates (x right, y down; pixel (i, j) centre at (j+.5, i+.5))
    cov2d: torch.Tensor  # [N, 3] (a, b, c) of [[a, b], [b, c]], low-pass included
    conics: torch.Tensor  # [N, 3] inverse of cov2d, same layout
    depths: torch.Tensor  # [N] camera-space z (OpenCV, > 0 in front)
    valid: torch.Tensor  # [N] bool, z > near and a finite, positive-definite cov2d
    compensation: torch.Tensor  # [N] sqrt(det(cov2d without low-pass) / det(cov2d)) (gsplat "antialiased")


def _check_camera_mats(viewmat: torch.Tensor, K: torch.Tensor) -> None:
    if tuple(viewmat.shape) != (4, 4) or tuple(K.shape) != (3, 3):
        raise TexmorphError(f"project: viewmat must be [4, 4] and K [3, 3], got {list(viewmat.shape)} "
                            f"and {list(K.shape)}")


def project(means: torch.Tensor, covars: torch.Tensor, viewmat: torch.Tensor, K: torch.Tensor,
            width: int, height: int, near: float = NEAR_PLANE, low_pass: float = LOW_PASS) -> Projected:
    """EWA-project world Gaussians: ``means`` ``[N, 3]``, ``covars`` ``[N, 3, 3]``,
    ``viewmat`` ``[4, 4]`` (OpenCV world-to-camera), ``K`` ``[3, 3]``."""
    if means.ndim != 2 or means.shape[1] != 3 or tuple(covars.shape) != (means.shape[0], 3, 3):
        raise TexmorphError(f"project: need means [N, 3] and covars [N, 3, 3], got {list(means.shape)} "
                            f"and {list(covars.shape)}")
    _check_camera_mats(viewmat, K)
    R, t = viewmat[:3, :3], viewmat[:3, 3]
    pc = means @ R.T + t
    cov_c = R @ covars @ R.T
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
    zero = torch.zeros_like(z)
    J = torch.stack([fx / z, zero, -fx * uc / z, zero, fy / z, -fy * vc / z], -1).reshape(-1, 2, 3)
    cov2 = J @ cov_c @ J.transpose(1, 2)
    a = cov2[:, 0, 0] + low_pass
    b = cov2[:, 0, 1]
    c = cov2[:, 1, 1] + low_pass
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
    return torch.clamp(2.0 * torch.log(opacities.clamp_min(1e-30) / ALPHA_MIN), max=SIGMA_EXTENT ** 2)


@dataclass(eq=False)
class RasterOutput:
    rgb: torch.Tensor  # [H, W, D] composited features over the background
    alpha: torch.Tensor  # [H, W] accumulated alpha (1 - final transmittance)
    depth: torch.Tensor  # [H, W] expected depth, sum w z / max(alpha, 1e-10)
    n_pairs: int  # pairs drawn (after all cuts)
    n_candidate_pairs: int  # pairs enumerated in the footprints
    touched: torch.Tensor  # [N] bool, the Gaussian's footprint box meets the image (3DGS: radii > 0)


def _stable_argsort_small(keys: torch.Tensor) -> torch.Tensor:
    """Stable argsort of non-negative int64 ``keys`` ``[P]`` below 2^32: LSD radix sort with
    numpy's 16-bit radix argsort (about 10x faster than a comparison sort here)."""
    k = keys.numpy()
    if k.size == 0:
        return torch.zeros(0, dtype=torch.long)
    top = int(k.max())
    if top >= 2 ** 32:
        return torch.sort(keys, stable=True).indices
    order = np.argsort((k & 0xFFFF).astype(np.uint16), kind="stable")
    if top >= 2 ** 16:
        high = (k[order] >> 16).astype(np.uint16)
        order = order[np.argsort(high, kind="stable")]
    return torch.from_numpy(order)


def _segments(pix: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For sorted keys ``pix`` ``[P]``: (first index, last index) of each element's run."""
    _, counts = torch.unique_consecutive(pix, return_counts=True)
    ends = torch.cumsum(counts, 0)
    return torch.repeat_interleave(ends - counts, counts), torch.repeat_interleave(ends - 1, counts)


class _Composite(torch.autograd.Function):
    """Front-to-back compositing of sorted pairs, with a hand-written backward.

    Inputs: ``params`` ``[N, 6]`` (mx, my, conic a, b, c, opacity), ``feats`` ``[N, F]``;
    per pair (sorted by pixel, then depth): Gaussian ``gi``, pixel ``pix``, pixel centre
    ``pxy`` ``[P, 2]``. Output ``[n_pix, F + 1]``: ``sum w f`` and ``sum w``. The pairs past
    the transmittance cut are dropped here (saved indices refer to the kept ones).
    """

    @staticmethod
    def forward(ctx, params, feats, gi, pix, pxy, n_pix, stats):
        q = params.index_select(0, gi)
        dx, dy = pxy[:, 0] - q[:, 0], pxy[:, 1] - q[:, 1]
        d2 = q[:, 2] * dx * dx + 2.0 * q[:, 3] * dx * dy + q[:, 4] * dy * dy
        e = torch.exp(-0.5 * d2)
        g = q[:, 5] * e
        alpha = g.clamp_max(ALPHA_MAX)
        lg = torch.log1p(-alpha.double())
        cs = torch.cumsum(lg, 0)
        st, _ = _segments(pix)
        keep = (cs - (cs[st] - lg[st])) >= math.log(T_MIN)  # inclusive: T after this pair
        if not bool(keep.all()):
            kk = torch.nonzero(keep).squeeze(1)
            gi, pix, dx, dy, e, g, alpha, lg = (t.index_select(0, kk) for t in (gi, pix, dx, dy, e, g, alpha, lg))
            cs = torch.cumsum(lg, 0)
            st, _ = _segments(pix)
        excl = cs - lg
        T = torch.exp(excl - excl[st]).to(alpha.dtype)
        w = alpha * T
        F = feats.shape[1]
        out = torch.zeros(n_pix, F + 1, dtype=feats.dtype)
        out[:, :F].index_add_(0, pix, feats.index_select(0, gi) * w[:, None])
        out[:, F].index_add_(0, pix, w)
        ctx.save_for_backward(params, feats, gi, pix, dx, dy, e, g, alpha, T, w)
        stats["n_pairs"] = int(gi.shape[0])
        return out

    @staticmethod
    def backward(ctx, grad_out):
        params, feats, gi, pix, dx, dy, e, g, alpha, T, w = ctx.saved_tensors
        F = feats.shape[1]
        G = grad_out.index_select(0, pix)  # [P, F + 1]
        grad_feats = torch.zeros_like(feats).index_add_(0, gi, G[:, :F] * w[:, None])
        v = (G[:, :F] * feats.index_select(0, gi)).sum(1) + G[:, F]  # dL/dw per pair
        cwv = torch.cumsum((w * v).double(), 0)
        _, last = _segments(pix)
        behind = (cwv[last] - cwv).to(w.dtype)  # sum of w v over the later pairs of the pixel
        d_alpha = T * v - behind / (1.0 - alpha)
        d_g = torch.where(g < ALPHA_MAX, d_alpha, torch.zeros_like(d_alpha))
        d_d2 = -0.5 * d_g * g
        q = params.index_select(0, gi)
        grads = torch.stack([
            -2.0 * d_d2 * (q[:, 2] * dx + q[:, 3] * dy),
            -2.0 * d_d2 * (q[:, 3] * dx + q[:, 4] * dy),
            d_d2 * dx * dx, 2.0 * d_d2 * dx * dy, d_d2 * dy * dy,
            d_g * e], 1)
        grad_params = torch.zeros_like(params).index_add_(0, gi, grads)
        return grad_params, grad_feats, None, None, None, None, None


def _check_raster_inputs(proj: Projected, colors: torch.Tensor, opacities: torch.Tensor,
                         background: torch.Tensor, width: int, height: int) -> int:
    n = proj.means2d.shape[0]
    if colors.ndim != 2 or colors.shape[0] != n or tuple(opacities.shape) != (n,) or \
            tuple(background.shape) != (colors.shape[1],):
        raise TexmorphError(
            f"rasterize: need colors [N, D], opacities [N], background [D] for N = {n} projected Gaussians; "
            f"got colors {list(colors.shape)}, opacities {list(opacities.shape)}, background "
            f"{list(background.shape)}")
    if int(width) <= 0 or int(height) <= 0:
        raise TexmorphError(f"rasterize: image size must be positive, got {width}x{height}")
    return n


def rasterize_fast(proj: Projected, colors: torch.Tensor, opacities: torch.Tensor, background: torch.Tensor,
                   width: int, height: int, max_pairs: int = DEFAULT_MAX_PAIRS) -> RasterOutput:
    """Composite projected Gaussians: ``colors`` ``[N, D]``, ``opacities`` ``[N]`` (in (0, 1)),
    ``background`` ``[D]``. Differentiable in everything but the (discrete) pair selection."""
    _check_raster_inputs(proj, colors, opacities, background, width, height)
    W, H = int(width), int(height)
    dt = colors.dtype
    D = colors.shape[1]
    with torch.no_grad():
        # 1. candidate Gaussians, in depth order, and their footprint boxes
        thr = pair_thresholds(opacities.detach())
        idx = torch.nonzero(proj.valid & (thr > 0)).squeeze(1)
        idx = idx[torch.argsort(proj.depths.detach()[idx], stable=True)]
        m2 = proj.means2d.detach()[idx]
        cv = proj.cov2d.detach()[idx]
        k = torch.sqrt(thr[idx])
        ex, ey = k * torch.sqrt(cv[:, 0]), k * torch.sqrt(cv[:, 2])
        lim = float(4 * max(W, H) + 16)  # far-away centres: clamped for the box only (a superset)
        mx, my = m2[:, 0].clamp(-lim, lim), m2[:, 1].clamp(-lim, lim)
        x0 = torch.ceil(mx - ex - 0.5).clamp(0, W).long()
        x1 = torch.floor(mx + ex - 0.5).clamp(-1, W - 1).long()
        y0 = torch.ceil(my - ey - 0.5).clamp(0, H).long()
        y1 = torch.floor(my + ey - 0.5).clamp(-1, H - 1).long()
        nx, ny = (x1 - x0 + 1).clamp_min(0), (y1 - y0 + 1).clamp_min(0)
        ny = torch.where(nx > 0, ny, torch.zeros_like(ny))
        counts = nx * ny  # the footprint box (3DGS's touched test)
        con = proj.conics.detach()[idx]
        # 2. enumerate the pairs, row by row: (Gaussian rank r = depth order, row), then the
        # columns of that row's chord of the ellipse d^2 <= thr (widened by SPAN_SLACK px,
        # so a superset of the pairs the exact test below keeps). An elongated, tilted
        # footprint fills a small part of its box; the box would enumerate it all.
        rr = torch.repeat_interleave(ny)  # [R] Gaussian rank per (Gaussian, row)
        row = y0.index_select(0, rr) + (torch.arange(rr.numel()) - (torch.cumsum(ny, 0) - ny).index_select(0, rr))
        q = torch.cat([con, m2, thr[idx][:, None]], 1).double().index_select(0, rr)  # float64: exact chords
        qa, qb, qc = q[:, 0], q[:, 1], q[:, 2]
        dyr = row.double() + 0.5 - q[:, 4]
        disc = (qb * qb - qa * qc) * dyr * dyr + qa * q[:, 5]  # < 0: the row misses the ellipse
        half = torch.sqrt(disc.clamp_min(0)) / qa + SPAN_SLACK
        cen = q[:, 3] - qb * dyr / qa - 0.5
        c0 = torch.maximum(torch.ceil(cen - half).clamp(-1, W).long(), x0.index_select(0, rr))
        c1 = torch.minimum(torch.floor(cen + half).clamp(-1, W).long(), x1.index_select(0, rr))
        ncol = (c1 - c0 + 1).clamp_min(0)
        del q, qa, qb, qc, dyr, disc, half, cen
        n_cand = int(ncol.sum())
        if n_cand > max_pairs:
            raise TexmorphError(
                f"rasterize: {n_cand} (pixel, Gaussian) pairs in the footprints of {len(idx)} Gaussians at "
                f"{W}x{H} exceeds max_pairs={max_pairs}; lower the resolution, shrink the Gaussians "
                f"(scale clamp) or raise max_pairs if memory allows (~200 bytes per pair)")
        seg = torch.repeat_interleave(ncol)  # [n_cand] (Gaussian, row) index per pair
        col = c0.index_select(0, seg) + (torch.arange(n_cand) - (torch.cumsum(ncol, 0) - ncol).index_select(0, seg))
        row = row.index_select(0, seg)
        r = rr.index_select(0, seg)
        del seg, rr, c0, c1, ncol
        fl = torch.cat([m2, con, thr[idx][:, None]], 1).index_select(0, r)
        px, py = col.to(dt) + 0.5, row.to(dt) + 0.5
        dx, dy = px - fl[:, 0], py - fl[:, 1]  # unclamped means: exact d^2
        d2 = fl[:, 2] * dx * dx + 2.0 * fl[:, 3] * dx * dy + fl[:, 4] * dy * dy
        kept = torch.nonzero(d2 <= fl[:, 5]).squeeze(1)
        del fl, dx, dy, d2
        # 3. sort by (pixel, depth): pairs come in depth order, so a stable sort by pixel
        pix = (row * W + col).index_select(0, kept)
        order = _stable_argsort_small(pix)
        pix = pix.index_select(0, order)
        sel = kept.index_select(0, order)
        pxy = torch.stack([px, py], 1).index_select(0, sel)
        gi = idx.index_select(0, r.index_select(0, sel))
        del r, px, py, col, row, kept, order, sel
    # 4. the differentiable compositing (transmittance cut inside)
    params = torch.cat([proj.means2d, proj.conics, opacities[:, None]], 1)
    feats = torch.cat([colors, proj.depths[:, None].to(dt)], 1)
    stats: dict = {}
    acc = _Composite.apply(params, feats, gi, pix, pxy, H * W, stats)
    acc_alpha = acc[:, D + 1]
    rgb = acc[:, :D] + (1.0 - acc_alpha)[:, None] * background[None, :].to(dt)
    depth = acc[:, D] / acc_alpha.clamp_min(1e-10)
    touched = torch.zeros(proj.means2d.shape[0], dtype=torch.bool)
    touched[idx[counts > 0]] = True
    return RasterOutput(rgb.reshape(H, W, D), acc_alpha.reshape(H, W), depth.reshape(H, W), stats["n_pairs"],
                        n_cand, touched)
