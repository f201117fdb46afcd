"""The neighbourhood of Eq. 4.9 point by point, and NeighbourhoodScorer's checks (mutants of
clsafe.penalty.neighbourhood)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from clsafe.penalty import NeighbourhoodScorer, neighbourhood, neighbourhood_offsets, neighbourhood_penalty
from clsafe.support import Formula

FORMULA = Formula.cnf([[1.0, 0.0, 0.0], [0.0, 1.0, -0.3]], [(0, 1)])  # unsafe: x > 0 and y > -0.3


def test_offsets_in_their_documented_order():
    d = 0.07
    off = neighbourhood_offsets(d)
    for k in range(16):
        a_in, a_out = k * 2 * math.pi / 16, (k + 0.5) * 2 * math.pi / 16
        np.testing.assert_allclose(off[k], (d * math.cos(a_in), d * math.sin(a_in)), atol=1e-15)
        np.testing.assert_allclose(off[16 + k], (2 * d * math.cos(a_out), 2 * d * math.sin(a_out)), atol=1e-15)


def test_neighbourhood_rows_are_position_plus_offsets_in_order():
    xy = np.array([[0.3, -1.2], [2.0, 0.5]])
    got = neighbourhood(xy, 0.05)
    np.testing.assert_array_equal(got, xy[:, None, :] + neighbourhood_offsets(0.05)[None, :, :])
    np.testing.assert_array_equal(neighbourhood(xy[0], 0.05), xy[0] + neighbourhood_offsets(0.05))


def test_neighbourhood_penalty_default_P_is_the_thesis_0_1():
    xy = (0.05, 0.0)
    n = NeighbourhoodScorer(FORMULA, 0.1, compile=False).unsafe_counts(np.array([xy]))[0]
    assert 0 < n < 32
    assert neighbourhood_penalty(FORMULA, xy, 0.1) == 0.1 * n / 32 == neighbourhood_penalty(FORMULA, xy, 0.1, P=0.1)


def test_compiled_and_plain_scorers_count_the_same_through_both_entry_points():
    xy = np.random.default_rng(0).uniform(-1, 1, size=(300, 2))
    fast, slow = NeighbourhoodScorer(FORMULA, 0.2), NeighbourhoodScorer(FORMULA, 0.2, compile=False)
    assert fast.compiled and not slow.compiled
    ref = slow.unsafe_counts(xy)
    assert ((0 < ref) & (ref < 32)).sum() > 50  # many partial counts
    np.testing.assert_array_equal(fast.unsafe_counts(xy), ref)
    assert fast.unsafe_count_list([tuple(p) for p in xy]) == ref.tolist() == slow.unsafe_count_list(xy.tolist())


@pytest.mark.parametrize("xy", [np.zeros(3), np.zeros((2, 3)), np.zeros((2, 2, 2))])
def test_unsafe_counts_refuses_other_shapes(xy):
    for scorer in (NeighbourhoodScorer(FORMULA, 0.1), NeighbourhoodScorer(FORMULA, 0.1, compile=False)):
        with pytest.raises(ValueError, match=re.escape(f"xy must be a (B, 2) batch of robot positions, got shape {xy.shape}")):
            scorer.unsafe_counts(xy)


def test_a_formula_with_the_wrong_output_is_named():
    scorer = NeighbourhoodScorer(lambda p: p[:, 0] < -1e-9, 0.1)  # a plain callable; safe iff x < 0
    assert scorer.unsafe_counts(np.zeros((1, 2)))[0] == 17  # 32 headings: 15 with x < 0, 2 on x = 0, 15 with x > 0
    bad = NeighbourhoodScorer(lambda p: np.ones(len(p)), 0.1)  # floats, not bools
    with pytest.raises(ValueError, match=re.escape("formula must return an (64,) bool array (True = safe) for an (64, 2) "
                                                   "array of points, but returned shape (64,) dtype float64: make it vectorised")):
        bad.unsafe_counts(np.zeros((2, 2)))
    broken = NeighbourhoodScorer(lambda p: p[:, 5], 0.1)
    with pytest.raises(ValueError, match=r"^formula failed on an \(32, 2\) array of \(x, y\) points \(IndexError: "):
        broken.unsafe_counts(np.zeros((1, 2)))
