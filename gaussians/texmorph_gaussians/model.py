"""The :class:`Gaussians` container, spherical harmonics and the covariance helpers.

Parameters are stored unconstrained, as in 3DGS: ``quats`` (any length, normalised on
use; wxyz), ``log_scales`` (``scale = exp``), ``logit_opacities`` (``opacity = sigmoid``)
and SH coefficients ``sh`` ``[N, (deg + 1)^2, 3]`` whose colour is ``max(SH(dir) + 0.5, 0)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .errors import GaussianError

__all__ = [
    "Gaussians",
    "SH_C0",
    "SH_C1",
    "SH_C2",
    "SH_C3",
    "eval_sh",
    "sh_to_rgb",
    "rgb_to_sh",
    "quat_to_rotmat",
    "covariance_3d",
    "num_sh_bases",
    "sh_degree_from_bases",
]

# The real spherical-harmonics constants of the 3DGS code (utils/sh_utils.py), degrees 0..3.
SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
SH_C3 = (
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
)


def num_sh_bases(degree: int) -> int:
    """Number of SH coefficients per channel for ``degree`` (0..3): ``(degree + 1)^2``."""
    if not 0 <= int(degree) <= 3:
        raise GaussianError(f"SH degree must be 0, 1, 2 or 3, got {degree}")
    return (int(degree) + 1) ** 2


def sh_degree_from_bases(k: int) -> int:
    for d in range(4):
        if (d + 1) ** 2 == k:
            return d
    raise GaussianError(f"sh must have 1, 4, 9 or 16 coefficients per channel (degree 0..3), got {k}")


def rgb_to_sh(rgb: torch.Tensor) -> torch.Tensor:
    """The degree-0 coefficient whose colour is ``rgb``: ``(rgb - 0.5) / C0``."""
    return (rgb - 0.5) / SH_C0


def sh_to_rgb(sh0: torch.Tensor) -> torch.Tensor:
    return sh0 * SH_C0 + 0.5


def eval_sh(degree: int, sh: torch.Tensor, dirs: torch.Tensor) -> torch.Tensor:
    """Evaluate SH ``sh`` ``[N, K, C]`` (``K >= (degree + 1)^2``) in unit directions ``dirs``
    ``[N, 3]``; returns ``[N, C]`` (without the +0.5 offset). Same basis and signs as 3DGS."""
    k_needed = num_sh_bases(degree)
    if sh.ndim != 3 or sh.shape[1] < k_needed or dirs.shape != (sh.shape[0], 3):
        raise GaussianError(
            f"eval_sh: need sh [N, >={k_needed}, C] and dirs [N, 3], got sh "
            f"{list(sh.shape)} and dirs {list(dirs.shape)}"
        )
    x, y, z = (dirs[:, i : i + 1] for i in range(3))
    res = SH_C0 * sh[:, 0]
    if degree >= 1:
        res = res - SH_C1 * y * sh[:, 1] + SH_C1 * z * sh[:, 2] - SH_C1 * x * sh[:, 3]
    if degree >= 2:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        res = (
            res
            + SH_C2[0] * xy * sh[:, 4]
            + SH_C2[1] * yz * sh[:, 5]
            + SH_C2[2] * (2.0 * zz - xx - yy) * sh[:, 6]
            + SH_C2[3] * xz * sh[:, 7]
            + SH_C2[4] * (xx - yy) * sh[:, 8]
        )
        if degree >= 3:
            res = (
                res
                + SH_C3[0] * y * (3.0 * xx - yy) * sh[:, 9]
                + SH_C3[1] * xy * z * sh[:, 10]
                + SH_C3[2] * y * (4.0 * zz - xx - yy) * sh[:, 11]
                + SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy) * sh[:, 12]
                + SH_C3[4] * x * (4.0 * zz - xx - yy) * sh[:, 13]
                + SH_C3[5] * z * (xx - yy) * sh[:, 14]
                + SH_C3[6] * x * (xx - 3.0 * yy) * sh[:, 15]
            )
    return res


def quat_to_rotmat(quats: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``[N, 3, 3]`` from quaternions ``[N, 4]`` (wxyz, any non-zero length)."""
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(-1, 3, 3)


def covariance_3d(quats: torch.Tensor, scales: torch.Tensor) -> torch.Tensor:
    """World covariances ``R S S^T R^T`` ``[N, 3, 3]`` from quats ``[N, 4]`` and scales ``[N, 3]``."""
    m = quat_to_rotmat(quats) * scales[:, None, :]  # R @ diag(s)
    return m @ m.transpose(1, 2)


@dataclass(eq=False)
class Gaussians:
    """A set of 3D Gaussians (unconstrained 3DGS parametrisation).

    >>> g = Gaussians.random(100, sh_degree=1, seed=0)
    >>> g.n, g.sh_degree, tuple(g.sh.shape)
    (100, 1, (100, 4, 3))
    """

    means: torch.Tensor  # [N, 3] world positions
    quats: torch.Tensor  # [N, 4] rotation quaternions, wxyz, normalised on use
    log_scales: torch.Tensor  # [N, 3] log of the standard deviations along the local axes
    logit_opacities: torch.Tensor  # [N] logit of the opacity
    sh: torch.Tensor  # [N, (deg + 1)^2, 3] SH coefficients, channel last

    def __post_init__(self) -> None:
        n = self.means.shape[0] if self.means.ndim == 2 else -1
        expected = {"means": (n, 3), "quats": (n, 4), "log_scales": (n, 3), "logit_opacities": (n,)}
        got = {k: tuple(getattr(self, k).shape) for k in expected}
        if (
            n < 0
            or any(got[k] != v for k, v in expected.items())
            or self.sh.ndim != 3
            or self.sh.shape[0] != n
            or self.sh.shape[2] != 3
        ):
            raise GaussianError(
                "Gaussians: inconsistent shapes; expected means [N, 3], quats [N, 4], log_scales [N, 3], "
                "logit_opacities [N], sh [N, K, 3]; got "
                + ", ".join(f"{k} {list(v)}" for k, v in got.items())
                + f", sh {list(self.sh.shape)}"
            )
        sh_degree_from_bases(self.sh.shape[1])
        dtypes = {t.dtype for t in self.tensors()}
        if len(dtypes) != 1 or not next(iter(dtypes)).is_floating_point:
            raise GaussianError(f"Gaussians: all tensors must share one floating dtype, got {sorted(map(str, dtypes))}")

    # --- views ---------------------------------------------------------------------
    @property
    def n(self) -> int:
        return int(self.means.shape[0])

    def __len__(self) -> int:
        return self.n

    @property
    def sh_degree(self) -> int:
        return sh_degree_from_bases(self.sh.shape[1])

    @property
    def scales(self) -> torch.Tensor:
        return torch.exp(self.log_scales)

    @property
    def opacities(self) -> torch.Tensor:
        return torch.sigmoid(self.logit_opacities)

    @property
    def dtype(self) -> torch.dtype:
        return self.means.dtype

    @property
    def device(self) -> torch.device:
        return self.means.device

    FIELDS = ("means", "quats", "log_scales", "logit_opacities", "sh")

    def tensors(self) -> tuple[torch.Tensor, ...]:
        return tuple(getattr(self, k) for k in self.FIELDS)

    def map(self, fn) -> "Gaussians":
        """A new container with ``fn`` applied to every tensor (``g.map(lambda t: t.double())``)."""
        return Gaussians(*(fn(t) for t in self.tensors()))

    def detach(self) -> "Gaussians":
        return self.map(lambda t: t.detach().clone())

    def to(self, *args, **kwargs) -> "Gaussians":
        return self.map(lambda t: t.to(*args, **kwargs))

    def requires_grad_(self, flag: bool = True) -> "Gaussians":
        for t in self.tensors():
            t.requires_grad_(flag)
        return self

    def index(self, idx: torch.Tensor) -> "Gaussians":
        return self.map(lambda t: t[idx])

    def with_sh_degree(self, degree: int) -> "Gaussians":
        """Truncate or zero-pad the SH coefficients to ``degree``."""
        k = num_sh_bases(degree)
        sh = self.sh[:, :k]
        if sh.shape[1] < k:
            sh = torch.cat([sh, sh.new_zeros(self.n, k - sh.shape[1], 3)], 1)
        return Gaussians(self.means, self.quats, self.log_scales, self.logit_opacities, sh)

    @staticmethod
    def cat(parts: "list[Gaussians]") -> "Gaussians":
        return Gaussians(*(torch.cat([getattr(p, k) for p in parts]) for k in Gaussians.FIELDS))

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {k: getattr(self, k).detach().clone() for k in self.FIELDS}

    @classmethod
    def from_state_dict(cls, d: dict[str, torch.Tensor]) -> "Gaussians":
        missing = [k for k in cls.FIELDS if k not in d]
        if missing:
            raise GaussianError(f"Gaussians state is missing {missing}; has {sorted(d)}")
        return cls(*(d[k] for k in cls.FIELDS))

    # --- constructors --------------------------------------------------------------
    @classmethod
    def from_points(
        cls,
        points: torch.Tensor,
        colors: torch.Tensor,
        scale: float | torch.Tensor,
        opacity: float = 0.1,
        sh_degree: int = 0,
    ) -> "Gaussians":
        """Isotropic Gaussians at ``points`` ``[N, 3]`` with RGB ``colors`` ``[N, 3]`` in [0, 1]."""
        if points.ndim != 2 or points.shape[1] != 3 or colors.shape != points.shape:
            raise GaussianError(
                f"from_points: need points [N, 3] and colors [N, 3], got {list(points.shape)} and {list(colors.shape)}"
            )
        n = points.shape[0]
        dt = points.dtype
        quats = torch.zeros(n, 4, dtype=dt)
        quats[:, 0] = 1
        s = torch.as_tensor(scale, dtype=dt).expand(n)
        log_scales = torch.log(s)[:, None].repeat(1, 3)
        logit = torch.full((n,), math.log(opacity / (1 - opacity)), dtype=dt)
        sh = torch.zeros(n, num_sh_bases(sh_degree), 3, dtype=dt)
        sh[:, 0] = rgb_to_sh(colors.to(dt))
        return cls(points.clone(), quats, log_scales.contiguous(), logit, sh)

    @classmethod
    def random(
        cls,
        n: int,
        sh_degree: int = 0,
        seed: int = 0,
        radius: float = 0.8,
        scale_range: tuple[float, float] = (0.01, 0.06),
        dtype: torch.dtype = torch.float32,
    ) -> "Gaussians":
        """``n`` random anisotropic Gaussians inside a ball of ``radius`` (tests, benchmarks)."""
        g = torch.Generator().manual_seed(int(seed))
        d = torch.randn(n, 3, generator=g, dtype=torch.float64)
        d = d / d.norm(dim=1, keepdim=True)
        r = radius * torch.rand(n, 1, generator=g, dtype=torch.float64) ** (1 / 3)
        lo, hi = math.log(scale_range[0]), math.log(scale_range[1])
        log_scales = lo + (hi - lo) * torch.rand(n, 3, generator=g, dtype=torch.float64)
        quats = torch.randn(n, 4, generator=g, dtype=torch.float64)
        logit = torch.randn(n, generator=g, dtype=torch.float64) * 1.5
        sh = torch.randn(n, num_sh_bases(sh_degree), 3, generator=g, dtype=torch.float64) * 0.3
        sh[:, 0] = rgb_to_sh(torch.rand(n, 3, generator=g, dtype=torch.float64))
        return cls(*(t.to(dtype) for t in (d * r, quats, log_scales, logit, sh)))
