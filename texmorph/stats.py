"""How sure a table is: confidence intervals over pairs x seeds, and paired comparisons.

A results file holds one value per (pair, seed) cell of each metric: one seed for a plain run,
several for ``texmorph eval --seeds`` (``per_seed``, docs/formats.md). The benchmark value is the
macro mean, the mean over pairs of each pair's mean over its seeds. Here (docs/leaderboard.md,
"Statistics"):

- :func:`bootstrap_ci`: the 95 % percentile interval of that mean under a two-stage bootstrap,
  pairs drawn with replacement, then for each drawn pair its seeds drawn with replacement
  (10 000 resamples, a fixed generator seed, so a table repeats to the digit);
- :func:`compare`: the paired difference A - B over the cells both have (matched by pair and seed
  where both ran the same seeds, else by pair on the seed means), its bootstrap interval, and a
  two-sided paired permutation p-value: every sign pattern of the matched differences (exactly up
  to 2^16 of them, else 20 000 drawn at random with the fixed seed), p the share whose mean is at
  least as far from 0 as the observed one.

Only NumPy; no plugin package.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = [
    "Cells",
    "cells",
    "seeds_of",
    "macro_mean",
    "bootstrap_ci",
    "Comparison",
    "compare",
    "permutation_p",
    "CONFIDENCE",
    "RESAMPLES",
    "PERMUTATIONS",
    "EXACT_PERMUTATION_CELLS",
    "RNG_SEED",
]

#: The confidence level of every interval.
CONFIDENCE = 0.95
#: Bootstrap resamples per interval.
RESAMPLES = 10_000
#: Sign patterns drawn when there are too many matched cells to enumerate them all.
PERMUTATIONS = 20_000
#: Up to this many matched cells, all 2^n sign patterns are enumerated (an exact p-value).
EXACT_PERMUTATION_CELLS = 16
#: The seed of the generator behind every resample and permutation.
RNG_SEED = 0

#: pair id -> seed (as text) -> the value of one metric
Cells = Mapping[str, Mapping[str, float]]


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def seeds_of(doc: Mapping[str, Any]) -> list[str]:
    """The seeds of a results document, as text: its ``seeds`` (``texmorph eval --seeds``), else the
    ``seed`` of its method config when it has one, else one unnamed run (``["-"]``)."""
    seeds = doc.get("seeds")
    if isinstance(seeds, list) and seeds and isinstance(doc.get("per_seed"), Mapping):
        return [str(s) for s in seeds]
    config = (doc.get("method") or {}).get("config") if isinstance(doc.get("method"), Mapping) else None
    seed = config.get("seed") if isinstance(config, Mapping) else None
    return [str(seed)] if isinstance(seed, (int, str)) and not isinstance(seed, bool) else ["-"]


def cells(doc: Mapping[str, Any], metric: str) -> dict[str, dict[str, float]]:
    """The (pair, seed) cells of ``metric`` in a results document: ``per_seed[s].per_pair`` of a multi-seed
    file, ``per_pair`` (one seed, :func:`seeds_of`) otherwise. Failed, skipped and unreported cells are
    absent; a pair with no cell is absent."""
    out: dict[str, dict[str, float]] = {}
    per_seed = doc.get("per_seed")
    seeds = seeds_of(doc)
    if isinstance(per_seed, Mapping) and isinstance(doc.get("seeds"), list):
        runs = [(s, (per_seed.get(s) or {}).get("per_pair") or {}) for s in seeds]
    else:
        runs = [(seeds[0], doc.get("per_pair") or {})]
    for seed, per_pair in runs:
        if not isinstance(per_pair, Mapping):
            continue
        for pid, vals in per_pair.items():
            if not isinstance(vals, Mapping) or "error" in vals or "skipped" in vals:
                continue
            v = _number(vals.get(metric))
            if v is not None:
                out.setdefault(str(pid), {})[seed] = v
    return out


def _matrix(c: Cells) -> tuple[np.ndarray, np.ndarray]:
    """``(values [n, s_max] with NaN padding, seeds per pair [n])`` of cells, pairs in sorted order."""
    pids = sorted(c)
    smax = max(len(c[p]) for p in pids)
    m = np.full((len(pids), smax), np.nan)
    counts = np.zeros(len(pids), dtype=np.int64)
    for i, p in enumerate(pids):
        vals = [c[p][s] for s in sorted(c[p])]
        m[i, : len(vals)] = vals
        counts[i] = len(vals)
    return m, counts


def macro_mean(c: Cells) -> float | None:
    """The mean over pairs of each pair's mean over its seeds (None without a cell)."""
    if not c:
        return None
    return float(np.mean([np.mean(list(v.values())) for v in c.values()]))


def bootstrap_ci(
    c: Cells, level: float = CONFIDENCE, resamples: int = RESAMPLES, seed: int = RNG_SEED
) -> tuple[float, float] | None:
    """The percentile interval ``(low, high)`` at ``level`` of :func:`macro_mean` under the two-stage
    bootstrap of the module docstring; None without a cell.

    Each resample draws n of the n pairs with replacement, and for each drawn pair as many of its seeds
    as it has, with replacement; its statistic is the mean over the drawn pairs of the mean over their
    drawn seeds. ``low`` and ``high`` are NumPy's linear-interpolation percentiles at (1 - level) / 2 and
    (1 + level) / 2 of the ``resamples`` statistics. Identical cells give a zero-width interval.

    >>> bootstrap_ci({"a-b": {"0": 1.0, "1": 1.0}, "c-d": {"0": 1.0, "1": 1.0}})
    (1.0, 1.0)
    """
    if not c:
        return None
    m, counts = _matrix(c)
    n, smax = m.shape
    rng = np.random.default_rng(seed)
    out = np.empty(resamples)
    chunk = max(1, 2_000_000 // max(1, n * smax))  # bounded memory for large splits
    for start in range(0, resamples, chunk):
        b = min(chunk, resamples - start)
        pick = rng.integers(0, n, size=(b, n))  # [b, n] pairs
        draw = rng.random((b, n, smax))
        seed_idx = np.minimum((draw * counts[pick][..., None]).astype(np.int64), counts[pick][..., None] - 1)
        vals = m[pick[..., None], seed_idx]  # [b, n, smax]
        valid = np.arange(smax)[None, None, :] < counts[pick][..., None]
        pair_means = np.where(valid, vals, 0.0).sum(-1) / counts[pick]
        out[start : start + b] = pair_means.mean(-1)
    if np.nanmax(m) == np.nanmin(m):  # identical cells: exactly their value, not a mean's rounding noise
        v = float(np.nanmax(m))
        return v, v
    lo, hi = np.percentile(out, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def permutation_p(
    c: Cells, seed: int = RNG_SEED, permutations: int = PERMUTATIONS, exact_up_to: int = EXACT_PERMUTATION_CELLS
) -> float | None:
    """Two-sided paired permutation p-value of the differences ``c`` (pair -> seed -> A - B): under the
    hypothesis that A and B are exchangeable within each matched cell, every difference's sign is
    equally likely to be + or -. The statistic is the macro mean (each cell weighted by 1 / (n s_p));
    p = the share of sign patterns whose statistic is at least as far from 0 as the observed one (all
    2^cells patterns up to ``exact_up_to`` cells, else ``permutations`` drawn ones with the observed one
    counted in). None without a cell; 1.0 when every difference is 0.

    >>> permutation_p({"a-b": {"0": 0.5}, "c-d": {"0": 0.5}})  # 2 cells: 4 patterns, 2 as extreme
    0.5
    """
    if not c:
        return None
    d, w = [], []
    for p in sorted(c):
        for s in sorted(c[p]):
            d.append(c[p][s])
            w.append(1.0 / (len(c) * len(c[p])))
    x = np.asarray(d) * np.asarray(w)
    observed = abs(float(x.sum()))
    tol = 1e-12 * max(1.0, float(np.abs(x).sum()))
    if observed <= tol:
        return 1.0
    if len(x) <= exact_up_to:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=len(x))))
        stats = np.abs(signs @ x)
        return float(np.mean(stats >= observed - tol))
    rng = np.random.default_rng(seed)
    signs = rng.choice((1.0, -1.0), size=(permutations, len(x)))
    stats = np.abs(signs @ x)
    return float((1 + np.sum(stats >= observed - tol)) / (1 + permutations))


@dataclass(frozen=True)
class Comparison:
    """A - B on one metric, over the cells both have."""

    metric: str
    a: float  # A's macro mean over the matched cells
    b: float  # B's
    diff: float  # a - b (the macro mean of the paired differences)
    ci: tuple[float, float]  # the bootstrap interval of diff
    p: float  # the paired permutation p-value
    pairs: int  # matched pairs
    seeds: int  # matched seeds per pair (the most any pair has; 1 when matched on seed means)
    matched_on: str  # "pairs x seeds" or "pairs (seed means)"


def compare(a: Cells, b: Cells, metric: str = "") -> Comparison | None:
    """The paired difference A - B of two rows' cells of one metric (module docstring); None when they
    share no pair. Cells are matched by (pair, seed) when every shared pair has the same seeds on both
    sides and more than one of them; otherwise each side's seeds are averaged per pair first and the
    pairs are matched (a deterministic method against a seeded one)."""
    shared = sorted(set(a) & set(b))
    if not shared:
        return None
    same_seeds = all(set(a[p]) == set(b[p]) for p in shared) and any(len(a[p]) > 1 for p in shared)
    if same_seeds:
        da = {p: dict(a[p]) for p in shared}
        db = {p: dict(b[p]) for p in shared}
        matched = "pairs x seeds"
    else:
        da = {p: {"mean": float(np.mean(list(a[p].values())))} for p in shared}
        db = {p: {"mean": float(np.mean(list(b[p].values())))} for p in shared}
        matched = "pairs (seed means)"
    diff = {p: {s: da[p][s] - db[p][s] for s in da[p]} for p in shared}
    ci, p = bootstrap_ci(diff), permutation_p(diff)
    ma, mb, md = macro_mean(da), macro_mean(db), macro_mean(diff)
    if ci is None or p is None or ma is None or mb is None or md is None:  # not reached: every shared pair has cells
        return None
    return Comparison(metric, ma, mb, md, ci, p, len(shared), max(len(v) for v in diff.values()), matched)
