"""learn_support(decompose=True): one CNF per cluster of bootstrapped negatives, ANDed (beyond the thesis)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from clsafe.envs import make_layout
from clsafe.envs.layout import Layout
from clsafe.support import learn_support
from clsafe.support.incremental import negative_components
from clsafe.support import smtlib


@pytest.fixture(scope="module")
def two_hazards():
    return Layout(np.array([[-0.5, -0.4], [0.5, 0.45]]), 0.3, (-1, -1, 1, 1))


def test_negative_components_link_within_theta_largest_first():
    a = np.array([[0.0, 0.0], [0.09, 0.0], [0.18, 0.05]])  # a chain with links <= 0.1
    b = np.array([[1.0, 1.0], [1.05, 1.0], [1.1, 1.0], [1.0, 1.08]])
    lone = np.array([[-1.0, 1.0]])
    neg = np.vstack([lone, a, b])
    comps = negative_components(neg, (0.1, 0.1))
    assert [len(c) for c in comps] == [4, 3, 1]
    assert sorted(np.concatenate(comps).tolist()) == list(range(len(neg)))
    assert set(comps[0].tolist()) == {4, 5, 6, 7} and set(comps[1].tolist()) == {1, 2, 3}
    # a smaller theta breaks the chain (0.09 apart in x) -- the links use Eq. 4.6's box per axis
    assert len(negative_components(neg, (0.05, 0.2))) > 3
    assert negative_components(np.zeros((0, 2)), (0.1, 0.1)) == []


def test_decompose_gives_each_cluster_its_clauses_and_is_deterministic():
    # a real hard case: PointGoal2 layout 2, the sub-area with two hazards that the joint
    # search does not reach in 15 s at mu = 1 (it refutes k = 1 and times out at k = 2)
    layout = make_layout("PointGoal2", 2)
    area = (-1.5, -1.5, -0.5, -0.5)
    P = np.random.default_rng(0).uniform(area[:2], area[2:], size=(2000, 2))
    X = P[layout.is_safe(P)][:200]
    kw = dict(mu=1.0, timeout=60, nb=5, seed=3, tolerance=(0.01, 0.25), low_factor=0.5, clause_sides=(4, 8),
              carry=True, decompose=True)
    st = {}
    f = learn_support(X, area, stats=st, **kw)
    assert f is not None and st["status"] == "found"
    assert st["components"] == 2 and st["failed_components"] == []
    assert f.k >= 2 and f.meta["components"] == 2
    assert f(X).mean() >= 0.99
    assert (~f(st["negatives"])).mean() >= 0.75
    centres = np.array([h for h in layout.hazards if area[0] < h[0] < area[2] and area[1] < h[1] < area[3]])
    assert len(centres) == 2 and not f(centres).any()  # both hazard centres are unsafe
    g = learn_support(X, area, **kw)
    assert smtlib.dumps(f) == smtlib.dumps(g)


def test_decompose_bootstraps_its_own_negatives(two_hazards):
    X = two_hazards.sample_safe(100, 0)
    with pytest.raises(ValueError, match="fixed_negatives=None"):
        learn_support(X, two_hazards.extents, decompose=True, fixed_negatives=np.zeros((1, 2)))


def test_given_negatives_replace_the_bootstrap():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(200, 2))
    X = X[np.abs(X).max(axis=1) > 0.4]
    neg = rng.uniform(-0.2, 0.2, size=(30, 2))
    st = {}
    f = learn_support(X, (-1, -1, 1, 1), mu=1.0, timeout=30, tolerance=0.0, fixed_negatives=neg, seed=0, stats=st)
    assert f is not None and st["n_neg"] == len(neg)
    assert f(X).all() and not f(neg).any()


def test_decompose_respects_the_timeout():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(300, 2))  # uniform data, tiny theta: many scattered clusters of negatives
    st = {}
    t0 = time.monotonic()
    f = learn_support(X, (-1, -1, 1, 1), mu=0.3, timeout=0.2, nb=10, tolerance=0.0, seed=0, decompose=True,
                      low_factor=0.5, stats=st)
    # a generous limit (a loaded 2-core machine included), marked as such: the deadline is honoured, not exact
    assert time.monotonic() - t0 < 0.2 + 60.0
    assert st["components"] > 1
    # the components cannot all be fitted with zero tolerance in 0.2 s: deterministically no formula
    assert f is None and st["status"] == "timeout"


def test_min_cluster_leaves_small_clusters_out():
    layout = make_layout("PointGoal2", 2)
    area = (-1.5, -1.5, -0.5, -0.5)
    P = np.random.default_rng(0).uniform(area[:2], area[2:], size=(2000, 2))
    X = P[layout.is_safe(P)][:200]
    kw = dict(mu=1.0, timeout=60, nb=5, seed=3, low_factor=0.5, clause_sides=(4, 8), carry=True, decompose=True)
    st = {}
    f = learn_support(X, area, tolerance=(0.01, 0.25), min_cluster=10**6, stats=st, **kw)
    assert f is None and st["components"] == 0  # every cluster left out: all negatives wrong, beyond alpha
    st = {}
    g = learn_support(X, area, tolerance=(0.01, 0.25), min_cluster=1, stats=st, **kw)
    assert g is not None and g.k >= 2 and st["components"] == 2
