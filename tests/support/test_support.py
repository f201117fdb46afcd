"""Tests of clsafe.support: formulas, SMT-LIB, backends, Algorithms 1-4, scoring, refinement."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from clsafe.envs.layout import Layout
from clsafe.support import (
    Formula,
    create_subsets,
    learn_formula,
    learn_support,
    learn_support_in_subareas,
    learn_supports_adaptive,
    refine_formula,
    score,
    split_train_validation,
    validate,
)
from clsafe.support.adaptive import next_mu
from clsafe.support.backends import MilpCnfSolver, Z3CnfSolver
from clsafe.support.incremental import bootstrap_negatives, complexity_schedule, in_boxes, nn_distance
from clsafe.support.refine import _assign
from clsafe.support.subareas import _CRASH_ENV, select_sample
from clsafe.support import smtlib

# ---------------------------------------------------------------------------------- fixtures


def box_formula(x0, y0, x1, y1, area=None) -> Formula:
    """Safe = outside the box [x0, x1] x [y0, y1]: one clause of four halfspaces."""
    hs = [[-1, 0, -x1], [1, 0, x0], [0, -1, -y1], [0, 1, y0]]  # x >= x1 | x <= x0 | y >= y1 | y <= y0
    return Formula.cnf(hs, [(0, 1, 2, 3)], area=area)


def ring_problem(n=40, seed=0):
    """Positives around the square [-0.3, 0.3]^2, negatives inside it: CNF(1, 4) fits."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, size=(6 * n, 2))
    inner = np.abs(p).max(axis=1) < 0.25
    outer = np.abs(p).max(axis=1) > 0.4
    X = np.vstack([p[outer][:n], p[inner][: n // 4]])
    y = np.concatenate([np.ones(len(p[outer][:n]), bool), np.zeros(len(p[inner][: n // 4]), bool)])
    return X, y


def random_points(n=2000, seed=1, lo=-2, hi=2):
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 2))


@pytest.fixture(scope="module")
def small_layout():
    return Layout(np.array([[-0.6, -0.5], [0.7, 0.6]]), 0.3, (-1.5, -1.5, 1.5, 1.5))


# ---------------------------------------------------------------------------------- Formula


def test_formula_evaluates_cnf_and_union():
    f = box_formula(-0.5, -0.5, 0.5, 0.5)
    pts = np.array([[0, 0], [0.9, 0], [0, -0.7], [0.49, 0.49]])
    assert f(pts).tolist() == [False, True, True, False]
    left = box_formula(-0.5, -0.5, 0.5, 0.5, area=(-1, -1, 0, 1))
    right = Formula.cnf(np.zeros((0, 3)), [], area=(0, -1, 1, 1))  # all safe in its area
    u = Formula.union([left, right])
    assert u(np.array([[-0.2, 0], [0.2, 0], [-0.8, 0], [3, 0]])).tolist() == [False, True, True, False]
    assert u.k == 1 and u.h == 4 and u.clauses_per_area == [1, 0]
    assert Formula(())(pts).tolist() == [False] * 4
    assert "part 0" in str(u) and "OR" in str(u)


def test_formula_rejects_bad_points_and_structure():
    f = box_formula(-0.5, -0.5, 0.5, 0.5)
    with pytest.raises(ValueError, match="NaN"):
        f(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        f(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="halfspace 7"):
        Formula.cnf([[1, 0, 0]], [(7,)])


def test_json_round_trip_is_atomic(tmp_path):
    f = Formula.union([box_formula(-0.5, -0.5, 0.5, 0.5, area=(-1, -1, 0, 1)),
                       box_formula(0.2, 0.1, 0.3, 0.9, area=(0, -1, 1, 1))], meta={"theta": [0.1, 0.1]})
    path = tmp_path / "sub" / "formula.json"
    f.save(path)
    assert os.listdir(path.parent) == ["formula.json"]  # no temp file left behind
    g = Formula.load(path)
    pts = random_points()
    assert np.array_equal(f(pts), g(pts))
    assert g.meta["theta"] == [0.1, 0.1]
    path.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="not a saved Formula"):
        Formula.load(path)


# ---------------------------------------------------------------------------------- SMT-LIB


def _random_formula(seed) -> Formula:
    rng = np.random.default_rng(seed)
    parts = []
    for area in create_subsets((-2, -2, 2, 2), 1.0, rule="thesis"):
        hs = rng.normal(size=(5, 3)) * [1, 1, 0.5]
        hs[0, 0] = 1e-7  # tiny and exponent-notation numbers must survive
        parts.append(Formula.cnf(hs, [(0, 1, 2), (3, 4)], area=area))
    return Formula.union(parts)


def test_smtlib_round_trip_is_exact():
    f = _random_formula(0)
    text = smtlib.dumps(f)
    assert "(declare-fun x () Real)" in text and "(declare-fun y () Real)" in text
    assert text.count("(assert") == 1 and "e-" not in text.split("(assert", 1)[1]
    g = smtlib.loads(text)
    pts = random_points(5000)
    assert np.array_equal(f(pts), g(pts))
    assert (g.k, g.h, g.clauses_per_area) == (f.k, f.h, f.clauses_per_area)
    assert smtlib.dumps(g) == text


def test_z3_evaluation_of_smtlib_equals_numpy():
    import z3

    f = _random_formula(1)
    pts = random_points(60, seed=7)
    expr = z3.parse_smt2_string(smtlib.dumps(f))[0]
    x, y = z3.Real("x"), z3.Real("y")
    got = []
    for px, py in pts:
        val = z3.simplify(z3.substitute(expr, (x, z3.RealVal(repr(float(px)))), (y, z3.RealVal(repr(float(py))))))
        got.append(z3.is_true(val))
    assert got == f(pts).tolist()
    assert any(got) and not all(got)


def test_smtlib_reader_accepts_hand_written_forms():
    text = """; safe outside the unit square, hand-written
    (set-logic QF_LRA) (declare-const x Real) (declare-fun y () Real)
    (assert (or (> x 1) (< x (- 1)) (>= (* 2 y) 2) (<= (+ y 1) 0)))"""
    f = smtlib.loads(text)
    assert f(np.array([[0, 0], [1.5, 0], [0, -1.5]])).tolist() == [False, True, True]
    assert smtlib.loads("(declare-fun x () Real)(declare-fun y () Real)(assert true)")(np.zeros((2, 2))).all()


@pytest.mark.parametrize("text, match", [
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (<= x 1)", "unclosed"),
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (<= z 1))", "unknown variable 'z'"),
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (<= (* x y) 1))", "non-linear"),
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (= x 1))", "equalities"),
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (<= x 1))(assert (<= y 1))", "exactly one"),
    ("(declare-fun x () Real)(declare-fun q () Real)(assert (<= x 1))", "unknown variable 'q'"),
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (<= x -1))", "negative numbers"),
    ("(declare-fun x () Real)(declare-fun y () Real)(assert (<= x 1)))", "unexpected"),
])
def test_smtlib_reader_errors(text, match):
    with pytest.raises(ValueError, match=match):
        smtlib.loads(text)


# ---------------------------------------------------------------------------------- backends


@pytest.mark.parametrize("backend", ["z3", "milp"])
def test_backends_fit_the_same_small_problems(backend):
    X, y = ring_problem(n=24)
    f = learn_formula(X, y, k=1, h=4, backend=backend, timeout=30, seed=0)
    assert f is not None
    assert np.array_equal(f(X), y)
    # two separate unsafe squares need two clauses
    X2 = np.vstack([X - [2, 0], X + [2, 0]])
    y2 = np.concatenate([y, y])
    assert learn_formula(X2, y2, k=1, h=4, backend=backend, timeout=30) is None
    f2 = learn_formula(X2, y2, k=2, h=8, backend=backend, timeout=60, seed=0)
    assert f2 is not None and np.array_equal(f2(X2), y2)


@pytest.mark.parametrize("backend", ["z3", "milp"])
def test_impossible_problem_gives_none(backend):
    # a negative between two positives on a line cannot be cut off by one halfspace
    X = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    y = np.array([True, False, True])
    assert learn_formula(X, y, k=1, h=1, backend=backend, timeout=10) is None


def test_milp_zero_filled_answer_is_rejected():
    # HiGHS' user_limit leaves zero-filled variables: the re-check must refuse them
    X, y = ring_problem()
    s = MilpCnfSolver(1, 4)
    s.add(X, y)
    res = s._checked(np.zeros((4, 3)), [(0, 1, 2, 3)], time.monotonic())
    assert res.status == "unknown" and res.halfspaces is None


def test_milp_time_limit_without_solution_is_no_formula():
    X, y = ring_problem(n=120, seed=3)
    X = np.vstack([X - [2, 0], X + [2, 0], X + [0, 2]])
    y = np.concatenate([y, y, y])
    # a limit far below any solve: the answer is "no formula", deterministically (HiGHS never reports one)
    assert learn_formula(X, y, k=3, h=12, backend="milp", timeout=1e-6) is None
    s = MilpCnfSolver(3, 12)
    s.add(X, y)
    res = s.solve(1e-6)
    assert res.status == "unknown" and res.halfspaces is None and res.clauses is None
    # and the same call with time to spare finds a formula on the single ring, so None above is the limit's doing
    X1, y1 = ring_problem()
    f = learn_formula(X1, y1, k=1, h=4, backend="milp", timeout=60)
    assert f is not None and np.array_equal(f(X1), y1)


def test_z3_symmetry_breaking_keeps_answers_correct():
    X, y = ring_problem()
    s = Z3CnfSolver(2, 5, symmetries="hv")
    s.add(X, y)
    res = s.solve(20)
    assert res.status == "sat"
    assert np.array_equal(Formula.cnf(res.halfspaces, res.clauses)(X), y)


# ---------------------------------------------------------------------------------- Algorithm 2 pieces


def test_eq_4_5_distance_and_boxes():
    g = np.stack(np.meshgrid(np.linspace(0, 1, 11), np.linspace(0, 1, 11)), -1).reshape(-1, 2)
    assert nn_distance(g, (0, 0, 1, 1)) == pytest.approx(0.1)
    assert nn_distance(g * 2, (0, 0, 2, 2)) == pytest.approx(0.1)  # normalised for the domain
    neg = bootstrap_negatives(g[g[:, 0] < 0.5], (0, 0, 1, 1), (0.05, 0.05), 500, np.random.default_rng(0))
    assert len(neg) > 100 and not in_boxes(neg, g[g[:, 0] < 0.5], (0.05, 0.05)).any()


def test_eq_4_8_schedule_order():
    sched = complexity_schedule(1, 4, 3, 1)
    first = [next(sched) for _ in range(6)]
    assert first == [(1, 4), (1, 5), (1, 6), (1, 7), (2, 4), (1, 8)]


def test_eq_4_7_mu_updates():
    hist = [1.5]
    assert next_mu(1.5, True, hist) == 0.75
    hist.append(0.75)
    assert next_mu(0.75, False, hist) == pytest.approx(1.125)
    hist.append(1.125)
    assert next_mu(1.125, True, hist) == pytest.approx(0.9375)
    assert next_mu(1.5, False, [1.5, 0.75]) == 3.0


def test_learn_support_is_deterministic_and_fits(small_layout):
    X = small_layout.sample_safe(150, 0)
    st = {}
    f = learn_support(X, small_layout.extents, mu=1.0, timeout=20, nb=3, seed=3, stats=st)
    assert f is not None and st["status"] == "found"
    assert f(X).mean() >= 0.8  # tolerance 0.2 on the positives
    g = learn_support(X, small_layout.extents, mu=1.0, timeout=20, nb=3, seed=3)
    assert smtlib.dumps(f) == smtlib.dumps(g)


def test_learn_support_respects_its_timeout():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(300, 2))  # uniform data, tiny theta: many scattered negatives, hard
    st = {}
    t0 = time.monotonic()
    f = learn_support(X, (-1, -1, 1, 1), mu=0.3, timeout=0.2, nb=10, tolerance=0.0, seed=0, stats=st)
    # a generous limit (a loaded 2-core machine included), marked as such: the deadline is honoured, not exact
    assert time.monotonic() - t0 < 0.2 + 60.0
    # no CNF covers 300 scattered points against their many negatives within 0.2 s: deterministically none
    assert f is None and st["status"] == "timeout"


def test_adaptive_returns_formulas_with_theta_and_validation_picks_one():
    area = (0.0, 0.0, 1.5, 1.5)
    lay = Layout(np.array([[0.75, 0.75]]), 0.3, area)
    pool = lay.sample_safe(600, 1)
    s_idx = select_sample(pool, 200, np.random.default_rng(0), "spread")  # even coverage: small Eq. 4.5 d
    X, V = pool[s_idx], np.delete(pool, s_idx, axis=0)
    hist = []
    cands = learn_supports_adaptive(X, area, mu0=1.0, hops=2, timeout=10, nb=5, tolerance=(0.01, 0.25), seed=0,
                                    history=hist, low_factor=0.5)
    assert len(hist) == 2 and cands
    for f, theta in cands:
        assert len(theta) == 2 and theta[0] > 0
    allsafe = (Formula.cnf(np.zeros((0, 3)), []), cands[0][1])
    best, theta, scores = validate(cands + [allsafe], V, area, theta="V")
    assert len(scores) == len(cands) + 1
    assert scores[-1]["false_positive_area"] == 1.0  # all-safe covers the whole complement of W
    assert best is not allsafe[0]
    assert score(best, lay, n=5000)["f1"] > 0.8
    assert score(allsafe[0], lay, n=5000)["f1"] < 0.5
    assert validate([], V, area) == (None, None, [])


# ---------------------------------------------------------------------------------- sub-areas


def test_create_subsets_rules():
    assert len(create_subsets((-1.5, -1.5, 1.5, 1.5), 1, rule="thesis")) == 4  # the thesis's reported M
    assert len(create_subsets((-2.5, -2.5, 2.5, 2.5), 1, rule="thesis")) == 16
    assert len(create_subsets((-1.5, -1.5, 1.5, 1.5), 1)) == 9  # Algorithm 4 as printed (default)
    assert len(create_subsets((-2.5, -2.5, 2.5, 2.5), 1)) == 25
    assert create_subsets((0, 0, 0.5, 0.5), 1) == [(0, 0, 0.5, 0.5)]
    areas = create_subsets((-2.5, -2.5, 2.5, 2.5), 1)
    assert sum((a[2] - a[0]) * (a[3] - a[1]) for a in areas) == pytest.approx(25)


def test_subareas_same_result_for_one_and_two_workers(small_layout):
    X = small_layout.sample_safe(4 * 180, 2)
    # a budget no solver call comes near: results that hit a time limit may differ (backends doc)
    kw = dict(samples_per_area=60, hops=1, timeout=20, seed=5, progress=False, rule="thesis", mu0=1.5)
    details = []
    f1 = learn_support_in_subareas(X, small_layout.extents, workers=1, details=details, **kw)
    f2 = learn_support_in_subareas(X, small_layout.extents, workers=2, **kw)
    assert len(f1.parts) == 4
    assert all(h["status"] != "timeout" for d in details for h in d["history"])
    assert smtlib.dumps(f1) == smtlib.dumps(f2)
    assert f1.meta["failed_areas"] == [] and f1.meta == f2.meta


def test_killed_worker_is_reported(small_layout, monkeypatch):
    X = small_layout.sample_safe(4 * 60, 2)
    monkeypatch.setenv(_CRASH_ENV, "1")
    with pytest.raises(RuntimeError, match="worker process died"):
        learn_support_in_subareas(X, small_layout.extents, samples_per_area=20, hops=1, timeout=3, workers=2,
                                  progress=False, rule="thesis")


def test_small_subarea_warns_and_uses_what_it_has(small_layout):
    X = small_layout.sample_safe(4 * 30, 4)
    with pytest.warns(RuntimeWarning, match="fewer than samples_per_area"):
        f = learn_support_in_subareas(X, small_layout.extents, samples_per_area=100, hops=1, timeout=3,
                                      workers=1, progress=False, rule="thesis")
    assert len(f.parts) == 4


# ---------------------------------------------------------------------------------- scoring, refinement


def test_score_against_ground_truth(small_layout):
    perfect = score(small_layout.is_safe, small_layout, n=5000, seed=0)
    assert perfect["f1"] == 1.0 and perfect["recall_neg"] == 1.0 and perfect["precision_neg"] == 1.0
    allsafe = score(lambda p: np.ones(len(p), bool), small_layout, n=5000, seed=0)
    assert allsafe["recall_neg"] == 0.0 and allsafe["f1"] < 0.5
    c = allsafe["counts"]
    assert c["tp_pos"] + c["tp_neg"] + c["false_safe"] + c["false_unsafe"] == 5000
    assert score(small_layout.is_safe, small_layout, n=1000, seed=3) == score(small_layout.is_safe, small_layout,
                                                                                n=1000, seed=3)


def test_refinement_keeps_labels_and_widens_the_margin():
    X, y = ring_problem(n=80)
    f = learn_formula(X, y, k=1, h=4, timeout=30)
    g = refine_formula(f, X[y], X[~y], position=0.5)
    assert np.array_equal(g(X), y)

    # per halfspace: the points it must keep (T) and reject (F) are now equally far from it (max margin)
    T, F = _assign(f.parts[0], X[y], X[~y])
    gaps_before, gaps_after = [], []
    for j, (t, fl) in enumerate(zip(T, F)):
        if not (t and fl):
            continue
        for form, gaps in ((f, gaps_before), (g, gaps_after)):
            row = form.parts[0].halfspaces[j]
            sd = (X @ row[:2] - row[2]) / np.linalg.norm(row[:2])
            d_t, d_f = (-sd[y][t]).min(), sd[~y][fl].min()
            gaps.append((d_t, d_f))
    assert gaps_after
    for (bt, bf), (at, af) in zip(gaps_before, gaps_after):
        assert at + af >= bt + bf - 1e-6  # the max-margin gap is at least the solver's
        assert at == pytest.approx(af, rel=1e-3, abs=1e-4)  # and the boundary sits midway


# ---------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("call, match", [
    (lambda X, e: learn_support(np.vstack([X, [[np.nan, 0]]]), e), "NaN"),
    (lambda X, e: learn_support(np.zeros((0, 2)), e), "empty"),
    (lambda X, e: learn_support(X + 5, e), "outside the extents"),
    (lambda X, e: learn_support(X, e, timeout=0), "timeout"),
    (lambda X, e: learn_support(X, e, timeout=-1), "timeout"),
    (lambda X, e: learn_support(X, e, backend="gurobi"), "backend"),
    (lambda X, e: learn_supports_adaptive(X, e, hops=0), "hops"),
    (lambda X, e: learn_support_in_subareas(X, e, samples_per_area=0), "samples_per_area"),
    (lambda X, e: learn_support_in_subareas(X, e, dimension=0), "dimension"),
    (lambda X, e: learn_support_in_subareas(X, e, workers=0), "workers"),
    (lambda X, e: split_train_validation(X, len(X) + 1), "larger than the data"),
    (lambda X, e: create_subsets((1, 0, 0, 1)), "xmin < xmax"),
    (lambda X, e: learn_formula(X, np.ones(3, bool), 1, 4), "one entry per example"),
    (lambda X, e: learn_formula(X, np.ones(len(X), bool), 0, 4), "k and h"),
])
def test_bad_input_raises_clear_errors(call, match, small_layout):
    X = small_layout.sample_safe(50, 0)
    with pytest.raises(ValueError, match=match):
        call(X, small_layout.extents)


def test_score_rejects_bad_n(small_layout):
    with pytest.raises(ValueError, match="n must be"):
        score(small_layout.is_safe, small_layout, n=0)


def test_import_does_not_pull_torch():
    code = "import sys, clsafe.support; assert 'torch' not in sys.modules; assert 'cvxpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
