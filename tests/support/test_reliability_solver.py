"""Solver faults: time limits, unsat, solver exceptions and killed workers are reported cleanly.

None of them hangs (every test has a hard ``timeout`` mark), and no formula is ever made up
for a solve that did not produce one: a timed-out or unsat solve gives ``None``; a sub-area
without a formula is listed in ``meta["failed_areas"]``, warned about, and contributes no
learned clause (``on_failure="safe"``: the plain area; ``"unsafe"``: nothing); an exception
or a dead worker process ends the call with an error naming the sub-area.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time

import numpy as np
import pytest

from clsafe.envs import make_layout
from clsafe.support import learn_formula, learn_support, learn_support_in_subareas
from clsafe.support import backends
from clsafe.support.backends import SolveResult

LAYOUT = make_layout("PointGoal1", 0)


def _hard_problem(n=400, seed=0):
    """Random labels on random points: CNF(3, 12) will not be found in 10 ms."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 2)), rng.random(n) < 0.5


def _safe_points(n=200, seed=1):
    return LAYOUT.sample_safe(n, rng=seed)


def _no_children(deadline_s=10.0) -> bool:
    end = time.monotonic() + deadline_s
    while multiprocessing.active_children():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


# ---------------------------------------------------------------------------- time limits
@pytest.mark.timeout(60)
@pytest.mark.parametrize("backend", ["z3", "milp"])
def test_a_time_limit_gives_no_formula(backend):
    X, y = _hard_problem()
    t0 = time.monotonic()
    assert learn_formula(X, y, k=3, h=12, backend=backend, timeout=0.01) is None
    # a generous limit, marked as such (a loaded 2-core machine included): the limit is honoured, model building
    # included, and nothing waits for the solver; the pytest timeout above is the hard stop
    assert time.monotonic() - t0 < 45


@pytest.mark.timeout(60)
def test_learn_support_times_out_without_a_formula():
    st: dict = {}
    assert learn_support(_safe_points(), LAYOUT.extents, timeout=0.01, stats=st) is None
    assert st["status"] == "timeout"


@pytest.mark.timeout(60)
@pytest.mark.parametrize("on_failure", ["safe", "unsafe"])
def test_subareas_that_time_out_are_listed_and_carry_no_learned_clause(on_failure):
    details: list = []
    # a budget of 1 microsecond per hop ends every hop before its first solve on any machine, however fast:
    # every sub-area fails deterministically (a 10 ms budget could be enough for an easy area on a quick machine)
    with pytest.warns(RuntimeWarning, match=r"sub-area \d .*no formula found in 1 hops x 1e-06 s; it counts as " + on_failure):
        f = learn_support_in_subareas(_safe_points(), LAYOUT.extents, samples_per_area=25, hops=1, timeout=1e-6, mu0=0.3,
                                      workers=1, progress=False, on_failure=on_failure, details=details)
    n = len(details)
    assert n >= 4 and sorted(f.meta["failed_areas"] + f.meta["empty_areas"]) == list(range(n))
    learned = [d for d in details if "history" in d]
    assert len(learned) == len(f.meta["failed_areas"]) >= 4
    # one hop each, nothing found; a sub-area whose few points (thin='split') leave no negatives is "exhausted"
    statuses = [[h["status"] for h in d["history"]] for d in learned]
    assert all(d["n_candidates"] == 0 for d in learned) and all(len(s) == 1 for s in statuses)
    assert {s[0] for s in statuses} <= {"timeout", "exhausted"} and sum(s == ["timeout"] for s in statuses) >= 4
    pts = LAYOUT.sample_uniform(2000, rng=0)
    if on_failure == "safe":
        assert [p.k for p in f.parts] == [0] * n  # the plain sub-areas (failed or empty), no CNF
        assert f(pts).all()
    else:
        assert f.parts == () and not f(pts).any()


# ---------------------------------------------------------------------------- unsat / unknown
@pytest.mark.timeout(60)
@pytest.mark.parametrize("backend", ["z3", "milp"])
def test_an_impossible_labelling_is_unsat_and_gives_no_formula(backend):
    X = np.array([[0.1, 0.2], [0.1, 0.2], [0.5, -0.5], [-0.5, 0.5]])
    y = np.array([True, False, True, False])  # the same point is both safe and unsafe
    solver = backends.make_solver(backend, 2, 4, seed=0)
    solver.add(X, y)
    res = solver.solve(10.0)
    assert res.status == "unsat" and res.halfspaces is None and res.clauses is None
    assert learn_formula(X, y, k=2, h=4, backend=backend, timeout=10) is None


@pytest.mark.timeout(60)
def test_a_solver_that_never_answers_gives_no_formula_anywhere(monkeypatch):
    monkeypatch.setattr(backends.Z3CnfSolver, "solve", lambda self, timeout, *a, **k: SolveResult("unknown"))
    X, y = _hard_problem(40)
    assert learn_formula(X, y, k=1, h=4, timeout=5) is None
    assert learn_support(_safe_points(), LAYOUT.extents, timeout=2) is None
    details: list = []
    with pytest.warns(RuntimeWarning, match="no formula found"):
        f = learn_support_in_subareas(_safe_points(), LAYOUT.extents, samples_per_area=25, hops=2, timeout=1,
                                      workers=1, progress=False, details=details)
    n = len(details)
    assert f.meta["failed_areas"] == list(range(n)) and [p.k for p in f.parts] == [0] * n


# ---------------------------------------------------------------------------- exceptions
class SolverBlewUp(Exception):
    pass


class ExplodingMargin:
    """A solver option whose use raises (pickles into a spawned worker, unlike a monkeypatch)."""

    def __gt__(self, other):
        raise SolverBlewUp("the solver blew up")


@pytest.mark.timeout(60)
def test_a_solver_exception_in_this_process_names_the_sub_area(monkeypatch):
    def boom(self, *a, **k):
        raise SolverBlewUp("the solver blew up")

    monkeypatch.setattr(backends.Z3CnfSolver, "solve", boom)
    with pytest.raises(SolverBlewUp):  # a direct call shows the solver's own error
        learn_formula(*_hard_problem(40), k=1, h=4, timeout=5)
    with pytest.raises(RuntimeError, match=r"support learning failed in sub-area 0 \(.*SolverBlewUp: the solver blew up") as info:
        learn_support_in_subareas(_safe_points(), LAYOUT.extents, samples_per_area=25, hops=1, timeout=5, workers=1,
                                  progress=False)
    assert isinstance(info.value.__cause__, SolverBlewUp)


@pytest.mark.timeout(120)
def test_a_solver_exception_in_a_worker_names_the_sub_area_and_stops_the_workers():
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match=r"support learning failed in sub-area \d \(.*SolverBlewUp: the solver blew up"):
        learn_support_in_subareas(_safe_points(), LAYOUT.extents, samples_per_area=25, hops=1, timeout=5, workers=2,
                                  progress=False, margin=ExplodingMargin())
    assert time.monotonic() - t0 < 90
    assert _no_children()


# ---------------------------------------------------------------------------- dead workers, interrupts
def _slow_parallel_call(result: dict) -> None:
    try:
        # ~14 s of work (2000 points, 200 per sub-area) keeps the workers busy long enough to be killed
        learn_support_in_subareas(_safe_points(2000), LAYOUT.extents, samples_per_area=200, hops=2, timeout=5, workers=2,
                                  progress=False)
        result["value"] = "returned a formula"
    except BaseException as exc:  # noqa: BLE001 - handed to the test
        result["error"] = exc


def _wait_for_workers(n: int, timeout: float = 60.0) -> list:
    end = time.monotonic() + timeout
    while True:
        kids = [p for p in multiprocessing.active_children() if p.is_alive()]
        if len(kids) >= n:
            return kids
        assert time.monotonic() < end, "the worker processes never started"
        time.sleep(0.05)


@pytest.mark.timeout(120)
def test_a_worker_killed_from_outside_is_reported_and_nothing_hangs():
    result: dict = {}
    th = threading.Thread(target=_slow_parallel_call, args=(result,), daemon=True)
    th.start()
    kids = _wait_for_workers(2)
    time.sleep(1.0)  # inside a solve
    os.kill(kids[0].pid, signal.SIGKILL)
    th.join(timeout=60)
    assert not th.is_alive(), "learn_support_in_subareas hung after a worker was killed"
    assert "value" not in result, "a formula was returned although a sub-area was never learned"
    err = result["error"]
    assert isinstance(err, RuntimeError) and "worker process died" in str(err) and "sub-area" in str(err), err
    assert _no_children()


@pytest.mark.timeout(120)
def test_an_interrupt_during_parallel_learning_stops_the_workers():
    def interrupt(signum, frame):
        raise KeyboardInterrupt("stop")

    old = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 4.0)
        t0 = time.monotonic()
        # minutes of work uninterrupted (4000 points, 200 per area, 4 hops of up to 30 s, 2 workers), so the
        # interrupt at 4 s always lands inside it, on a fast machine too
        with pytest.raises(KeyboardInterrupt):
            learn_support_in_subareas(_safe_points(4000), LAYOUT.extents, samples_per_area=200, hops=4, timeout=30,
                                      workers=2, progress=False)
        # a generous limit, marked as such: the interrupt stops the workers promptly, not after their solves
        assert time.monotonic() - t0 < 60
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert _no_children()
