"""The EWA projection of :func:`.rasterize.project` as one compiled pass per Gaussian, with a
hand-written backward (what gsplat's ``fully_fused_projection`` is to its PyTorch twin).

``project_fused(means, quats, scales, viewmat, K, width, height)`` returns the same
:class:`.rasterize.Projected` as ``project(means, None, viewmat, K, width, height,
factors=(quat_to_rotmat(quats), scales))``: the same formulas (the rows of ``J W R diag(s)``,
the low-pass, the conic, the compensation, the culling), evaluated in float64 per Gaussian
instead of as some forty float32 tensor operations, and one pass back instead of their
autograd graph. The two agree to float32 rounding in values and gradients (tested, with
:func:`torch.autograd.gradcheck` on the fused pass in float64); what :func:`.frontend.render`
uses on the CPU back end. ``cov2d`` and ``valid`` carry no gradient.
"""

from __future__ import annotations

import numba
import numpy as np
import torch

from ..errors import GaussianError

__all__ = ["project_fused"]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _rotmat(q0, q1, q2, q3):  # pragma: no cover - compiled
    """The rotation of quaternion (w, x, y, z) after normalising it, as 9 values (row major),
    and the normalised quaternion and the norm used."""
    n = max(np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3), 1e-12)
    w, x, y, z = q0 / n, q1 / n, q2 / n, q3 / n
    return (
        (
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ),
        (w, x, y, z),
        n,
    )


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _project_one(n, means, quats, scales, V, cam, near, low_pass, ju, jv, pu, pv):  # pragma: no cover - compiled
    """Gaussian ``n``'s forward quantities, one expression for the forward and the backward
    (which recomputes them): its camera point ``(tx, ty, tz)``, ``ok0`` (in front of the near
    plane), the ``z`` divided by, ``u = x/z``, ``v = y/z`` and their clamped ``uc``, ``vc``;
    the rotation ``Rq``, the normalised quaternion and its norm; the rows ``ju``, ``jv`` of
    J W and ``pu``, ``pv`` of J W R (written into the given arrays, each ``[3]``); the 2D
    covariance ``(a, b, c)`` with the low-pass, ``det`` (1 where not ``ok``), ``ok`` and the
    determinant without the low-pass."""
    fx, fy, lxn, lxp, lyn, lyp = cam[0], cam[1], cam[4], cam[5], cam[6], cam[7]
    m0, m1, m2 = means[n, 0], means[n, 1], means[n, 2]
    tx = V[0, 0] * m0 + V[0, 1] * m1 + V[0, 2] * m2 + V[0, 3]
    ty = V[1, 0] * m0 + V[1, 1] * m1 + V[1, 2] * m2 + V[1, 3]
    tz = V[2, 0] * m0 + V[2, 1] * m1 + V[2, 2] * m2 + V[2, 3]
    ok0 = tz > near
    z = tz if ok0 else 1.0
    u, v = tx / z, ty / z
    uc, vc = min(max(u, -lxn), lxp), min(max(v, -lyn), lyp)
    Rq, qh, qn = _rotmat(quats[n, 0], quats[n, 1], quats[n, 2], quats[n, 3])
    for i in range(3):
        ju[i] = fx / z * V[0, i] - fx * uc / z * V[2, i]
        jv[i] = fy / z * V[1, i] - fy * vc / z * V[2, i]
    a = b = c = 0.0
    for k in range(3):  # column k of J W R diag(s)
        pu[k] = ju[0] * Rq[k] + ju[1] * Rq[3 + k] + ju[2] * Rq[6 + k]
        pv[k] = jv[0] * Rq[k] + jv[1] * Rq[3 + k] + jv[2] * Rq[6 + k]
        mu, mv = pu[k] * scales[n, k], pv[k] * scales[n, k]
        a += mu * mu
        b += mu * mv
        c += mv * mv
    a += low_pass
    c += low_pass
    det = a * c - b * b
    ok = ok0 and det > 0.0 and np.isfinite(det)
    if not ok:
        det = 1.0
    det_raw = (a - low_pass) * (c - low_pass) - b * b
    return tx, ty, tz, ok0, z, u, v, uc, vc, Rq, qh, qn, a, b, c, det, ok, det_raw


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _forward(means, quats, scales, V, cam, near, low_pass, out, valid):  # pragma: no cover - compiled
    """``out`` ``[N, 10]``: means2d (2), conic (3), depth, compensation, cov2d (3);
    ``valid`` ``[N]``. ``V`` the [4, 4] world-to-camera, ``cam`` (fx, fy, cx, cy, the four
    clamp limits of x/z and y/z)."""
    fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
    ju, jv, pu, pv = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for n in range(means.shape[0]):
        _, _, tz, _, _, u, v, _, _, _, _, _, a, b, c, det, ok, det_raw = _project_one(
            n, means, quats, scales, V, cam, near, low_pass, ju, jv, pu, pv
        )
        out[n, 0] = fx * u + cx
        out[n, 1] = fy * v + cy
        out[n, 2] = c / det
        out[n, 3] = -b / det
        out[n, 4] = a / det
        out[n, 5] = tz
        out[n, 6] = np.sqrt(min(max(det_raw / det, 1e-20), 1.0))
        out[n, 7] = a
        out[n, 8] = b
        out[n, 9] = c
        valid[n] = ok


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _grad_cov2d(gc0, gc1, gc2, g_comp, a, b, c, det, ok, det_raw, low_pass):  # pragma: no cover - compiled
    """dL/d(a, b, c) of the 2D covariance (low-pass included) from dL/d conic ``(gc0, gc1, gc2)``
    and dL/d compensation ``g_comp``: conic = (c, -b, a) / det, compensation =
    sqrt(clamp(det_raw / det, 1e-20, 1)), det = a c - b^2 where ``ok`` (else the constant 1)."""
    ga = gc2 / det
    gb = -gc1 / det
    gc = gc0 / det
    g_det = -(gc0 * c - gc1 * b + gc2 * a) / (det * det)
    r = det_raw / det
    if 1e-20 <= r <= 1.0:
        gr = g_comp * 0.5 / np.sqrt(r)
        g_raw = gr / det
        g_det -= gr * det_raw / (det * det)
        ga += g_raw * (c - low_pass)
        gc += g_raw * (a - low_pass)
        gb -= 2.0 * b * g_raw
    if ok:
        ga += g_det * c
        gc += g_det * a
        gb -= 2.0 * b * g_det
    return ga, gb, gc


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _grad_quat(qh, qn, gR, g_q):  # pragma: no cover - compiled
    """dL/d quaternion into ``g_q`` ``[4]`` from dL/d R (``gR``, 9 values, row major), R that of the
    normalised quaternion ``qh`` (w, x, y, z) of norm ``qn``."""
    w, x, y, zq = qh
    G00, G01, G02, G10, G11, G12, G20, G21, G22 = gR[0], gR[1], gR[2], gR[3], gR[4], gR[5], gR[6], gR[7], gR[8]
    gw = 2.0 * (-zq * G01 + y * G02 + zq * G10 - x * G12 - y * G20 + x * G21)
    gx = 2.0 * (y * G01 + zq * G02 + y * G10 - 2.0 * x * G11 - w * G12 + zq * G20 + w * G21 - 2.0 * x * G22)
    gy = 2.0 * (-2.0 * y * G00 + x * G01 + w * G02 + x * G10 + zq * G12 - w * G20 + zq * G21 - 2.0 * y * G22)
    gzq = 2.0 * (-2.0 * zq * G00 - w * G01 + x * G02 + w * G10 - 2.0 * zq * G11 + y * G12 + x * G20 + y * G21)
    if qn > 1e-12:  # q / |q|: remove the radial part
        dot = w * gw + x * gx + y * gy + zq * gzq
        g_q[0] = (gw - w * dot) / qn
        g_q[1] = (gx - x * dot) / qn
        g_q[2] = (gy - y * dot) / qn
        g_q[3] = (gzq - zq * dot) / qn
    else:
        g_q[0] = gw / qn
        g_q[1] = gx / qn
        g_q[2] = gy / qn
        g_q[3] = gzq / qn


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _backward(
    means, quats, scales, V, cam, near, low_pass, g_out, g_means, g_quats, g_scales
):  # pragma: no cover - compiled
    """dL/d(means, quats, scales) from ``g_out`` ``[N, 7]`` (dL/d means2d, conic, depth,
    compensation), recomputing the forward's intermediates per Gaussian."""
    fx, fy, lxn, lxp, lyn, lyp = cam[0], cam[1], cam[4], cam[5], cam[6], cam[7]
    ju, jv, pu, pv = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    gju = np.empty(3)
    gjv = np.empty(3)
    gR = np.empty(9)
    for n in range(means.shape[0]):
        tx, ty, _, ok0, z, u, v, uc, vc, Rq, qh, qn, a, b, c, det, ok, det_raw = _project_one(
            n, means, quats, scales, V, cam, near, low_pass, ju, jv, pu, pv
        )
        g_conic = (g_out[n, 2], g_out[n, 3], g_out[n, 4])
        ga, gb, gc = _grad_cov2d(g_conic[0], g_conic[1], g_conic[2], g_out[n, 6], a, b, c, det, ok, det_raw, low_pass)
        # a = |mu|^2 + lp, b = mu.mv, c = |mv|^2 + lp with mu = (R^T ju) * s, mv = (R^T jv) * s
        for i in range(3):
            gju[i] = 0.0
            gjv[i] = 0.0
        for k in range(3):
            s = scales[n, k]
            mu, mv = pu[k] * s, pv[k] * s
            gmu = 2.0 * ga * mu + gb * mv
            gmv = gb * mu + 2.0 * gc * mv
            g_scales[n, k] = gmu * pu[k] + gmv * pv[k]
            gpu, gpv = gmu * s, gmv * s
            for i in range(3):
                gR[3 * i + k] = ju[i] * gpu + jv[i] * gpv
                gju[i] += Rq[3 * i + k] * gpu
                gjv[i] += Rq[3 * i + k] * gpv
        # ju = fx/z W0 - fx uc/z W2, jv = fy/z W1 - fy vc/z W2
        gz = 0.0
        guc = 0.0
        gvc = 0.0
        for i in range(3):
            gz += gju[i] * (-fx / (z * z) * V[0, i] + fx * uc / (z * z) * V[2, i])
            gz += gjv[i] * (-fy / (z * z) * V[1, i] + fy * vc / (z * z) * V[2, i])
            guc -= fx / z * V[2, i] * gju[i]
            gvc -= fy / z * V[2, i] * gjv[i]
        gu = fx * g_out[n, 0] + (guc if -lxn < u < lxp else 0.0)
        gv = fy * g_out[n, 1] + (gvc if -lyn < v < lyp else 0.0)
        gtx = gu / z
        gty = gv / z
        gz -= (gu * tx + gv * ty) / (z * z)
        gtz = g_out[n, 5] + (gz if ok0 else 0.0)
        for i in range(3):
            g_means[n, i] = V[0, i] * gtx + V[1, i] * gty + V[2, i] * gtz
        _grad_quat(qh, qn, gR, g_quats[n])


def _camera_consts(viewmat: torch.Tensor, K: torch.Tensor, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(the [4, 4] world-to-camera, (fx, fy, cx, cy, the x/z and y/z clamp limits)) in float64,
    the limits as :func:`.rasterize.project` sets them (1.3x the field of view)."""
    V = viewmat.detach().double().cpu().numpy()
    Kd = K.detach().double().cpu().numpy()
    fx, fy, cx, cy = Kd[0, 0], Kd[1, 1], Kd[0, 2], Kd[1, 2]
    tan_fovx, tan_fovy = 0.5 * width / fx, 0.5 * height / fy
    cam = np.array(
        [
            fx,
            fy,
            cx,
            cy,
            cx / fx + 0.3 * tan_fovx,
            (width - cx) / fx + 0.3 * tan_fovx,
            cy / fy + 0.3 * tan_fovy,
            (height - cy) / fy + 0.3 * tan_fovy,
        ]
    )
    return np.ascontiguousarray(V), cam


class _ProjectFused(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means, quats, scales, V, cam, near, low_pass):
        m = means.detach().double().numpy()
        q = quats.detach().double().numpy()
        s = scales.detach().double().numpy()
        out = np.empty((m.shape[0], 10))
        valid = np.empty(m.shape[0], np.bool_)
        _forward(m, q, s, V, cam, near, low_pass, out, valid)
        ctx.inputs = (m, q, s, V, cam, near, low_pass)
        ctx.dtype = means.dtype
        o = torch.from_numpy(out).to(means.dtype)
        cov2d = o[:, 7:10].contiguous()
        valid_t = torch.from_numpy(valid)
        ctx.mark_non_differentiable(cov2d, valid_t)
        return (
            o[:, 0:2].contiguous(),
            o[:, 2:5].contiguous(),
            o[:, 5].contiguous(),
            o[:, 6].contiguous(),
            cov2d,
            valid_t,
        )

    @staticmethod
    def backward(ctx, g_m2d, g_conic, g_depth, g_comp, _g_cov, _g_valid):
        m, q, s, V, cam, near, low_pass = ctx.inputs
        n = m.shape[0]
        g = np.zeros((n, 7))
        for cols, t in ((slice(0, 2), g_m2d), (slice(2, 5), g_conic), (5, g_depth), (6, g_comp)):
            if t is not None:
                g[:, cols] = t.detach().double().numpy()
        gm, gq, gs = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3))
        _backward(m, q, s, V, cam, near, low_pass, g, gm, gq, gs)
        dt = ctx.dtype
        return (
            torch.from_numpy(gm).to(dt),
            torch.from_numpy(gq).to(dt),
            torch.from_numpy(gs).to(dt),
            None,
            None,
            None,
            None,
        )


def project_fused(
    means: torch.Tensor,
    quats: torch.Tensor,
    scales: torch.Tensor,
    viewmat: torch.Tensor,
    K: torch.Tensor,
    width: int,
    height: int,
    near: float | None = None,
    low_pass: float | None = None,
):
    """:func:`.rasterize.project` with ``factors=(quat_to_rotmat(quats), scales)``, fused
    (CPU tensors): ``means`` ``[N, 3]``, ``quats`` ``[N, 4]`` (wxyz, any non-zero length),
    ``scales`` ``[N, 3]``, ``viewmat`` ``[4, 4]`` (OpenCV world-to-camera), ``K`` ``[3, 3]``.

    >>> from texmorph_gaussians import Gaussians
    >>> from texmorph_gaussians.rendering import camera_tensors
    >>> from texmorph.types import Camera
    >>> g = Gaussians.random(50, seed=0)
    >>> cam = Camera.look_at([2.7, 0, 0], width=32, height=24, fov_x_deg=45)
    >>> p = project_fused(g.means, g.quats, g.scales, *camera_tensors(cam), 32, 24)
    >>> tuple(p.means2d.shape), tuple(p.conics.shape), int(p.valid.sum())
    ((50, 2), (50, 3), 50)
    """
    from .rasterize import LOW_PASS, NEAR_PLANE, Projected, check_camera_mats

    n = means.shape[0] if means.ndim == 2 else -1
    if means.ndim != 2 or means.shape[1] != 3 or tuple(quats.shape) != (n, 4) or tuple(scales.shape) != (n, 3):
        raise GaussianError(
            f"project_fused: need means [N, 3], quats [N, 4] and scales [N, 3], got "
            f"{list(means.shape)}, {list(quats.shape)} and {list(scales.shape)}"
        )
    if means.device.type != "cpu":
        raise GaussianError(f"project_fused runs on the CPU; the Gaussians are on {means.device}")
    check_camera_mats(viewmat, K)
    V, cam = _camera_consts(viewmat, K, int(width), int(height))
    m2d, conics, depths, comp, cov2d, valid = _ProjectFused.apply(
        means,
        quats,
        scales,
        V,
        cam,
        float(NEAR_PLANE if near is None else near),
        float(LOW_PASS if low_pass is None else low_pass),
    )
    return Projected(m2d, cov2d, conics, depths, valid, comp)
