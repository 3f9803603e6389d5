"""SimBiCon's Catmull-Rom trajectories (SimBiCon notes §4.3): hand-computed values, unscaled tangents,
clamped ends, and the batched evaluator against the scalar formula."""
from __future__ import annotations

import numpy as np
import pytest

from simkit.control.splines import SplineTable, catmull_rom, eval_splines


def _batched(splines, phis):
    """Evaluate splines (any order) at phis; columns of the result follow `splines`."""
    order = SplineTable.order_multi_first([len(s) for s in splines])
    table = SplineTable([len(splines[i]) for i in order], max(len(s) for s in splines))
    t, v = table.pad_knots([splines[i] for i in order])
    B = len(phis)
    out = eval_splines(table, np.repeat(t[None], B, 0), np.repeat(v[None], B, 0),
                       np.asarray(phis, float))
    res = np.empty((B, len(splines)))
    res[:, order] = out[:, :len(splines)]
    np.testing.assert_array_equal(out[:, -2:], [[0.0, 1.0]] * B)     # the constant columns
    return table, res


def test_hand_computed_uniform_segment():
    # knots (0,0) (0.5,1) (1,0) at 0.25: segment [0, 0.5], u = 0.5, p0 = p1 = 0 (end knot is
    # its own neighbour), p2 = 1, p3 = 0; m1 = 0.5*(1-0) = 0.5, m2 = 0.5*(0-0) = 0
    # value = 0 + 0.5*(0.125 - 0.5 + 0.5) + 1*(-0.25 + 0.75) + 0 = 0.5625
    knots = [(0.0, 0.0), (0.5, 1.0), (1.0, 0.0)]
    assert catmull_rom(knots, 0.25) == pytest.approx(0.5625, abs=1e-15)
    assert catmull_rom(knots, 0.75) == pytest.approx(0.5625, abs=1e-15)   # symmetric
    assert catmull_rom(knots, 0.5) == 1.0
    _, out = _batched([knots], [0.25, 0.75, 0.5])
    np.testing.assert_allclose(out[:, 0], [0.5625, 0.5625, 1.0], atol=1e-15)


def test_tangents_are_not_scaled_by_knot_spacing():
    # knots (0,0) (0.1,1) (1,0) at 0.55: segment [0.1, 1], u = 0.5, p0 = 0, p1 = 1, p2 = 0,
    # p3 = 0; m1 = 0.5*(0 - 0) = 0, m2 = 0.5*(0 - 1) = -0.5
    # value = 1*(0.25 - 0.75 + 1) + 0 + 0 + (-0.5)*(0.125 - 0.25) = 0.5 + 0.0625 = 0.5625
    knots = [(0.0, 0.0), (0.1, 1.0), (1.0, 0.0)]
    assert catmull_rom(knots, 0.55) == pytest.approx(0.5625, abs=1e-15)
    # a spacing-aware Catmull-Rom (tangent (p2-p0)/(t2-t0) * (t2-t1)) would give another value
    m1 = (0.0 - 0.0) / (1.0 - 0.0) * 0.9
    m2 = (0.0 - 1.0) / (1.0 - 0.1) * 0.9
    scaled = 1 * 0.5 + m1 * 0.125 + 0 + m2 * (0.125 - 0.25)
    assert abs(scaled - 0.5625) > 0.005
    _, out = _batched([knots], [0.55])
    assert out[0, 0] == pytest.approx(0.5625, abs=1e-15)


def test_clamped_ends_and_single_knot():
    knots = [(0.2, 3.0), (0.6, -1.0), (0.8, 2.0)]
    for phi in (-1.0, 0.0, 0.2):
        assert catmull_rom(knots, phi) == 3.0
    for phi in (0.8, 0.9, 1.0, 5.0):
        assert catmull_rom(knots, phi) == 2.0
    single = [(0.7, 0.25)]
    _, out = _batched([knots, single], [-1.0, 0.0, 0.2, 0.8, 1.0, 0.5])
    np.testing.assert_array_equal(out[:, 0], [3.0, 3.0, 3.0, 2.0, 2.0, catmull_rom(knots, 0.5)])
    np.testing.assert_array_equal(out[:, 1], 0.25)


def test_duplicate_end_knots_follow_simbicon_end_tests():
    # SimBiCon tests phi <= t_first and phi >= t_last before searching a segment
    first = [(0.2, 1.0), (0.2, 3.0), (0.5, -1.0)]
    last = [(0.1, 1.0), (0.5, 3.0), (0.5, -1.0)]
    _, out = _batched([first, last], [0.2, 0.5])
    assert out[0, 0] == 1.0 and out[1, 1] == -1.0
    assert catmull_rom(first, 0.2) == 1.0 and catmull_rom(last, 0.5) == -1.0


def test_batched_matches_scalar_with_per_biped_knots():
    rng = np.random.default_rng(3)
    S, B = 9, 40
    counts = rng.integers(1, 8, S)
    counts = counts[SplineTable.order_multi_first(counts)]
    K = int(counts.max())
    table = SplineTable(counts, K)
    T = np.empty((B, S, K))
    V = np.empty((B, S, K))
    knots = []
    for b in range(B):
        per = []
        for s in range(S):
            ts = np.sort(rng.uniform(0, 1, counts[s]))
            if counts[s] > 2 and b % 3 == 0:
                ts[1] = ts[0]                          # a duplicated phase
            per.append(list(zip(ts, rng.normal(size=counts[s]))))
        knots.append(per)
        T[b], V[b] = table.pad_knots(per)
    phis = rng.uniform(-0.1, 1.1, B)
    phis[:5] = [T[0, 0, 0], 0.0, 1.0, T[4, 1, 0], T[4, 2, counts[2] - 1]]   # exactly on knots
    out = eval_splines(table, T, V, phis)
    for b in range(B):
        for s in range(S):
            assert out[b, s] == pytest.approx(catmull_rom(knots[b][s], phis[b]), abs=1e-13)


def test_batched_rows_are_bit_identical_to_single_rows():
    rng = np.random.default_rng(4)
    counts = np.array([3, 6, 2, 1])
    table = SplineTable(counts, 6)
    B = 8
    T = np.empty((B, 4, 6))
    V = np.empty((B, 4, 6))
    for b in range(B):
        T[b], V[b] = table.pad_knots([list(zip(np.sort(rng.uniform(0, 1, n)), rng.normal(size=n)))
                                      for n in counts])
    phis = rng.uniform(0, 1, B)
    out = eval_splines(table, T, V, phis)
    for b in range(B):
        np.testing.assert_array_equal(out[b], eval_splines(table, T[b:b + 1], V[b:b + 1], phis[b:b + 1])[0])


def test_table_requires_multi_knot_splines_first():
    with pytest.raises(ValueError):
        SplineTable([1, 3], 3)
    np.testing.assert_array_equal(SplineTable.order_multi_first([1, 3, 1, 2]), [1, 3, 0, 2])
