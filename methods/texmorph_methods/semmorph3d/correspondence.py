"""A sharp, near-bijective correspondence and a global rotation search (``semmorph3d-plus``;
not in the paper).

* :func:`sinkhorn_log`: entropic optimal transport in the log domain, ``P = exp((S + f 1^T
  + 1 g^T) / eps)`` with marginals a (rows) and b (columns), by alternating exact updates
  of the potentials f, g (stable for any eps: no exp of the scores is ever formed).
* :func:`sharp_correspondence`: Sinkhorn on the GCN's cosine similarities with eps annealed
  from ``eps_start`` to ``eps_end`` (each stage warm-started from the last), returned as a
  row-stochastic Pi = P / a. Where the paper's row softmax lets many source vertices pick
  the same target vertex (about half the target is nobody's best match), the column
  marginal makes every target vertex receive its share. With ``column_kl = rho > 0`` the
  column marginal is only held by a penalty ``rho KL(P^T 1 | b)`` (unbalanced transport,
  Chizat et al. 2018: the column update damped by ``rho / (rho + eps)``); ``rho -> 0`` is the
  row softmax, ``rho -> inf`` the balanced plan. Objects whose parts differ in size (a
  giraffe's neck, a cow's) need it: a balanced plan must send the surplus of a part elsewhere.
* :func:`rotation_search`: the rotation about the centroids that best superimposes two point
  sets with per-point descriptors (coarse over a fixed grid of rotations, then a few ICP
  steps with descriptor-augmented matches), preferring the smallest angle among near-ties
  (a turn must explain the shapes clearly better than no turn: symmetric objects, aligned pairs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from texmorph.errors import TexmorphError

__all__ = [
    "sinkhorn_log",
    "sharp_correspondence",
    "pi_from_potentials",
    "rotation_search",
    "RotationFit",
    "rotation_angle_deg",
    "pi_stats",
]


def sinkhorn_log(
    scores: torch.Tensor,
    eps: float,
    iterations: int,
    log_a: torch.Tensor | None = None,
    log_b: torch.Tensor | None = None,
    f: torch.Tensor | None = None,
    g: torch.Tensor | None = None,
    column_kl: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Potentials ``(f [n], g [m])`` after ``iterations`` rounds (g then f, so the rows of
    ``P = exp((S + f + g) / eps)`` sum exactly to a). ``scores [n, m]`` (its dtype is kept);
    marginals as logs (default uniform, 1/n and 1/m); ``f``, ``g`` warm starts;
    ``column_kl``: 0 holds the columns to b exactly, ``rho > 0`` by ``rho KL(P^T 1 | b)``."""
    if scores.ndim != 2:
        raise TexmorphError(f"sinkhorn_log: scores must be [n, m], got {list(scores.shape)}")
    if eps <= 0 or iterations < 1 or column_kl < 0:
        raise TexmorphError(
            f"sinkhorn_log: need eps > 0, iterations >= 1 and column_kl >= 0, got {eps}, {iterations}, {column_kl}"
        )
    damp = 1.0 if column_kl == 0 else column_kl / (column_kl + eps)
    n, m = scores.shape
    s = scores
    la = torch.full((n,), -np.log(n), dtype=s.dtype) if log_a is None else log_a.to(s.dtype)
    lb = torch.full((m,), -np.log(m), dtype=s.dtype) if log_b is None else log_b.to(s.dtype)
    f = torch.zeros(n, dtype=s.dtype) if f is None else f.to(s.dtype)
    g = torch.zeros(m, dtype=s.dtype) if g is None else g.to(s.dtype)
    for _ in range(iterations):
        g = damp * eps * (lb - torch.logsumexp((s + f[:, None]) / eps, dim=0))
        f = eps * (la - torch.logsumexp((s + g[None, :]) / eps, dim=1))
    return f, g


def sharp_correspondence(
    fa: torch.Tensor,
    fb: torch.Tensor,
    eps_start: float = 0.05,
    eps_end: float = 0.005,
    stages: int = 6,
    iterations: int = 20,
    column_kl: float = 0.0,
) -> tuple[torch.Tensor, dict[str, Any]]:
    """Row-stochastic ``Pi [n, m]`` from unit descriptors ``fa [n, d]``, ``fb [m, d]`` by annealed
    log-domain Sinkhorn on their cosines (module docstring), uniform marginals, the columns'
    held exactly (``column_kl=0``) or by a KL penalty of that weight; and the potentials that
    rebuild it (:func:`pi_from_potentials`)."""
    with torch.no_grad():
        s = fa.float() @ fb.float().T  # float32: logsumexp keeps it exact enough, at half the cost of float64
        f = g = None
        for eps in np.geomspace(eps_start, eps_end, max(1, stages)):
            f, g = sinkhorn_log(s, float(eps), iterations, f=f, g=g, column_kl=column_kl)
        pot = {"f": f, "g": g, "eps": float(eps_end)}
        return pi_from_potentials(fa, fb, pot), pot


def pi_from_potentials(fa: torch.Tensor, fb: torch.Tensor, potentials: dict[str, Any]) -> torch.Tensor:
    """``Pi = n exp((cos + f + g) / eps)`` with the rows renormalised (exact to rounding already)."""
    with torch.no_grad():
        s = fa.float() @ fb.float().T
        log_p = (s + potentials["f"][:, None] + potentials["g"][None, :]) / potentials["eps"]
        return torch.softmax(log_p, dim=1)


def pi_stats(pi: torch.Tensor) -> dict[str, float]:
    """Sharpness of a row-stochastic Pi: mean row entropy (nats), the share of target vertices
    that are some source vertex's best match, and the largest column sum over its mean."""
    p = pi.double()
    ent = float(-(p * torch.log(p.clamp_min(1e-300))).sum(1).mean())
    cov = float(len(torch.unique(p.argmax(1)))) / p.shape[1]
    col = p.sum(0)
    return {
        "entropy": round(ent, 4),
        "coverage": round(cov, 4),
        "column_max_over_mean": round(float(col.max() / col.mean()), 3),
    }


@dataclass(frozen=True)
class RotationFit:
    """``x -> R (x - centre_src) + centre_tgt`` takes the source onto the target."""

    R: np.ndarray  # [3, 3]
    centre_src: np.ndarray  # [3]
    centre_tgt: np.ndarray  # [3]
    score: float  # symmetric mean nearest-neighbour distance in the joint (position, descriptor) space
    identity_score: float  # the same for R = I
    angle_deg: float  # rotation angle of R

    def apply(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x) - self.centre_src) @ self.R.T + self.centre_tgt


def rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _score(pa: np.ndarray, pb: np.ndarray, tree_b, w_da: np.ndarray, w_db: np.ndarray) -> float:
    """Symmetric mean nearest-neighbour distance between [pa, w da] and [pb, w db]."""
    from scipy.spatial import cKDTree

    xa = np.concatenate([pa, w_da], 1)
    xb = np.concatenate([pb, w_db], 1)
    d1, _ = tree_b.query(xa, k=1)
    d2, _ = cKDTree(xa).query(xb, k=1)
    return float(d1.mean() + d2.mean()) / 2


def _kabsch(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The rotation R minimising sum |R p_i - q_i|^2 (both centred)."""
    u, _, vt = np.linalg.svd(q.T @ p)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def rotation_search(
    src: np.ndarray,
    tgt: np.ndarray,
    desc_src: np.ndarray | None = None,
    desc_tgt: np.ndarray | None = None,
    descriptor_weight: float = 0.1,
    n_rotations: int = 2048,
    n_points: int = 400,
    refine: int = 12,
    icp_steps: int = 15,
    tie: float = 0.1,
    seed: int = 0,
) -> RotationFit:
    """The rotation about the centroids taking ``src [n, 3]`` onto ``tgt [m, 3]`` (module docstring).

    ``desc_*``: per-point descriptors ``[n, d]``, ``[m, d]`` (rotation invariant, e.g.
    :func:`~texmorph_methods.semmorph3d.spectral.spectral_descriptors`), standardised jointly and
    weighted by ``descriptor_weight`` against positions. Candidates: the identity and
    ``n_rotations`` seeded uniform rotations, ranked by the one-sided distance of the turned
    source's positions to the target's; the ``refine`` best go through ``icp_steps`` steps of
    Kabsch on mutual matches in the joint space; among the results within ``tie`` (relative) of
    the best score the smallest rotation wins: a turn must explain the shapes clearly better
    than no turn (rotationally symmetric objects, pairs that are already aligned).
    """
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    src, tgt = np.asarray(src, dtype=np.float64), np.asarray(tgt, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or tgt.ndim != 2 or tgt.shape[1] != 3:
        raise TexmorphError(
            f"rotation_search: need points [n, 3] and [m, 3], got {list(src.shape)} and {list(tgt.shape)}"
        )
    rng = np.random.default_rng(seed)
    ia = rng.choice(len(src), min(n_points, len(src)), replace=False)
    ib = rng.choice(len(tgt), min(n_points, len(tgt)), replace=False)
    ca, cb = src.mean(0), tgt.mean(0)
    pa, pb = src[ia] - ca, tgt[ib] - cb
    if desc_src is not None and desc_tgt is not None:
        da, db = np.asarray(desc_src, np.float64)[ia], np.asarray(desc_tgt, np.float64)[ib]
        both = np.concatenate([da, db])
        mu, sd = both.mean(0), both.std(0) + 1e-9
        w_da, w_db = descriptor_weight * (da - mu) / sd, descriptor_weight * (db - mu) / sd
    else:
        w_da, w_db = np.zeros((len(pa), 0)), np.zeros((len(pb), 0))
    tree_b = cKDTree(np.concatenate([pb, w_db], 1))
    rots = np.concatenate([np.eye(3)[None], Rotation.random(n_rotations, random_state=seed).as_matrix()])
    # coarse ranking: the one-sided distance of the turned source to the target by position alone (a 3D
    # tree answers the R x n queries fast), all candidates in one query
    turned = np.einsum("rij,pj->rpi", rots, pa).reshape(-1, 3)  # [R n, 3]
    coarse = cKDTree(pb).query(turned, k=1)[0].reshape(len(rots), -1).mean(1)
    identity_score = _score(pa, pb, tree_b, w_da, w_db)
    results = []
    for i in np.argsort(coarse)[:refine].tolist() + ([0] if 0 not in np.argsort(coarse)[:refine] else []):
        R = rots[i]
        for _ in range(icp_steps):
            xa = np.concatenate([pa @ R.T, w_da], 1)
            _, j = tree_b.query(xa, k=1)  # each source point's match
            _, k = cKDTree(xa).query(np.concatenate([pb, w_db], 1), k=1)  # each target point's match
            p = np.concatenate([pa, pa[k]])
            q = np.concatenate([pb[j], pb])
            R_new = _kabsch(p, q)
            if np.abs(R_new - R).max() < 1e-7:
                break
            R = R_new
        results.append((_score(pa @ R.T, pb, tree_b, w_da, w_db), R))
    results.append((identity_score, np.eye(3)))  # exactly the identity when it ties: no drift on aligned pairs
    best = min(s for s, _ in results)
    near = [(rotation_angle_deg(R), s, R) for s, R in results if s <= best * (1 + tie)]
    angle, score, R = min(near, key=lambda x: x[0])
    return RotationFit(R, ca, cb, float(score), identity_score, float(angle))
