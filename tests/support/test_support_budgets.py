"""Deterministic solver budgets and worker start-up.

A solve limited by z3's ``rlimit`` or HiGHS's node count ends at the same point on any machine,
so the same call gives the same SMT-LIB text twice, and with 1 or 2 worker processes, even when
the budgets end solves. A plain script without the main-module guard can use the default workers.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from clsafe.envs import make_layout
from clsafe.support import learn_support, learn_support_in_subareas
from clsafe.support.backends import MilpCnfSolver, Z3CnfSolver
from clsafe.support import smtlib

ROOT = Path(__file__).resolve().parents[2]


def _circle(n=120, seed=0, inside=True):
    P = np.random.default_rng(seed).uniform(0, 1, (n, 2))
    r = np.linalg.norm(P - 0.5, axis=1)
    return P, (r < 0.35) if inside else (r > 0.3)


def test_z3_solve_reports_the_rlimit_and_the_wall_clock():
    P, y = _circle(80, inside=False)
    s = Z3CnfSolver(3, 6, seed=0)
    s.add(P, y)
    r = s.solve(30.0, work=1000)
    assert r.status == "unknown" and r.limit == "rlimit" and r.work >= 1000
    r = s.solve(0.001)  # the safety net
    assert r.status == "unknown" and r.limit == "wall"
    r = s.solve(60.0)  # no limits that bind: a real answer, and the work it took
    assert r.status in ("sat", "unsat") and r.limit is None and r.work > 0


def test_milp_solve_reports_the_node_limit():
    P, y = _circle(120)
    s = MilpCnfSolver(2, 4, seed=0)
    s.add(P, y)
    r = s.solve(60.0, work=1)
    assert r.status == "unknown" and r.limit == "nodes" and r.work == 1


def test_learn_support_is_identical_when_the_rlimit_ends_it():
    lay = make_layout("PointGoal2", 11)
    X = lay.sample_safe(150, rng=2)
    texts, ends = [], []
    for _ in range(2):
        st: dict = {}
        f = learn_support(X, lay.extents, mu=0.6, timeout=600.0, rlimit=200_000, nb=5.0, tolerance=0.0, seed=3,
                          stats=st, polish=0)
        texts.append(None if f is None else smtlib.dumps(f))
        ends.append((st["ends"], st["levels"], st["rounds"]))
        assert st["work"] >= 200_000 and st["limit"] == "rlimit" and st["status"] == "timeout"
    assert texts[0] == texts[1] and ends[0] == ends[1]
    assert ends[0][0].get("rlimit", 0) == 1 and ends[0][0].get("unsat", 0) >= 1 and not ends[0][0].get("wall")


@pytest.mark.timeout(300)
def test_subareas_identical_twice_and_with_one_or_two_workers_when_budgets_are_hit():
    lay = make_layout("PointGoal2", 11)
    X = lay.sample_safe(9 * 3 * 60, rng=3)
    out = []
    for workers in (1, 2, 2):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = learn_support_in_subareas(X, lay.extents, samples_per_area=60, workers=workers, hops=2,
                                          rlimit=100_000, timeout=600.0, progress=False)
        out.append((smtlib.dumps(f), f.meta["solve_ends"]))
        total = f.meta["solve_ends_total"]
        assert total.get("rlimit", 0) >= 1, total  # the budget really ended solves
        assert not total.get("wall") and f.meta["wall_limited_areas"] == []
        assert f.meta["rlimit"] == 100_000
    assert out[0] == out[1] == out[2]


@pytest.mark.timeout(300)
def test_milp_subareas_identical_with_one_or_two_workers():
    lay = make_layout("PointGoal1", 4)
    X = lay.sample_safe(9 * 3 * 30, rng=1)
    out = []
    for workers in (1, 2):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f = learn_support_in_subareas(X, lay.extents, samples_per_area=30, workers=workers, hops=1,
                                          backend="milp", mip_nodes=5, timeout=600.0, progress=False)
        out.append(smtlib.dumps(f))
        assert not f.meta["solve_ends_total"].get("wall")
    assert out[0] == out[1]


@pytest.mark.parametrize("bad", [0, -5, 1.5, "many", True])
def test_bad_budgets_name_the_field(bad):
    lay = make_layout("PointGoal1", 0)
    X = lay.sample_safe(50, rng=0)
    with pytest.raises(ValueError, match="rlimit"):
        learn_support(X, lay.extents, rlimit=bad)
    with pytest.raises(ValueError, match="mip_nodes"):
        learn_support_in_subareas(X, lay.extents, mip_nodes=bad, progress=False)


def _run_script(tmp_path, body: str) -> subprocess.CompletedProcess:
    script = tmp_path / "plain.py"
    script.write_text(textwrap.dedent(body))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=240, env=env,
                          cwd=tmp_path)


@pytest.mark.timeout(300)
def test_a_plain_script_without_main_guard_uses_the_default_workers(tmp_path):
    r = _run_script(tmp_path, """
        import warnings
        warnings.simplefilter("ignore")
        import torch  # a parent with threads, like a notebook's
        torch.set_num_threads(1)
        torch.ones(4) @ torch.ones(4)
        from clsafe.envs import make_layout
        from clsafe.support import learn_support_in_subareas
        print("top level ran")
        lay = make_layout("PointGoal1", 0)
        X = lay.sample_safe(9 * 3 * 20, rng=0)
        f = learn_support_in_subareas(X, lay.extents, samples_per_area=20, hops=1, rlimit=50_000, progress=False)
        print("parts", len(f.parts))
    """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "parts 9" in r.stdout
    assert r.stdout.count("top level ran") == 1  # the workers did not re-run the script


@pytest.mark.timeout(120)
def test_a_child_reentering_the_learner_is_told_the_cause_and_the_fix(tmp_path):
    # a script that starts its own spawn process whose import of the main script calls the learner
    r = _run_script(tmp_path, """
        import multiprocessing as mp
        import numpy as np
        from clsafe.support.subareas import _check_not_bootstrapping
        _check_not_bootstrapping()  # top level: runs again in the spawned child below, while it imports
        def child():
            pass
        if __name__ == "__main__":
            p = mp.get_context("spawn").Process(target=child)
            p.start(); p.join()
            print("child exit", p.exitcode)
    """)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "child exit 1" in r.stdout
    assert "if __name__ ==" in r.stderr and "workers=1" in r.stderr


@pytest.mark.timeout(300)
def test_the_safety_net_ending_a_solve_is_said_aloud():
    """A wall-clock net that ends solves before the deterministic budget makes the formula load-dependent:
    a SafetyNetWarning names the sub-areas and the fix; with a net that never binds, no such warning."""
    from clsafe.support.subareas import SafetyNetWarning

    lay = make_layout("PointGoal1", 4)
    X = lay.sample_safe(9 * 3 * 40, rng=2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        f = learn_support_in_subareas(X, lay.extents, samples_per_area=40, workers=1, hops=1,
                                      rlimit=10**9, timeout=1e-4, progress=False)
    net = [w for w in caught if issubclass(w.category, SafetyNetWarning)]
    assert f.meta["wall_limited_areas"], f.meta["solve_ends_total"]
    assert len(net) == 1
    text = str(net[0].message)
    assert "load" in text and "timeout" in text and "rlimit" in text
    assert str(f.meta["wall_limited_areas"][0]) in text

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        f = learn_support_in_subareas(X, lay.extents, samples_per_area=40, workers=1, hops=1,
                                      rlimit=50_000, timeout=600.0, progress=False)
    assert f.meta["wall_limited_areas"] == []
    assert not [w for w in caught if issubclass(w.category, SafetyNetWarning)]
