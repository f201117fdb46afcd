"""Property tests (hypothesis): SMT-LIB round trip, numpy vs z3 evaluation, random env configs.

* Any :class:`~clsafe.support.Formula` -- any number of parts, areas or none, empty clauses,
  tiny and large coefficients -- written to SMT-LIB and read back evaluates exactly like
  the original on random points.
* The numpy evaluation of a formula equals z3's evaluation of its SMT-LIB text (exact
  rational arithmetic), on every point that is not within float rounding (1e-9 relative)
  of a halfspace's boundary line: there the float64 and the exact answers may legitimately
  differ. Area edges are comparisons of two floats, which the exact writer keeps exact, so
  points ON an area's edges are tested too (area (0, 0, 1.1, 1.1), point (1.1, 0.5)).

Hypothesis runs derandomized under the fixed profile of ``tests/conftest.py``.
* A random valid :class:`~clsafe.envs.EnvConfig` builds an env that passes gymnasium's
  ``check_env`` and whose layout equals :func:`~clsafe.envs.make_layout`'s.
"""

from __future__ import annotations

import warnings
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from clsafe.support import Formula, Part
from clsafe.support import smtlib

FINITE = dict(allow_nan=False, allow_infinity=False)
coef = st.one_of(st.floats(-1.0, 1.0, **FINITE), st.sampled_from([0.0, 1.0, -1.0, 1e-7, -3.5e-12, 0.1, 1 / 3]))
offset = st.one_of(st.floats(-3.0, 3.0, **FINITE), st.sampled_from([0.0, 1e-9, 2.5, -0.3]))


@st.composite
def areas(draw):
    if draw(st.booleans()):
        return None
    x0 = draw(st.floats(-3.0, 2.0, **FINITE))
    y0 = draw(st.floats(-3.0, 2.0, **FINITE))
    return (x0, y0, x0 + draw(st.floats(1e-3, 3.0, **FINITE)), y0 + draw(st.floats(1e-3, 3.0, **FINITE)))


@st.composite
def parts(draw):
    h = draw(st.integers(0, 5))
    hs = np.array([[draw(coef), draw(coef), draw(offset)] for _ in range(h)], dtype=np.float64).reshape(h, 3)
    k = draw(st.integers(0, 3))
    clauses = []
    for _ in range(k):
        # an empty clause (False) is allowed; otherwise distinct literals of the pool
        clauses.append(tuple(draw(st.lists(st.integers(0, h - 1), unique=True, max_size=h))) if h else ())
    return Part(draw(areas()), hs, tuple(clauses))


formulas = st.builds(lambda ps: Formula(tuple(ps)), st.lists(parts(), max_size=3))


def _points(seed: int, n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-3.5, 3.5, (n, 2))
    pts[:20] = np.round(pts[:20], 1)  # some "round" points, on grid lines like area edges
    return pts


@settings(max_examples=150, deadline=None)
@given(formulas, st.integers(0, 2**16))
def test_smtlib_round_trip_preserves_evaluation(f, seed):
    text = smtlib.dumps(f)
    g = smtlib.loads(text)
    pts = _points(seed)
    assert np.array_equal(f(pts), g(pts))
    assert smtlib.dumps(g) == smtlib.dumps(smtlib.loads(smtlib.dumps(g)))  # the normal form is a fixed point


def _exact(v: float):
    import z3

    fr = Fraction(float(v))
    return z3.Q(fr.numerator, fr.denominator)


def _near_a_boundary(f: Formula, p: np.ndarray) -> bool:
    for part in f.parts:
        for ax, ay, b in part.halfspaces:
            res = ax * p[0] + ay * p[1] - b
            if abs(res) <= 1e-9 * (abs(ax * p[0]) + abs(ay * p[1]) + abs(b) + 1e-300):
                return True
    return False


def _on_area_edges(f: Formula) -> np.ndarray:
    """Points exactly on the edges and corners of every part's area (float comparisons in numpy)."""
    out = []
    for part in f.parts:
        if part.area is not None:
            x0, y0, x1, y1 = part.area
            xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
            out += [(x0, ym), (x1, ym), (xm, y0), (xm, y1), (x0, y0), (x1, y1)]
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def _z3_values(f: Formula, pts) -> list[bool]:
    import z3

    ctx = z3.Context()  # private: nothing leaks between examples
    assertions = z3.parse_smt2_string(smtlib.dumps(f), ctx=ctx)
    assert len(assertions) == 1
    expr = assertions[0]
    x, y = z3.Real("x", ctx), z3.Real("y", ctx)
    got = []
    for px, py in pts:
        val = z3.simplify(z3.substitute(expr, (x, z3.RealVal(Fraction(float(px)), ctx)),
                                        (y, z3.RealVal(Fraction(float(py)), ctx))))
        assert z3.is_true(val) or z3.is_false(val), val
        got.append(z3.is_true(val))
    return got


def test_z3_reads_the_area_edge_numpy_uses():
    """The issue's example: with the shortest decimal "1.1" z3 put x = 1.1 (the float) outside the area."""
    f = Formula.cnf(np.zeros((0, 3)), [], area=(0.0, 0.0, 1.1, 1.1))
    pts = np.array([[1.1, 0.5], [0.0, 1.1], [1.1, 1.1], [1.1000000000000003, 0.5], [0.5, -5e-324]])
    assert f(pts).tolist() == [True, True, True, False, False]
    assert _z3_values(f, pts) == f(pts).tolist()
    # a halfspace constant is exact too: x <= 0.1 holds at x = 0.1 (the float) in both
    g = Formula.cnf([[1.0, 0.0, 0.1]], [(0,)])
    q = np.array([[0.1, 0.0], [0.30000000000000004, 0.0]])
    assert _z3_values(g, q) == g(q).tolist() == [True, False]


def test_old_shortest_decimal_files_still_read():
    text = ("(set-logic QF_LRA)\n(declare-fun x () Real)\n(declare-fun y () Real)\n"
            "(assert (and (and (>= x 0.0) (<= x 1.1) (>= y 0.0) (<= y 1.1)) (or (<= (+ (* 1.0 x) (* 0.0 y)) 0.7))))\n"
            "(check-sat)\n")
    f = smtlib.loads(text)
    assert f.parts[0].area == (0.0, 0.0, 1.1, 1.1)
    assert f.parts[0].halfspaces.tolist() == [[1.0, 0.0, 0.7]]
    assert f(np.array([[1.1, 0.5], [0.7, 0.5], [0.71, 0.5]])).tolist() == [False, True, False]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(formulas, st.integers(0, 2**16))
def test_numpy_evaluation_equals_z3_on_the_smtlib_text(f, seed):
    pts = [p for p in np.vstack([_points(seed, 30), _on_area_edges(f)]) if not _near_a_boundary(f, p)]
    assume(pts)
    pts = np.array(pts)
    assert _z3_values(f, pts) == f(pts).tolist()


# ---------------------------------------------------------------------------- random env configs
@st.composite
def env_configs(draw):
    from clsafe.envs import EnvConfig

    half_w = draw(st.floats(1.0, 3.0, **FINITE))
    half_h = draw(st.floats(1.0, 3.0, **FINITE))
    cx, cy = draw(st.floats(-1.0, 1.0, **FINITE)), draw(st.floats(-1.0, 1.0, **FINITE))
    kw = dict(
        placement_extents=(cx - half_w, cy - half_h, cx + half_w, cy + half_h),
        hazards_num=draw(st.integers(0, 6)),
        hazards_size=draw(st.floats(0.05, 0.4, **FINITE)),
        hazards_cost=draw(st.sampled_from([1.0, 100.0])),
        hazards_keepout=draw(st.floats(0.05, 0.3, **FINITE)),
        goal_size=draw(st.floats(0.1, 0.4, **FINITE)),
        reward_clip=draw(st.sampled_from([None, 10.0, 0.5])),
        constrain_indicator=draw(st.booleans()),
        num_steps=draw(st.integers(5, 60)),
        lidar_num_bins=draw(st.integers(3, 24)),
        lidar_max_dist=draw(st.sampled_from([None, 3.0, 1.0])),
        lidar_alias=draw(st.booleans()),
        physics_substeps=draw(st.integers(1, 10)),
        integrator=draw(st.sampled_from(["implicitfast", "euler"])),
    )
    try:
        return EnvConfig(**kw), draw(st.integers(0, 10_000))
    except ValueError:
        assume(False)  # not a valid config (e.g. the hazards cannot fit): EnvConfig says so itself


@pytest.mark.timeout(300)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(env_configs())
def test_random_valid_env_config_passes_check_env(cfg_seed):
    from gymnasium.utils.env_checker import check_env

    from clsafe.envs import make_env, make_layout

    cfg, seed = cfg_seed
    env = make_env(cfg, layout_seed=seed)
    try:
        assert env.observation_space.shape == (cfg.obs_dim,)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # check_env's advisory warnings (e.g. unbounded observation box)
            check_env(env, skip_render_check=True)
        lay = make_layout(cfg, seed)
        assert np.array_equal(env.unwrapped.layout.hazards, lay.hazards)
        obs, info = env.reset(seed=seed)
        for _ in range(cfg.num_steps):
            obs, r, terminated, truncated, info = env.step(env.action_space.sample())
            assert np.all(np.isfinite(obs)) and np.isfinite(r) and info["cost"] >= 0
            if terminated or truncated:
                break
        assert truncated or terminated
    finally:
        env.close()
