"""The three sparse-data rules: the mu floor, the chance-gap rule and the hull cut."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from clsafe.support import (Formula, SupportOptions, learn_support, learn_support_in_subareas,
                            learn_supports_adaptive, smtlib)
from clsafe.support.incremental import (bootstrap_negatives, chance_gap_radius, drop_chance_gaps, hull_cut,
                                        negative_components)

UNIT = (0.0, 0.0, 1.0, 1.0)
HOLE, R_HOLE = np.array([0.5, 0.5]), 0.22


def holed_points(n: int, seed: int) -> np.ndarray:
    """``n`` uniform points in the unit square outside a disk of radius ``R_HOLE`` at its centre (a hazard)."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(0, 1, size=(4 * n, 2))
    return P[np.linalg.norm(P - HOLE, axis=1) > R_HOLE][:n]


def largest_empty_circle(P: np.ndarray, grid: int = 200) -> float:
    """The largest distance from a point of an inner grid of the unit square to its nearest point of ``P``."""
    from scipy.spatial import cKDTree

    g = (np.arange(grid) + 0.5) / grid * 0.8 + 0.1  # away from the edges, where no points lie beyond
    G = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    return float(cKDTree(P).query(G)[0].max())


def test_chance_gap_radius_is_the_size_of_the_gaps_uniform_data_leave():
    r = chance_gap_radius(200, 1.0)
    assert r == pytest.approx(math.sqrt((math.log(200) + 2 * math.log(math.log(200))) / (math.pi * 200)))
    seen = [largest_empty_circle(np.random.default_rng(s).uniform(0, 1, (200, 2))) for s in range(20)]
    assert 0.5 * r < np.median(seen) < 1.2 * r and max(seen) < 1.6 * r
    assert chance_gap_radius(800, 1.0) < r  # denser data, smaller gaps
    assert chance_gap_radius(200, 4.0) == pytest.approx(2 * r)  # the radius scales with the area's side
    assert chance_gap_radius(0, 1.0) == chance_gap_radius(3, 1.0)  # small n is clamped, no log of 0
    with pytest.raises(ValueError, match="area must be > 0"):
        chance_gap_radius(100, 0.0)


def test_gap_rule_keeps_the_hazards_cluster_whole_and_drops_the_chance_gaps():
    X = holed_points(66, seed=4)  # the density of S_j at 200 points per sub-area
    theta = (0.08, 0.08)  # mu = 0.5 here: the mu search's small boxes
    neg = bootstrap_negatives(X, UNIT, theta, 10 * len(X), np.random.default_rng(0))
    kept = drop_chance_gaps(neg, X, UNIT, theta, 1.0)
    in_hole = np.linalg.norm(neg - HOLE, axis=1) < R_HOLE - 0.05
    assert in_hole.sum() > 5 and (~in_hole).sum() > 20  # the hazard and the gaps both hold negatives
    kept_set = {tuple(p) for p in kept}
    assert all(tuple(p) in kept_set for p in neg[in_hole])  # the hazard's cluster stays whole
    far = np.linalg.norm(neg - HOLE, axis=1) > R_HOLE + 0.15  # well away from the hazard: chance gaps
    assert far.sum() > 30 and sum(tuple(p) in kept_set for p in neg[far]) < 0.3 * far.sum()
    # the kept draws are whole clusters, in their original order
    assert len(negative_components(kept, theta)) < len(negative_components(neg, theta))
    assert np.array_equal(kept, neg[np.isin(neg[:, 0], kept[:, 0])])
    assert len(drop_chance_gaps(neg, X, UNIT, theta, 1e-9)) == len(neg)  # K -> 0 keeps every cluster
    assert len(drop_chance_gaps(neg, X, UNIT, theta, 100.0)) == 0  # K large drops every one
    assert len(drop_chance_gaps(neg[:0], X, UNIT, theta, 1.0)) == 0


def test_hull_cut_limits_each_clause_to_its_evidence():
    # one clause, x <= 0.1 or x >= 0.9 or y <= 0.1 or y >= 0.9: it calls (0.1, 0.9)^2 unsafe;
    # the evidence is in a corner
    hs = np.array([[1.0, 0.0, 0.1], [-1.0, 0.0, -0.9], [0.0, 1.0, 0.1], [0.0, -1.0, -0.9]])
    f = Formula.cnf(hs, [(0, 1, 2, 3)])
    neg = np.random.default_rng(1).uniform((0.15, 0.15), (0.35, 0.35), size=(40, 2))
    cut = hull_cut(f, neg, 0.02)
    assert not f(np.array([[0.7, 0.7]]))[0] and cut(np.array([[0.7, 0.7]]))[0]  # far from the evidence: safe now
    assert not cut(neg).any()  # every negative still rejected
    rng = np.random.default_rng(2)
    P = rng.uniform(0, 1, (5000, 2))
    assert (f(P) <= cut(P)).all()  # a clause only gains literals: nothing safe becomes unsafe
    from scipy.spatial import Delaunay

    inside = P[Delaunay(neg).find_simplex(P) >= 0]
    assert len(inside) > 50 and not cut(inside).any()  # inside the negatives' hull: still unsafe
    box = P[(P.min(axis=1) > 0.15) & (P.max(axis=1) < 0.35)]
    assert (~cut(box)).mean() > 0.8  # the grown hull covers most of the box the negatives were drawn in
    assert cut.meta["hull_cut"] and len(cut.parts[0].halfspaces) > len(hs)
    wider = hull_cut(f, neg, 0.2)
    assert wider(P).mean() < cut(P).mean()  # a larger growth calls more unsafe
    few = hull_cut(f, neg[:2], 0.02)  # no hull from 2 negatives: the clause stays as it was
    assert np.array_equal(few(P), f(P))
    line = np.column_stack([np.linspace(0.2, 0.6, 5), np.linspace(0.2, 0.6, 5)])  # collinear: no hull either
    assert np.array_equal(hull_cut(f, line, 0.02)(P), f(P))
    assert hull_cut(f, neg[:0], 0.02) is f
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="grow must be a positive"):
            hull_cut(f, neg, bad)
    with pytest.raises(ValueError, match="single-part formula"):
        hull_cut(Formula.union([Formula.cnf(hs, [(0, 1, 2, 3)], area=(0, 0, 0.5, 1)),
                                Formula.cnf(hs, [(0, 1, 2, 3)], area=(0.5, 0, 1, 1))]), neg, 0.02)


def test_hull_cut_cuts_each_clause_to_its_own_negatives():
    # two clauses, each a box: the left one calls (0.05, 0.45) x (0.1, 0.9) unsafe, the right one (0.55, 0.95) x ...
    hs = np.array([[1.0, 0.0, 0.05], [-1.0, 0.0, -0.45], [0.0, 1.0, 0.1], [0.0, -1.0, -0.9],
                   [1.0, 0.0, 0.55], [-1.0, 0.0, -0.95]])
    f = Formula.cnf(hs, [(0, 1, 2, 3), (4, 5, 2, 3)])
    rng = np.random.default_rng(3)
    left = rng.uniform((0.1, 0.1), (0.2, 0.2), (30, 2))  # evidence of the left clause: its lower corner
    right = rng.uniform((0.8, 0.8), (0.9, 0.9), (30, 2))  # of the right clause: its upper corner
    cut = hull_cut(f, np.vstack([left, right]), 0.02)
    assert not cut(left).any() and not cut(right).any()
    # each clause keeps only its own corner: the left box's top and the right box's bottom are safe now, and so
    # is the diagonal between the two corners (inside the hull of all the negatives, outside each clause's own)
    away = np.array([[0.15, 0.8], [0.85, 0.15], [0.4, 0.4], [0.6, 0.6]])
    assert cut(away).all() and not f(away).any()


def test_learn_support_with_the_rules_calls_less_safe_ground_unsafe():
    X = holed_points(66, seed=7)
    rng = np.random.default_rng(3)
    P = rng.uniform(0, 1, (20_000, 2))
    hazard = np.linalg.norm(P - HOLE, axis=1) < R_HOLE
    kw = dict(mu=0.375, timeout=600, seed=0, rlimit=3_000_000, decompose=True, min_cluster=3, nb=5,
              clause_sides=(4, 8), tolerance=(0.01, 0.25))
    plain = learn_support(X, UNIT, **kw)
    ruled = learn_support(X, UNIT, gap_rule=1.0, hull_grow=0.5, **kw)
    assert plain is not None and ruled is not None
    assert ruled(X).mean() >= 0.95 and plain(X).mean() >= 0.95
    false_unsafe = lambda f: float((~f(P) & ~hazard).mean())  # noqa: E731
    assert false_unsafe(ruled) < false_unsafe(plain)
    assert (~ruled(P[hazard])).mean() > 0.5  # the hazard is still called unsafe
    assert ruled.meta.get("hull_cut") and ruled.meta["n_neg"] < plain.meta["n_neg"]


def test_mu_floor_bounds_the_adaptive_search():
    X = holed_points(66, seed=1)
    kw = dict(mu0=1.5, hops=4, timeout=600, rlimit=2_000_000, seed=0)  # the rlimit alone ends the solves
    free, floored = [], []
    learn_supports_adaptive(X, UNIT, history=free, **kw)
    learn_supports_adaptive(X, UNIT, history=floored, mu_min=0.75, **kw)
    assert min(h["mu"] for h in free) < 0.75  # the hops that found a formula halve mu (Eq. 4.7)
    assert min(h["mu"] for h in floored) >= 0.75 and len(floored) == 4
    assert free[0]["mu"] == floored[0]["mu"] == 1.5


@pytest.mark.parametrize("field,value,match", [
    ("gap_rule", -1.0, "gap_rule must be a finite number >= 0"),
    ("gap_rule", "one", "gap_rule must be a finite number >= 0"),
    ("gap_rule", float("nan"), "gap_rule must be a finite number >= 0"),
    ("hull_grow", -0.5, "hull_grow must be None"),
    ("hull_grow", 0.0, "hull_grow must be None"),
    ("hull_grow", True, "hull_grow must be None"),
])
def test_bad_rule_options_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        SupportOptions(**{field: value})


@pytest.mark.parametrize("bad", [0, -0.5, "0.75", True, float("inf")])
def test_bad_mu_min_names_the_field(bad):
    with pytest.raises(ValueError, match="mu_min must be None"):
        learn_supports_adaptive(holed_points(30, 0), UNIT, mu_min=bad)


def test_the_rules_are_the_subarea_learners_defaults_and_the_thesis_values_turn_them_off():
    X = np.vstack([holed_points(200, seed=s) + (i, 0) for i, s in enumerate((11, 12))])  # two sub-areas
    kw = dict(samples_per_area=66, workers=1, hops=2, timeout=600, progress=False, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        on = learn_support_in_subareas(X, (0, 0, 2, 1), **kw)
        off = learn_support_in_subareas(X, (0, 0, 2, 1), mu_min=None, gap_rule=0, hull_grow=None, **kw)
    assert on.meta["mu_min"] == 0.75 and on.meta["gap_rule"] == 1.0 and on.meta["hull_grow"] == 0.5
    assert off.meta["mu_min"] is None and off.meta["gap_rule"] == 0.0 and off.meta["hull_grow"] is None
    assert smtlib.dumps(on) != smtlib.dumps(off)
    P = np.random.default_rng(0).uniform((0, 0), (2, 1), (20_000, 2))
    hazard = np.linalg.norm(np.column_stack([P[:, 0] % 1, P[:, 1]]) - HOLE, axis=1) < R_HOLE
    assert ((~on(P)) & ~hazard).mean() <= ((~off(P)) & ~hazard).mean()


@pytest.mark.parametrize("kw,match", [(dict(gap_rule=-1), "gap_rule must be"),
                                      (dict(hull_grow="wide"), "hull_grow must"),
                                      (dict(mu_min=0), "mu_min must be"), (dict(low_factor=2.0), "low_factor must")])
def test_the_subarea_learner_rejects_bad_rule_options_before_any_worker_starts(kw, match):
    with pytest.raises(ValueError, match=match):
        learn_support_in_subareas(holed_points(100, 0), UNIT, samples_per_area=20, progress=False, **kw)
