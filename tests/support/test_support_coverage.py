"""Coverage: positions beyond S that veto bootstrapped negatives, and the data's coverage ceiling."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from clsafe.envs import make_layout
from clsafe.support import coverage_ceiling, learn_support, learn_support_in_subareas, score
from clsafe.support.incremental import bootstrap_negatives, in_boxes


def test_coverage_vetoes_negatives_without_becoming_examples():
    rng = np.random.default_rng(0)
    X = rng.uniform((0, 0), (0.5, 1), size=(200, 2))  # S covers the left half only
    cover = rng.uniform((0.5, 0), (1, 1), size=(200, 2))  # further positions on the right half
    theta = (0.08, 0.08)
    plain = bootstrap_negatives(X, (0, 0, 1, 1), theta, 2000, np.random.default_rng(1))
    vetoed = bootstrap_negatives(X, (0, 0, 1, 1), theta, 2000, np.random.default_rng(1), coverage=cover)
    assert (plain[:, 0] > 0.6).sum() > 500  # without coverage the right half fills with negatives
    assert not in_boxes(vetoed, cover, theta).any() and not in_boxes(vetoed, X, theta).any()
    # the same draws, only fewer kept: the veto removes, it never adds
    assert len(vetoed) < len(plain) and {tuple(p) for p in vetoed} <= {tuple(p) for p in plain}


def test_coverage_makes_an_unvisited_but_recorded_region_safe():
    rng = np.random.default_rng(3)
    X = rng.uniform((0, 0), (0.5, 1), size=(150, 2))
    cover = rng.uniform((0.5, 0), (1, 1), size=(300, 2))
    probe = rng.uniform((0.6, 0.1), (0.9, 0.9), size=(400, 2))
    f_plain = learn_support(X, (0, 0, 1, 1), mu=1.5, timeout=20, seed=0, decompose=True, min_cluster=8)
    f_cov = learn_support(X, (0, 0, 1, 1), mu=1.5, timeout=20, seed=0, decompose=True, min_cluster=8, coverage=cover)
    assert f_plain is not None and f_cov is not None
    assert f_plain(probe).mean() < 0.5  # S alone: the right half is "unsafe" (no data)
    assert f_cov(probe).mean() > 0.95  # the recorded positions there keep it safe
    assert f_cov(X).mean() >= 0.8


def test_subarea_coverage_modes_and_bad_value():
    rng = np.random.default_rng(0)
    X = rng.uniform((-1, -1), (1, 1), size=(2000, 2))  # ~500 per sub-area: S 60, V 120, the rest beyond
    ok = {}
    for mode in ("sample", "rest", "all"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = learn_support_in_subareas(X, (-1, -1, 1, 1), samples_per_area=60, workers=1, hops=1, timeout=5,
                                          progress=False, coverage=mode)
        ok[mode] = f(X).mean()
    assert ok["all"] >= ok["rest"] >= ok["sample"] - 0.02 and ok["all"] > 0.97
    with pytest.raises(ValueError, match="coverage must be"):
        learn_support_in_subareas(X, (-1, -1, 1, 1), coverage="everything", progress=False)


def test_coverage_ceiling_prefers_the_data_that_show_more():
    layout = make_layout("PointGoal1", 0)
    uniform = layout.sample_safe(3000, rng=0)
    # an agent that never visits the right third: no radius recovers that region (a uniform margin
    # around the hazards, by contrast, is what the oracle radius can give back)
    partial = coverage_ceiling(uniform[uniform[:, 0] < 0.5], layout, n=20_000)
    full = coverage_ceiling(uniform, layout, n=20_000)
    assert 0.85 < full["f1"] <= 1.0 and partial["f1"] < full["f1"] - 0.05
    assert full["radius"] > 0 and len(full["curve"]) == 34
    # the ceiling's own prediction, rebuilt by hand, gives the score it reports
    from scipy.spatial import cKDTree

    tree = cKDTree(uniform)
    again = score(lambda p: tree.query(p)[0] <= full["radius"], layout, n=20_000, seed=0)
    assert again["f1"] == pytest.approx(full["f1"])
    with pytest.raises(ValueError, match="radii"):
        coverage_ceiling(uniform, layout, radii=[0.1, -1.0])


def test_subarea_veto_sets_keep_or_include_the_validation_points(monkeypatch):
    import clsafe.support.subareas as sub

    seen = {}

    def capture(task):
        seen[task["index"]] = task
        return {"index": task["index"], "seconds": 0.0, "history": [], "n_candidates": 0, "scores": [],
                "theta": None, "part": None, "meta": None}

    monkeypatch.setattr(sub, "_learn_area", capture)
    X = np.random.default_rng(0).uniform((-1, -1), (1, 1), size=(2000, 2))
    as_set = lambda a: {tuple(p) for p in np.asarray(a)}  # noqa: E731
    for mode in ("sample", "rest", "all"):
        seen.clear()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            learn_support_in_subareas(X, (-1, -1, 1, 1), samples_per_area=60, workers=1, progress=False, coverage=mode)
        assert len(seen) == 4
        for t in seen.values():
            S, V, veto = as_set(t["S"]), as_set(t["V"]), as_set(t["adaptive"].get("coverage", []))
            assert not veto & S
            if mode == "sample":
                assert not veto
            elif mode == "rest":  # the spare points only: V_j stays held out for Algorithm 3
                assert veto and not veto & V
            else:  # every other point of the sub-area, V_j included
                assert V <= veto


def test_every_learner_default_enters_the_key():
    from clsafe import pipeline

    keyed = pipeline.learner_defaults(learn_support, learn_support_in_subareas)
    assert keyed["learn_support.coverage"] is None
    assert keyed["learn_support_in_subareas.coverage"] == "rest"  # a changed default changes the key
