"""Certain negatives (the positions where cost was paid) beside Algorithm 2's bootstrapped ones (beyond the thesis)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from clsafe.envs.layout import Layout
from clsafe.support import SupportOptions, coverage_ceiling, learn_support, learn_support_in_subareas, smtlib
from clsafe.support.incremental import ContradictingNegativesWarning

EXT = (-1.0, -1.0, 1.0, 1.0)
R, MARGIN = 0.3, 0.3  # one hazard of radius R at the origin, kept MARGIN away from by the clean data


def _data(n_pos=300, n_neg=80, seed=0):
    """Clean points outside the disk R + MARGIN, cost events inside the disk R (the edge band, as agents clip it)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(4 * n_pos, 2))
    X = X[np.hypot(*X.T) > R + MARGIN][:n_pos]
    ang = rng.uniform(0, 2 * np.pi, n_neg)
    rad = R * np.sqrt(rng.uniform(0.25, 1.0, n_neg))
    return X, np.c_[rad * np.cos(ang), rad * np.sin(ang)]


def _unsafe_share(f, n=40_000):
    U = np.random.default_rng(9).uniform(-1, 1, size=(n, 2))
    return float((~f(U)).mean()), U


KW = dict(mu=1.5, nb=2, timeout=120, rlimit=20_000_000, tolerance=(0.01, 0.25), refine=True, refine_position=0.3,
          low_factor=0.5, min_cluster=8, hull_grow=0.5, clause_sides=(4, 8), seed=0)


def test_an_empty_set_of_negatives_changes_nothing():
    X, _ = _data()
    a = learn_support(X, EXT, **KW)
    b = learn_support(X, EXT, negatives=np.zeros((0, 2)), **KW)
    assert smtlib.dumps(a) == smtlib.dumps(b)


def test_the_negatives_move_the_boundary_to_the_hazard():
    X, N = _data()
    st0, st1 = {}, {}
    f0 = learn_support(X, EXT, stats=st0, **KW)
    f1 = learn_support(X, EXT, negatives=N, stats=st1, **KW)
    assert f0 is not None and f1 is not None
    true_share = np.pi * R**2 / 4.0
    share0, U = _unsafe_share(f0)
    share1, _ = _unsafe_share(f1)
    # positive-only: about the whole hole of radius R + MARGIN (4 x the hazard's area); with the events the
    # boundary lies between the clean points and the events, nearer the hazard
    assert share0 > 2 * true_share
    assert abs(share1 - true_share) < 0.75 * abs(share0 - true_share)
    truth = np.hypot(*U.T) > R
    assert (f1(U) == truth).mean() > (f0(U) == truth).mean() + 0.02
    # every clean point stays safe within alpha_pos, at most alpha_neg of the events are called safe
    assert (~f1(X)).mean() <= 0.01 and f1(N).mean() <= 0.25
    # the certain negatives are among the negatives the formula was fitted to
    assert st1["n_neg"] >= len(N)


def test_at_most_alpha_of_the_certain_negatives_are_called_safe():
    X, N = _data(n_neg=60)
    for tol in (0.0, 0.1):
        f = learn_support(X, EXT, negatives=N, **dict(KW, tolerance=(0.01, tol), nb=2,
                                                      refine=False, hull_grow=None))
        assert f is not None
        assert f(N).sum() <= np.floor(tol * len(N))


def test_a_few_events_make_a_clause_though_fewer_than_min_cluster():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, size=(600, 2))
    X = X[np.hypot(*X.T) > 0.25]  # a small hole: under min_cluster bootstrapped draws, far from one another
    N = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]])
    f = learn_support(X, EXT, negatives=N, **dict(KW, nb=1, min_cluster=50, decompose=True))
    assert f is not None and not f(N).any()


def test_certain_radius_keeps_the_draws_away_from_the_events():
    X, N = _data()
    from clsafe.support.incremental import in_boxes

    counts = []
    for r in (0.0, 0.2, 1.0):
        st = {}
        learn_support(X, EXT, negatives=N, stats=st, **dict(KW, certain_radius=r, polish=0))
        neg, theta = st["negatives"], st["theta"]
        drawn = neg[: len(neg) - len(N)]
        counts.append(len(drawn))
        assert np.array_equal(neg[-len(N):], N)  # the events are kept, last
        if r > 0:
            assert not in_boxes(drawn, N, (r * theta[0], r * theta[1])).any()
    assert counts[0] > counts[1] >= counts[2]


def test_certain_keep_drops_the_draws_far_from_every_event():
    """certain_keep: only the bootstrapped draws within K theta of an event are kept; a second hole with no event
    is then taken for a gap, and its draws go; without it both holes fill."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, size=(3000, 2))
    X = X[(np.hypot(X[:, 0] - 0.5, X[:, 1]) > 0.3) & (np.hypot(X[:, 0] + 0.5, X[:, 1]) > 0.3)][:600]
    a = rng.uniform(0, 2 * np.pi, 20)
    N = np.c_[0.5 + 0.2 * np.cos(a), 0.2 * np.sin(a)]  # events in the right hole only
    kept = {}
    for keep in (None, 3.0):
        st = {}
        learn_support(X, EXT, negatives=N, stats=st, **dict(KW, certain_keep=keep, polish=0, decompose=True))
        drawn = st["negatives"][: len(st["negatives"]) - len(N)]
        kept[keep] = drawn
        if keep is not None:
            assert np.all(cKDTree(N).query(drawn)[0] <= keep * max(st["theta"]))
    left = lambda D: int((D[:, 0] < -0.35).sum())  # noqa: E731  (the left hole's centre, far from the events)
    assert left(kept[None]) > 0 and left(kept[3.0]) == 0 and len(kept[3.0]) > 0


@pytest.mark.parametrize("bad, needle", [
    (np.zeros((3, 3)), r"negatives must be an \(N, 2\) array"),
    (np.array([[0.1, np.nan]]), "NaN or inf"),
    (np.array([[0.1, np.inf]]), "NaN or inf"),
    (np.array([[0.0, 0.0], [5.0, 0.0]]), "outside the extents"),
])
def test_bad_negatives_name_the_field(bad, needle):
    X, _ = _data(n_pos=100)
    with pytest.raises(ValueError, match=needle):
        learn_support(X, EXT, negatives=bad, timeout=5)
    with pytest.raises(ValueError, match=needle):
        learn_support_in_subareas(X, EXT, negatives=bad, workers=1, progress=False, hops=1)


def test_negatives_and_fixed_negatives_exclude_each_other():
    X, N = _data(n_pos=100)
    with pytest.raises(ValueError, match="not both"):
        learn_support(X, EXT, negatives=N, fixed_negatives=N, timeout=5)


@pytest.mark.parametrize("field, value", [("certain_radius", -1.0), ("certain_radius", float("nan")),
                                          ("certain_fill", "all"), ("certain_keep", 0.0),
                                          ("certain_keep", "3")])
def test_bad_certain_options(field, value):
    with pytest.raises(ValueError, match=field):
        SupportOptions(**{field: value})


def test_a_negative_on_a_clean_position_is_counted_in_one_warning():
    X, N = _data(n_pos=300)
    N2 = np.vstack([N, X[:2]])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        f = learn_support_in_subareas(X, EXT, negatives=N2, workers=1, progress=False, hops=1, rlimit=300_000,
                                      samples_per_area=100, dimension=2.0)
    contra = [w for w in caught if issubclass(w.category, ContradictingNegativesWarning)]
    assert len(contra) == 1 and str(contra[0].message).startswith(f"2 of {len(N2)} negatives")
    assert f is not None  # the learner went on


def test_sub_areas_pass_each_its_own_events():
    X, N = _data(n_pos=600)
    N = N[N[:, 0] > 0]  # the events lie in the right half only
    details = []
    f = learn_support_in_subareas(X, EXT, negatives=N, workers=1, progress=False, hops=1, rlimit=500_000,
                                  samples_per_area=50, details=details)
    assert f.meta["n_negatives"] == len(N)
    per_area = {tuple(d["area"]): d["n_negatives"] for d in details}
    assert sum(per_area.values()) == len(N)
    assert all(n == 0 for a, n in per_area.items() if a[2] <= 0.0)
    assert not f(N).all()
    g = learn_support_in_subareas(X, EXT, workers=1, progress=False, hops=1, rlimit=500_000, samples_per_area=50)
    assert "n_negatives" not in g.meta


def test_the_ceiling_with_negatives_is_at_least_the_positive_only_one():
    # two hazards of radius R: the clean points keep MARGIN from A and touch B's edge, the events lie in B
    A, B = np.array([-0.5, 0.0]), np.array([0.5, 0.0])
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, size=(20_000, 2))
    X = X[(np.hypot(*(X - A).T) > R + MARGIN) & (np.hypot(*(X - B).T) > R)][:4000]
    ang, rad = rng.uniform(0, 2 * np.pi, 60), R * np.sqrt(rng.uniform(0, 1, 60))
    N = B + np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    lay = Layout(np.array([A, B]), R, EXT)
    c0 = coverage_ceiling(X, lay, n=20_000)
    c1 = coverage_ceiling(X, lay, n=20_000, negatives=N)
    assert "radius_neg" not in c0 and c1["n_negatives"] == len(N)
    # positive-only, one radius cannot both close A's margin and keep B's hole; with the events it can
    assert c1["f1"] > c0["f1"] + 0.02
    assert c1["radius_neg"] > 0
