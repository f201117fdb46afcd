"""``python -m clsafe.support learn / check``: real subprocesses, real files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clsafe.envs import make_layout
from clsafe.support import Formula
from clsafe.support import smtlib

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args, cwd) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "clsafe.support", *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env, cwd=cwd)


@pytest.fixture(scope="module")
def layout():
    return make_layout("PointGoal1", 3)


@pytest.mark.timeout(400)
def test_learn_then_check_csv_and_npz(tmp_path, layout):
    X = layout.sample_safe(9 * 3 * 20, rng=0)
    csv = tmp_path / "pos.csv"
    csv.write_text("x,y\n" + "\n".join(f"{x!r},{y!r}" for x, y in X.tolist()) + "\n")
    ext = [str(v) for v in layout.extents]
    r = _cli("learn", csv, "--extents", *ext, "-o", tmp_path / "f.smt2", "--json", "--samples-per-area", 20,
             "--hops", 1, "--rlimit", 100_000, "--timeout", 600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "sub-areas" in r.stderr  # the tqdm bar over the sub-areas
    text = (tmp_path / "f.smt2").read_text()
    assert "(set-logic QF_LRA)" in text and "(assert " in text
    f_json = Formula.load(tmp_path / "f.json")
    assert not f_json.meta["solve_ends_total"].get("wall")  # the deterministic budget, not the safety net, ruled
    f_smt = smtlib.loads(text)
    # the same positions as .npz give the same formula (same seed, deterministic budget)
    np.savez(tmp_path / "pos.npz", positions=X)
    r2 = _cli("learn", tmp_path / "pos.npz", "--extents", *ext, "-o", tmp_path / "g.smt2", "--samples-per-area", 20,
              "--hops", 1, "--rlimit", 100_000, "--timeout", 600, "--quiet", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr[-2000:]
    assert (tmp_path / "g.smt2").read_text() == text
    # check: one line per point, the formula's own verdict
    P = np.random.default_rng(5).uniform(layout.extents[:2], layout.extents[2:], (40, 2))
    np.savez(tmp_path / "pts.npz", points=P)
    r3 = _cli("check", tmp_path / "f.smt2", tmp_path / "pts.npz", cwd=tmp_path)
    assert r3.returncode == 0, r3.stderr
    lines = r3.stdout.strip().splitlines()
    assert len(lines) == 40
    verdicts = np.array([ln.split()[2] == "safe" for ln in lines])
    assert np.array_equal(verdicts, f_smt(P)) and np.array_equal(verdicts, f_json(P))
    assert 0 < verdicts.sum() < 40  # hazards are in there: not all one answer
    xs = np.array([[float(ln.split()[0]), float(ln.split()[1])] for ln in lines])
    assert np.array_equal(xs, P)


@pytest.mark.timeout(300)
def test_learn_with_and_without_the_sparse_rules(tmp_path, layout):
    X = layout.sample_safe(9 * 3 * 20, rng=1)
    np.savez(tmp_path / "pos.npz", positions=X)
    ext = [str(v) for v in layout.extents]
    common = ["--extents", *ext, "--json", "--samples-per-area", 20, "--hops", 2, "--rlimit", 100_000,
              "--timeout", 600, "--quiet"]
    r = _cli("learn", tmp_path / "pos.npz", "-o", tmp_path / "on.smt2", *common, cwd=tmp_path)
    r2 = _cli("learn", tmp_path / "pos.npz", "-o", tmp_path / "off.smt2", *common, "--no-sparse-rules", cwd=tmp_path)
    assert r.returncode == 0 and r2.returncode == 0, (r.stderr[-2000:], r2.stderr[-2000:])
    on, off = Formula.load(tmp_path / "on.json"), Formula.load(tmp_path / "off.json")
    assert (on.meta["mu_min"], on.meta["gap_rule"], on.meta["hull_grow"]) == (0.75, 1.0, 0.5)
    assert (off.meta["mu_min"], off.meta["gap_rule"], off.meta["hull_grow"]) == (None, 0.0, None)
    assert (tmp_path / "on.smt2").read_text() != (tmp_path / "off.smt2").read_text()


def _one_line_error(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), r.stderr
    for n in needles:
        assert n in err[0], err[0]


@pytest.mark.parametrize("content, needles", [
    ("x,y\n0.1,0.2\nhello,world\n", ["line 3", "not two numbers"]),
    ("0.1,0.2,0.3\n0.4,0.5,0.6\n", ["3 columns"]),
    ("x,y\n0.1,0.2\nnan,0.3\n", ["NaN", "rows [2]"]),
    ("", ["empty"]),
    ("x,y\n", ["empty"]),
    ("x,y\n0.1,0.2\n9.5,0.0\n", ["outside the extents", "rows [2]", "--extents"]),
])
def test_learn_bad_csv_gives_one_line_and_nonzero_exit(tmp_path, content, needles):
    (tmp_path / "p.csv").write_text(content)
    r = _cli("learn", tmp_path / "p.csv", "--extents", -1.5, -1.5, 1.5, 1.5, "-o", tmp_path / "f.smt2",
             cwd=tmp_path)
    _one_line_error(r, *needles)
    assert not (tmp_path / "f.smt2").exists()


def test_learn_bad_npz_and_missing_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    _one_line_error(_cli("learn", tmp_path / "junk.npz", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "not a readable .npz")
    np.savez(tmp_path / "shape.npz", positions=np.zeros((5, 3)))
    _one_line_error(_cli("learn", tmp_path / "shape.npz", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "shape (5, 3)")
    np.savez(tmp_path / "empty.npz", positions=np.zeros((0, 2)))
    _one_line_error(_cli("learn", tmp_path / "empty.npz", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "empty")
    np.savez(tmp_path / "nan.npz", positions=np.array([[0.1, 0.2], [np.nan, 0.5]]))
    _one_line_error(_cli("learn", tmp_path / "nan.npz", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "NaN")
    np.savez(tmp_path / "two.npz", a=np.zeros((3, 2)), b=np.zeros((3, 2)))
    _one_line_error(_cli("learn", tmp_path / "two.npz", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "'positions'")
    _one_line_error(_cli("learn", tmp_path / "nope.csv", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "does not exist")
    (tmp_path / "p.txt").write_text("0.1 0.2\n")
    _one_line_error(_cli("learn", tmp_path / "p.txt", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), ".npz or .csv")
    (tmp_path / "p.csv").write_text("0.1,0.2\n0.3,0.4\n")
    _one_line_error(_cli("learn", tmp_path / "p.csv", "--extents", 1, 0, 0, 1, "-o", tmp_path / "f.smt2",
                         cwd=tmp_path), "--extents")


def test_check_bad_inputs(tmp_path):
    f = Formula.cnf(np.array([[1.0, 0.0, 0.0]]), [(0,)])  # safe iff x <= 0
    (tmp_path / "f.smt2").write_text(smtlib.dumps(f))
    (tmp_path / "pts.csv").write_text("-0.5,0.0\n0.5,0.0\n")
    r = _cli("check", tmp_path / "f.smt2", tmp_path / "pts.csv", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.split("\n")[:2] == ["-0.5 0.0 safe", "0.5 0.0 unsafe"], r
    (tmp_path / "bad.smt2").write_text("(assert (* x y))")
    _one_line_error(_cli("check", tmp_path / "bad.smt2", tmp_path / "pts.csv", cwd=tmp_path), "SMT-LIB")
    (tmp_path / "nan.csv").write_text("0.1,nan\n")
    _one_line_error(_cli("check", tmp_path / "f.smt2", tmp_path / "nan.csv", cwd=tmp_path), "NaN")
    (tmp_path / "empty.csv").write_text("")
    _one_line_error(_cli("check", tmp_path / "f.smt2", tmp_path / "empty.csv", cwd=tmp_path), "empty")
    _one_line_error(_cli("check", tmp_path / "missing.smt2", tmp_path / "pts.csv", cwd=tmp_path), "does not exist")


@pytest.mark.timeout(400)
def test_learn_with_negatives_writes_a_formula_that_rejects_them(tmp_path, layout):
    X = layout.sample_safe(9 * 3 * 20, rng=0)
    rng = np.random.default_rng(1)
    c = layout.hazards[:, :2][rng.integers(0, len(layout.hazards), 60)]
    ang, rad = rng.uniform(0, 2 * np.pi, 60), layout.hazards_size * np.sqrt(rng.uniform(0, 0.8, 60))
    N = c + np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    x0, y0, x1, y1 = layout.extents
    N = N[(N[:, 0] > x0) & (N[:, 0] < x1) & (N[:, 1] > y0) & (N[:, 1] < y1)]
    np.savez(tmp_path / "pos.npz", positions=X)
    np.savez(tmp_path / "traj.npz", positions=X[:5], negatives=N)  # a trajectory file: its 'negatives' are read
    ext = [str(v) for v in layout.extents]
    r = _cli("learn", tmp_path / "pos.npz", "--negatives", tmp_path / "traj.npz", "--extents", *ext, "-o",
             tmp_path / "f.smt2", "--json", "--samples-per-area", 20, "--hops", 1, "--rlimit", 100_000,
             "--timeout", 600, "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    f = Formula.load(tmp_path / "f.json")
    assert f.meta["n_negatives"] == len(N) and f.meta["event_margin"] > 0
    assert smtlib.loads((tmp_path / "f.smt2").read_text())(N).mean() <= 0.25  # at most alpha_neg called safe


def test_learn_bad_negatives_files(tmp_path):
    (tmp_path / "p.csv").write_text("0.1,0.2\n0.3,0.4\n0.5,0.6\n")
    base = ("learn", tmp_path / "p.csv", "--extents", 0, 0, 1, 1, "-o", tmp_path / "f.smt2")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    np.savez(tmp_path / "empty.npz", negatives=np.zeros((0, 2)))
    np.savez(tmp_path / "shape.npz", negatives=np.zeros((4, 3)))
    np.savez(tmp_path / "nan.npz", negatives=np.array([[0.1, 0.2], [np.inf, 0.5]]))
    np.savez(tmp_path / "out.npz", negatives=np.array([[0.1, 0.2], [1.5, 0.5]]))
    cases = [("junk.npz", ["negatives file", "not a readable .npz"]), ("empty.npz", ["negatives file", "empty"]),
             ("shape.npz", ["negatives file", "shape (4, 3)"]), ("nan.npz", ["negatives file", "NaN or inf"]),
             ("out.npz", ["negatives lie outside the extents", "rows [2]"]),
             ("missing.npz", ["negatives file", "does not exist"])]
    for name, needles in cases:
        _one_line_error(_cli(*base, "--negatives", tmp_path / name, cwd=tmp_path), *needles)
        assert not (tmp_path / "f.smt2").exists()
