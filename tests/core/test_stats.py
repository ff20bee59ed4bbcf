"""texmorph.stats: the bootstrap intervals and the paired permutation test, by hand and against a slow twin."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from texmorph.stats import bootstrap_ci, cells, compare, macro_mean, permutation_p, seeds_of


def test_identical_cells_give_a_zero_width_interval():
    same = {p: {s: 0.25 for s in ("0", "1", "2")} for p in ("a-b", "c-d", "e-f")}
    assert bootstrap_ci(same) == (0.25, 0.25)
    # identical seeds of one pair: nothing varies, whatever the values of the seeds are
    assert bootstrap_ci({"a-b": {"0": 0.1, "1": 0.1, "2": 0.1}}) == (0.1, 0.1)


def test_interval_of_two_pairs_by_hand():
    # One seed per pair, values 0 and 1: a resample of 2 pairs is (0, 0), (0, 1), (1, 0) or (1, 1), each with
    # probability 1/4, so the statistic is 0, 0.5 or 1 with probabilities 1/4, 1/2, 1/4; its 2.5 % and 97.5 %
    # percentiles are 0 and 1.
    assert bootstrap_ci({"a-b": {"0": 0.0}, "c-d": {"0": 1.0}}) == (0.0, 1.0)


def test_interval_matches_a_slow_two_stage_bootstrap():
    # the same generator draws, used one resample at a time in a plain loop
    rng_cells = np.random.default_rng(5)
    c = {f"p{i}": {str(s): float(rng_cells.normal(i, 1.0)) for s in range(1 + i % 3)} for i in range(6)}
    lo, hi = bootstrap_ci(c, resamples=2000)
    pids = sorted(c)
    n, counts = len(pids), [len(c[p]) for p in pids]
    smax = max(counts)
    rng = np.random.default_rng(0)
    stats = []
    pick_all = rng.integers(0, n, size=(2000, n))
    draw_all = rng.random((2000, n, smax))
    for b in range(2000):
        means = []
        for i, pi in enumerate(pick_all[b]):
            vals = [c[pids[pi]][s] for s in sorted(c[pids[pi]])]
            drawn = [vals[min(int(draw_all[b, i, j] * len(vals)), len(vals) - 1)] for j in range(len(vals))]
            means.append(np.mean(drawn))
        stats.append(np.mean(means))
    assert (lo, hi) == pytest.approx(tuple(np.percentile(stats, [2.5, 97.5])), abs=1e-12)
    assert lo < macro_mean(c) < hi


def test_permutation_p_is_exact_and_matches_enumeration():
    # 3 cells of equal weight, differences 1, 2, -0.5: the observed mean 2.5/3; sign patterns whose |sum|
    # >= 2.5: (+,+,+) 2.5, (-,-,-), (+,+,-) 3.5, (-,-,+): 4 of 8.
    assert permutation_p({"a": {"0": 1.0}, "b": {"0": 2.0}, "c": {"0": -0.5}}) == 0.5
    # a constant shift on 6 cells: only the two patterns of one sign are as extreme: 2 / 64
    shift = {p: {s: 0.1 for s in ("0", "1", "2")} for p in ("a", "b")}
    assert permutation_p(shift) == pytest.approx(2 / 64)
    assert permutation_p({"a": {"0": 0.0}, "b": {"0": 0.0}}) == 1.0
    # beyond 16 cells: random sign patterns, (1 + as extreme) / (1 + drawn)
    many = {f"p{i}": {"0": 1.0} for i in range(20)}
    assert permutation_p(many) == pytest.approx(1 / 20001, abs=3 / 20001)
    # against a plain enumeration with unequal weights (pairs with 1 and 2 seeds)
    c = {"a": {"0": 0.3}, "b": {"0": -0.1, "1": 0.4}, "c": {"0": 0.2}}
    cellsw = [(0.3, 1 / 3), (-0.1, 1 / 6), (0.4, 1 / 6), (0.2, 1 / 3)]
    obs = abs(sum(d * w for d, w in cellsw))
    n_ge = sum(
        abs(sum(s * d * w for s, (d, w) in zip(signs, cellsw))) >= obs - 1e-12
        for signs in itertools.product((1, -1), repeat=4)
    )
    assert permutation_p(c) == n_ge / 16


def test_compare_recovers_a_known_paired_difference():
    rng = np.random.default_rng(1)
    a = {f"p{i}": {str(s): float(rng.random()) for s in range(3)} for i in range(4)}
    b = {p: {s: v - 0.125 for s, v in seeds.items()} for p, seeds in a.items()}  # B = A - 0.125 in every cell
    got = compare(a, b, "x")
    assert got.diff == pytest.approx(0.125) and got.ci == pytest.approx((0.125, 0.125))
    assert got.p == pytest.approx(2 / 2**12) and (got.pairs, got.seeds, got.matched_on) == (4, 3, "pairs x seeds")
    assert got.a == pytest.approx(macro_mean(a)) and got.b == pytest.approx(macro_mean(b))
    # against a deterministic row (one run per pair): matched on the pairs, A's seeds averaged first
    det = {p: {"-": float(np.mean(list(v.values()))) - 0.5} for p, v in a.items()}
    got = compare(a, det, "x")
    assert got.matched_on == "pairs (seed means)" and got.diff == pytest.approx(0.5) and got.p == pytest.approx(2 / 16)
    assert compare(a, {"other": {"0": 1.0}}) is None


def test_cells_of_single_and_multi_seed_documents():
    single = {
        "method": {"id": "m", "config": {"seed": 3}},
        "per_pair": {"a-b": {"x": 1.0}, "c-d": {"error": "boom"}, "e-f": {"skipped": "phone"}},
    }
    assert seeds_of(single) == ["3"] and cells(single, "x") == {"a-b": {"3": 1.0}}
    assert seeds_of({"method": {"id": "m", "config": {}}}) == ["-"]
    multi = {
        "method": {"id": "m", "config": {"seed": [0, 1]}},
        "seeds": [0, 1],
        "per_pair": {"a-b": {"x": 1.5}},
        "per_seed": {"0": {"per_pair": {"a-b": {"x": 1.0}}}, "1": {"per_pair": {"a-b": {"x": 2.0}, "c-d": {"x": 5.0}}}},
    }
    assert seeds_of(multi) == ["0", "1"]
    assert cells(multi, "x") == {"a-b": {"0": 1.0, "1": 2.0}, "c-d": {"1": 5.0}}
