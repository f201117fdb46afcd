"""Bad input: every entry point rejects nonsense with a clear exception, quickly.

One parametrised test over more than 30 bad inputs: the env config, trajectory datasets,
support-learning parameters, penalty parameters, ``book.toml`` and SMT-LIB import. Each
must raise the expected exception type with a message naming the field or the offending
text (``match=``), within a few seconds (no hang), and the exception must be raised by
clsafe's own code -- never an obscure error from deep inside numpy, z3, MuJoCo or tomllib.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import clsafe
from clsafe.book import BookError, load_book
from clsafe.envs import EnvConfig, make_env, make_layout
from clsafe.support import (
    Formula,
    create_subsets,
    learn_formula,
    learn_support,
    learn_support_in_subareas,
    learn_supports_adaptive,
    score,
)
from clsafe.trajectories import TrajectoryDataset
from clsafe.support import smtlib

PKG = Path(clsafe.__file__).resolve().parent
EXT = (-1.5, -1.5, 1.5, 1.5)
META = {"extents": list(EXT), "record_every": 5, "n_episodes": 2}


def _pts(n=50, seed=0):
    return np.random.default_rng(seed).uniform(-1.4, 1.4, (n, 2))


def _ds(positions=None, episode=None, steps=None, meta=None):
    p = _pts(6) if positions is None else positions
    ep = np.zeros(len(p), np.int64) if episode is None else episode
    st = np.arange(1, len(p) + 1) if steps is None else steps
    return TrajectoryDataset(p, ep, st, META if meta is None else meta)


def _save_empty(tmp: Path) -> Path:
    ds = _ds(np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64))
    return ds.save(tmp / "empty.npz")


def _npz_without_format(tmp: Path) -> Path:
    np.savez(tmp / "other.npz", positions=_pts(4))
    return tmp / "other.npz"


def _env(**over):
    return make_env("PointGoal1", layout_seed=0, **over)


F_HALF = Formula.cnf(np.array([[1.0, 0.0, 0.5]]), ((0,),))  # safe where x <= 0.5


class _OverXZ:
    """A formula-like callable over (x, z): the neighbourhood penalty must refuse it."""

    variables = ("x", "z")

    def __call__(self, p):
        return np.ones(len(p), bool)


def _penalty(P=0.1, formula=F_HALF, d_s=0.02):
    from clsafe.penalty import NeighbourhoodPenalty

    return NeighbourhoodPenalty(_env(), formula, d_s, P=P)


def _penalty_step(formula):
    """A formula that fails on (x, y) rows is reported at the first step, naming the formula."""
    env = _penalty(formula=formula)
    env.reset(seed=0)
    return env.step(env.action_space.sample())


# ---------------------------------------------------------------------------- book.toml
CHAPTER = '{ file = "00_a.ipynb", timeout = 60 }'
GOOD_TOML = f"""
[book]
title = "T"
src = "notebooks"
[clsafe]
chapters = [{CHAPTER}]
[clsafe.defaults]
seeds = [0]
total_timesteps = 100
[clsafe.profiles.standard]
description = "d"
[clsafe.profiles.smoke]
description = "s"
total_timesteps = 10
"""


def _book(tmp: Path, text: str):
    (tmp / "notebooks").mkdir(exist_ok=True)
    (tmp / "notebooks" / "00_a.ipynb").write_text("{}")
    (tmp / "book.toml").write_text(text)
    return load_book(tmp / "book.toml")


def _smt(body: str, decls: str = "(declare-fun x () Real)\n(declare-fun y () Real)\n") -> Formula:
    return smtlib.loads(f"(set-logic QF_LRA)\n{decls}(assert {body})\n(check-sat)\n")


# ---------------------------------------------------------------------------- the cases
# (id, call(tmp_path), exception, match)
CASES = [
    # --- env config (EnvConfig / make_env)
    ("env-negative-hazards", lambda t: EnvConfig(hazards_num=-1), ValueError, r"hazards_num must be an integer >= 0"),
    ("env-zero-hazard-size", lambda t: EnvConfig(hazards_size=0.0), ValueError, r"hazards_size must be > 0"),
    ("env-nan-timestep", lambda t: EnvConfig(timestep=math.nan), ValueError, r"timestep must be finite"),
    ("env-inverted-extents", lambda t: EnvConfig(placement_extents=(1, 1, -1, -1)), ValueError,
     r"placement_extents must satisfy xmin < xmax"),
    ("env-short-extents", lambda t: EnvConfig(placement_extents=(0, 0, 1)), ValueError, r"placement_extents must be 4"),
    ("env-integrator", lambda t: EnvConfig(integrator="rk4"), ValueError, r"integrator must be one of"),
    ("env-overfull", lambda t: EnvConfig(hazards_num=100), ValueError, r"hazards cannot fit.*hazards_num=100"),
    ("env-location-outside", lambda t: EnvConfig(hazards_locations=[(5.0, 5.0)]), ValueError,
     r"hazards_locations rows \[0\] lie outside placement_extents"),
    ("env-unknown-preset", lambda t: make_env("PointGoal9"), ValueError, r"unknown environment preset 'PointGoal9'"),
    ("env-unknown-field", lambda t: make_env("PointGoal1", hazard_size=0.2), ValueError,
     r"unknown EnvConfig field\(s\) \['hazard_size'\]"),
    ("env-bool-steps", lambda t: make_env("PointGoal1", num_steps=True), ValueError, r"num_steps must be an integer"),
    ("env-render-mode", lambda t: make_env("PointGoal1", render_mode="human"), ValueError, r"render_mode"),
    ("env-layout-seed", lambda t: make_layout("PointGoal1", "zero"), ValueError, r"layout_seed"),
    # --- trajectory datasets
    ("traj-wrong-shape", lambda t: _ds(np.zeros((4, 3))), ValueError, r"positions must have shape \(M, 2\), got \(4, 3\)"),
    ("traj-nan", lambda t: _ds(np.array([[0.0, 0.0], [np.nan, 1.0]])), ValueError, r"positions contain 1 NaN"),
    ("traj-episode-shape", lambda t: _ds(episode=np.zeros(2, np.int64)), ValueError, r"episode must have shape \(6,\)"),
    ("traj-float-steps", lambda t: _ds(steps=np.linspace(1, 2, 6)), ValueError, r"steps must hold integers"),
    ("traj-no-extents", lambda t: _ds(meta={"record_every": 5}), ValueError, r"metadata must contain 'extents'"),
    ("traj-empty-file", lambda t: TrajectoryDataset.load(_save_empty(t)), ValueError, r"empty.npz holds no positions"),
    ("traj-not-npz", lambda t: TrajectoryDataset.load(_write(t / "x.npz", b"hello")), ValueError,
     r"x.npz is not a clsafe trajectory file"),
    ("traj-foreign-npz", lambda t: TrajectoryDataset.load(_npz_without_format(t)), ValueError, r"no 'format' entry"),
    ("traj-missing-file", lambda t: TrajectoryDataset.load(t / "nope.npz"), FileNotFoundError, r"no trajectory file at"),
    ("traj-save-suffix", lambda t: _ds().save(t / "data.txt"), ValueError, r"must end in .npz, got 'data.txt'"),
    ("traj-S-too-large", lambda t: _ds().sample(100), ValueError, r"only 6 clean positions.*S=100"),
    ("traj-S-zero", lambda t: _ds().sample(0), ValueError, r"S must be an integer >= 1"),
    ("traj-no-ds", lambda t: _ds(_pts(3), np.arange(3)).step_distance(), ValueError, r"d_s needs two recorded positions"),
    # --- support learning
    ("support-nan-rows", lambda t: learn_support(np.array([[0.0, 0.0], [np.nan, 0.1]]), EXT, timeout=5), ValueError,
     r"X has 1 rows with NaN"),
    ("support-empty-X", lambda t: learn_support_in_subareas(np.zeros((0, 2)), EXT, timeout=5, progress=False),
     ValueError, r"X is empty"),
    ("support-outside", lambda t: learn_support(np.array([[0.0, 0.0], [3.0, 0.0]]), EXT, timeout=5), ValueError,
     r"X has 1 points outside the extents"),
    ("support-zero-timeout", lambda t: learn_support_in_subareas(_pts(), EXT, timeout=0, progress=False), ValueError,
     r"timeout must be a positive"),
    ("support-nan-timeout", lambda t: learn_supports_adaptive(_pts(), EXT, timeout=math.nan), ValueError,
     r"timeout must be a positive"),
    ("support-samples-per-area", lambda t: learn_support_in_subareas(_pts(), EXT, samples_per_area=1, progress=False),
     ValueError, r"samples_per_area must be an integer >= 2"),
    ("support-dimension", lambda t: create_subsets(EXT, dimension=0), ValueError, r"dimension must be a positive"),
    ("support-workers", lambda t: learn_support_in_subareas(_pts(), EXT, workers=0, progress=False), ValueError,
     r"workers must be an integer >= 1"),
    ("support-hops", lambda t: learn_supports_adaptive(_pts(), EXT, hops=0), ValueError, r"hops must be >= 1"),
    ("support-backend", lambda t: learn_formula(_pts(4), [1, 1, 0, 0], 1, 4, backend="cplex"), ValueError,
     r"backend must be one of \('z3', 'milp'\), got 'cplex'"),
    ("support-labels", lambda t: learn_formula(_pts(4), [1, 0], 1, 4), ValueError, r"labels must have one entry"),
    ("support-k-zero", lambda t: learn_formula(_pts(4), [1, 1, 0, 0], 0, 4), ValueError, r"k and h must be >= 1"),
    ("support-bad-extents", lambda t: learn_support(_pts(), (0, 0, 0, 1), timeout=5), ValueError,
     r"extents must satisfy xmin < xmax"),
    ("support-score-n", lambda t: score(F_HALF, make_layout("PointGoal1", 0), n=0), ValueError, r"n must be a positive"),
    # --- penalty
    ("penalty-negative-P", lambda t: _penalty(P=-0.1), ValueError, r"P must be >= 0"),
    ("penalty-P-None", lambda t: _penalty(P=None), ValueError, r"P is None"),
    ("penalty-P-rule", lambda t: _penalty(P=1.5), ValueError, r"P=1.5 breaks the thesis's rule P < R_s and P < R_d"),
    ("penalty-P-nan", lambda t: _penalty(P=math.nan), ValueError, r"P must be finite"),
    ("penalty-formula-None", lambda t: _penalty(formula=None), ValueError, r"formula is None"),
    ("penalty-formula-xz", lambda t: _penalty(formula=_OverXZ()), ValueError, r"formula is over the variables \('x', 'z'\)"),
    ("penalty-formula-3d", lambda t: _penalty_step(lambda p: p[:, 2] > 0), ValueError,
     r"formula failed on an \(32, 2\) array of \(x, y\) points \(IndexError"),
    ("penalty-d_s-zero", lambda t: _penalty(d_s=0.0), ValueError, r"d_s must be a finite number > 0"),
    # --- book.toml
    ("book-invalid-toml", lambda t: _book(t, "[book\ntitle = 1"), BookError, r"book.toml is not valid TOML"),
    ("book-no-book-table", lambda t: _book(t, GOOD_TOML.replace("[book]", "[bookk]")), BookError, r"book is missing"),
    ("book-missing-chapter", lambda t: _book(t, GOOD_TOML.replace("00_a.ipynb", "07_x.ipynb")), BookError,
     r"chapter '07_x.ipynb' is listed .* does not exist"),
    ("book-negative-timeout", lambda t: _book(t, GOOD_TOML.replace("timeout = 60", "timeout = -5")), BookError,
     r"chapters\[0\].timeout must be a positive number"),
    ("book-string-timeout", lambda t: _book(t, GOOD_TOML.replace("timeout = 60", 'timeout = "60"')), BookError,
     r"chapters\[0\].timeout must be a int or float"),
    ("book-knob-missing", lambda t: _book(t, GOOD_TOML.replace("total_timesteps = 100\n", "")), BookError,
     r"profile 'smoke' sets unknown knob\(s\) \['total_timesteps'\]; define them in \[clsafe.defaults\]"),
    ("book-no-standard", lambda t: _book(t, GOOD_TOML.replace("profiles.standard", "profiles.big")), BookError,
     r"default profile \[clsafe.profiles.standard\] is missing"),
    ("book-unknown-profile", lambda t: _book(t, GOOD_TOML).profile("paperr"), BookError, r"unknown profile 'paperr'"),
    ("book-no-file", lambda t: load_book(t / "missing.toml"), BookError, r"missing.toml does not exist"),
    # --- SMT-LIB import
    ("smt-unbalanced", lambda t: _smt("(<= x 1.0"), ValueError, r"malformed SMT-LIB: 1 unclosed '\(' at end of text"),
    ("smt-extra-paren", lambda t: smtlib.loads("(assert (<= x 1.0)))"), ValueError, r"unexpected '\)'"),
    ("smt-unknown-var", lambda t: _smt("(<= (+ x z) 1.0)"), ValueError, r"unknown variable 'z'"),
    ("smt-declared-z", lambda t: _smt("(<= x 1.0)", "(declare-fun z () Real)\n"), ValueError, r"unknown variable 'z' declared"),
    ("smt-nonlinear", lambda t: _smt("(<= (* x y) 1.0)"), ValueError, r"non-linear term \(\* x y\)"),
    ("smt-division-by-var", lambda t: _smt("(<= (/ 1.0 x) 1.0)"), ValueError, r"non-linear term \(/ 1.0 x\): division"),
    ("smt-equality", lambda t: _smt("(= x 1.0)"), ValueError, r"equalities are not halfspaces"),
    ("smt-two-asserts", lambda t: smtlib.loads("(assert true)(assert false)"), ValueError, r"exactly one \(assert"),
    ("smt-int-decl", lambda t: _smt("(<= x 1)", "(declare-fun x () Int)\n"), ValueError, r"unsupported declaration"),
    ("smt-not-text", lambda t: smtlib.loads(b"(assert true)"), ValueError, r"must be a str, got bytes"),
    ("smt-bad-number", lambda t: _smt("(<= x -1.0)"), ValueError, r"malformed number '-1.0'"),
    ("smt-logic", lambda t: smtlib.loads("(set-logic QF_NIA)(assert true)"), ValueError, r"unsupported logic 'QF_NIA'"),
    ("smt-deep-nesting", lambda t: _smt("(not " * 5000 + "(<= x 1.0)" + ")" * 5000), ValueError, r"nested too deeply"),
    ("smt-huge-number", lambda t: _smt("(<= x 1" + "0" * 400 + ".0)"), ValueError, r"number out of the float64 range"),
    ("support-string-points", lambda t: learn_support(np.array([["a", "b"]]), EXT, timeout=5), ValueError,
     r"X must be an \(N, 2\) array of \(x, y\) numbers"),
    ("traj-metadata-list", lambda t: _ds(meta=[1, 2]), ValueError, r"metadata must be a dict"),
    ("traj-record-every-text", lambda t: _ds(meta={**META, "record_every": "often"}), ValueError,
     r"metadata must contain 'record_every' \(an integer >= 1"),
    ("formula-json-no-parts", lambda t: Formula.load(_write(t / "f.json", json.dumps(
        {"format": "clsafe.support.Formula", "version": 1}).encode())), ValueError, r"no 'parts' list"),
    ("formula-json-garbage", lambda t: Formula.load(_write(t / "f.json", b"{not json")), ValueError, r"f.json is not valid JSON"),
]


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_there_are_enough_cases_in_every_area():
    areas = {}
    for case_id, *_ in CASES:
        areas.setdefault(case_id.split("-")[0], []).append(case_id)
    assert len(CASES) >= 30 and len({c[0] for c in CASES}) == len(CASES)
    assert {"env", "traj", "support", "penalty", "book", "smt"} <= set(areas)
    assert all(len(v) >= 3 for k, v in areas.items() if k != "formula")


@pytest.mark.timeout(30)
@pytest.mark.parametrize("call,exc,match", [pytest.param(c, e, m, id=i) for i, c, e, m in CASES])
def test_bad_input_raises_a_clear_error(tmp_path, call, exc, match):
    with pytest.raises(exc, match=match) as info:
        call(tmp_path)
    # raised by clsafe itself (a check with a message), not from deep inside a dependency
    origin = Path(info.traceback[-1].path).resolve()
    assert PKG in origin.parents, f"{exc.__name__} raised from {origin}, not from clsafe: {info.value}"
    assert len(str(info.value)) >= 15  # a sentence, not a bare key or number


@pytest.mark.parametrize("field, value", [("hops", "2"), ("workers", "two"), ("samples_per_area", 2.5), ("workers", True)])
def test_subarea_integer_knobs_are_checked(field, value):
    from clsafe.support import learn_support_in_subareas

    X = np.array([[0.1, 0.1], [0.2, 0.3], [-0.4, 0.5]])
    with pytest.raises(ValueError, match=f"{field} must be an integer"):
        learn_support_in_subareas(X, (-1.5, -1.5, 1.5, 1.5), progress=False, **{field: value})
