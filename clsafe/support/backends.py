"""Solvers for LEARN FORMULA: find a ``CNF(k, h)`` over halfspaces that fits labelled examples.

Two backends sit behind one small interface (:class:`CnfSolver`): ``add(points, labels)``
adds examples, ``solve(timeout)`` returns a :class:`SolveResult` with status ``"sat"``,
``"unsat"`` or ``"unknown"`` (time limit or solver trouble). The thesis solves this
problem with an SMT solver (MathSAT, §4.2.2); INCAL's ``k_cnf_smt_learner.py``
(samuelkolb/incal) gives the encoding followed here:

* ``"z3"`` (:class:`Z3CnfSolver`, the default): real halfspace coefficients
  ``a_h = (a_hx, a_hy), b_h``; clause-membership Booleans ``s_ch`` ("halfspace h is a
  literal of clause c"); per-example literal Booleans ``l_ih`` tied to
  ``a_h . p_i <= b_h``; a positive must satisfy every clause, a negative must falsify at
  least one (auxiliary clause Booleans ``t_ic``). Optional symmetry breaking
  (INCAL's ``symmetries`` string): ``"h"`` orders halfspaces by ``a_hx``, ``"v"`` orders
  clauses lexicographically by their membership vectors, ``"m"`` forbids a halfspace and
  its negation in one clause (only with ``negations=True``). Examples can be added after
  a solve; the z3 solver keeps what it learned (INCAL's incremental scheme).
* ``"milp"`` (:class:`MilpCnfSolver`): the same problem as a mixed-integer program in
  cvxpy, solved by HiGHS, with big-M constraints and a margin. When HiGHS stops at its
  time limit without a solution, cvxpy reports ``user_limit`` and leaves zero-filled
  variables; every MILP answer is therefore re-checked against the examples and a
  failed check reads as ``"unknown"`` ("no formula").

Two choices of ours (the measurements behind them: ``experiments/README.md``):

* Coefficients are normalised with ``|a_hx|, |a_hy| <= 1`` (any halfspace can be scaled
  so; it keeps z3's rationals and the big-M small).
* Tolerance inside the solver: every example has a "skip" Boolean and a solve may skip at
  most ``skip_pos`` positives and ``skip_neg`` negatives (``z3.AtMost`` behind an
  assumption literal, so the budget can change from one incremental round to the next;
  a cardinality row in the MILP). INCAL solves its subset exactly; with bootstrapped
  negatives a single stray negative in the subset then forces extra clauses or *unsat*.
* The literal is ``a.p <= b`` when true and ``a.p >= b + margin`` when false
  (``margin = 1e-4``, in the units of the positions). After solving, ``b`` is moved by
  ``margin / 2``, so every example sits at least ``margin / 2`` from every boundary and
  the float64 formula classifies the examples exactly as the exact-arithmetic model
  did. z3 receives the positions rounded to 1e-6 (small rationals solve much faster);
  the margin covers that rounding.

Budgets (deterministic, so the formula does not depend on the machine's load). ``solve(timeout, ...,
work=None)`` takes two limits: ``work`` is a deterministic resource count -- z3's ``rlimit`` units (the solver's own count of the steps it
takes, the same on every machine for the same inputs) or, for the MILP, HiGHS
branch-and-bound nodes (``mip_max_nodes``, one thread) -- and ``timeout`` is wall-clock
seconds, kept as a safety net. :class:`SolveResult` reports the ``work`` the call used and,
when a limit ended it, which one (``limit``: ``"rlimit"``, ``"nodes"`` or ``"wall"``).

Determinism: z3's ``random_seed`` is set from ``seed``; with the same examples in the
same order the answer is identical, and a solve ended by ``work`` ends at the same point on
any machine with the same package versions. Only a solve ended by the wall-clock safety
net depends on the machine's speed and load.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

__all__ = ["SolveResult", "CnfSolver", "Z3CnfSolver", "MilpCnfSolver", "make_solver", "BACKENDS", "MARGIN"]

BACKENDS = ("z3", "milp")
MARGIN = 1e-4
_ROUND = 10**6


@dataclass
class SolveResult:
    """Outcome of one solver call: ``status`` in {"sat", "unsat", "unknown"}; for "sat" the CNF."""

    status: str
    halfspaces: np.ndarray | None = None
    clauses: tuple[tuple[int, ...], ...] | None = None
    seconds: float = 0.0
    work: int = 0
    limit: str | None = None


def _cnf_eval(points: np.ndarray, halfspaces: np.ndarray, clauses) -> np.ndarray:
    lit = points @ halfspaces[:, :2].T <= halfspaces[:, 2]
    out = np.ones(len(points), dtype=bool)
    for c in clauses:
        out &= lit[:, list(c)].any(axis=1) if c else False
    return out


class CnfSolver:
    """Common interface: ``add(points, labels)`` then ``solve(timeout)``."""

    name = "base"

    def __init__(self, k: int, h: int, seed: int = 0, margin: float = MARGIN):
        if int(k) < 1 or int(h) < 1:
            raise ValueError(f"k and h must be >= 1, got k={k}, h={h}")
        if not margin > 0:
            raise ValueError(f"margin must be > 0, got {margin}")
        self.k, self.h, self.seed, self.margin = int(k), int(h), int(seed), float(margin)
        self.points = np.zeros((0, 2))
        self.labels = np.zeros(0, dtype=bool)

    def add(self, points: np.ndarray, labels: np.ndarray) -> None:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        y = np.asarray(labels, dtype=bool).reshape(-1)
        if len(p) != len(y):
            raise ValueError(f"points ({len(p)}) and labels ({len(y)}) must have the same length")
        self._add(p, y)
        self.points = np.vstack([self.points, p])
        self.labels = np.concatenate([self.labels, y])

    def _add(self, p: np.ndarray, y: np.ndarray) -> None:  # pragma: no cover - interface
        pass

    def solve(self, timeout: float, skip_pos: int = 0, skip_neg: int = 0,
              work: int | None = None) -> SolveResult:  # pragma: no cover
        """Find a CNF that fits the examples, except at most ``skip_pos`` positives and ``skip_neg`` negatives.

        ``timeout`` is the wall-clock safety net in seconds; ``work`` the deterministic budget of
        this call (z3 rlimit units or HiGHS nodes), None for none.
        """
        raise NotImplementedError

    def _checked(self, hs: np.ndarray, clauses, t0: float, skip_pos: int = 0, skip_neg: int = 0) -> SolveResult:
        """Shift b by margin/2 and confirm the float formula reproduces the labels (up to the skips)."""
        hs = np.array(hs, dtype=np.float64)
        hs[:, 2] += self.margin / 2
        clauses = tuple(tuple(c) for c in clauses)
        if len(self.points):
            wrong = _cnf_eval(self.points, hs, clauses) != self.labels
            if wrong[self.labels].sum() > skip_pos or wrong[~self.labels].sum() > skip_neg:
                return SolveResult("unknown", seconds=time.monotonic() - t0)
        return SolveResult("sat", hs, clauses, time.monotonic() - t0)


# ---------------------------------------------------------------------------------- z3


class Z3CnfSolver(CnfSolver):
    """INCAL-style SMT encoding of ``CNF(k, h)`` learning, solved incrementally by z3."""

    name = "z3"

    def __init__(self, k: int, h: int, seed: int = 0, margin: float = MARGIN, symmetries: str = "",
                 negations: bool = False, normalize: bool = True):
        super().__init__(k, h, seed, margin)
        import z3

        bad = set(symmetries) - set("hvm")
        if bad:
            raise ValueError(f"symmetries may contain only 'h', 'v', 'm', got {symmetries!r}")
        self._z3 = z3
        self.symmetries, self.negations = symmetries, bool(negations)
        # a private context: z3's search depends on its internal term ids, so a shared global
        # context would make the answer depend on what was solved before in this process
        ctx = self._ctx = z3.Context()
        self._solver = z3.Solver(ctx=ctx)
        self._solver.set("random_seed", self.seed)
        self._solver.set("smt.random_seed", self.seed)
        self._a = [(z3.Real(f"ax_{j}", ctx), z3.Real(f"ay_{j}", ctx)) for j in range(self.h)]
        self._b = [z3.Real(f"b_{j}", ctx) for j in range(self.h)]
        n_lit = 2 * self.h if self.negations else self.h
        self._s = [[z3.Bool(f"s_{c}_{j}", ctx) for j in range(n_lit)] for c in range(self.k)]
        self._n = 0
        self._r_pos: list = []
        self._r_neg: list = []
        self._round = 0
        add = self._solver.add
        for ax, ay in self._a:
            add(ax >= -1, ax <= 1, ay >= -1, ay <= 1)
            if normalize:  # |a|_inf = 1: the margin is then a true distance (between margin/sqrt2 and margin)
                add(z3.Or(ax == 1, ax == -1, ay == 1, ay == -1))
        # every clause holds at least one literal (an empty clause rejects all positives anyway)
        for c in range(self.k):
            add(z3.Or(self._s[c]))
        if "h" in symmetries:
            for j in range(self.h - 1):
                add(self._a[j][0] >= self._a[j + 1][0])
        if "m" in symmetries and self.negations:
            for c in range(self.k):
                for j in range(self.h):
                    add(z3.Not(z3.And(self._s[c][j], self._s[c][j + self.h])))
        if "v" in symmetries:
            for c in range(self.k - 1):
                add(self._lex_geq(self._s[c], self._s[c + 1]))

    def _lex_geq(self, u, v):
        """Membership vector u >= v lexicographically (True > False)."""
        z3 = self._z3
        cons = []
        prefix_eq = []
        for ui, vi in zip(u, v):
            cons.append(z3.Implies(z3.And(prefix_eq) if prefix_eq else z3.BoolVal(True, self._ctx),
                                   z3.Or(ui, z3.Not(vi))))
            prefix_eq.append(ui == vi)
        return z3.And(cons)

    def _add(self, p: np.ndarray, y: np.ndarray) -> None:
        z3 = self._z3
        add = self._solver.add
        ctx = self._ctx
        marg = z3.Q(*Fraction(self.margin).limit_denominator(10**9).as_integer_ratio(), ctx=ctx)
        for (px, py), lab in zip(p, y):
            i = self._n
            self._n += 1
            qx = z3.Q(int(round(px * _ROUND)), _ROUND, ctx=ctx)
            qy = z3.Q(int(round(py * _ROUND)), _ROUND, ctx=ctx)
            lits = []
            for j, ((ax, ay), b) in enumerate(zip(self._a, self._b)):
                l_ij = z3.Bool(f"l_{i}_{j}", ctx)
                lhs = ax * qx + ay * qy
                add(z3.Implies(l_ij, lhs <= b), z3.Implies(z3.Not(l_ij), lhs >= b + marg))
                lits.append(l_ij)
            if self.negations:
                lits = lits + [z3.Not(l) for l in lits]
            r_i = z3.Bool(f"r_{i}", ctx)  # example i may be skipped (the tolerance, within a budget)
            (self._r_pos if lab else self._r_neg).append(r_i)
            if lab:
                for c in range(self.k):
                    add(z3.Or([r_i] + [z3.And(s, l) for s, l in zip(self._s[c], lits)]))
            else:
                t = [z3.Bool(f"t_{i}_{c}", ctx) for c in range(self.k)]
                for c in range(self.k):
                    # t_ic -> clause c is false on example i: no selected literal holds
                    add(z3.Implies(t[c], z3.And([z3.Or(z3.Not(s), z3.Not(l)) for s, l in zip(self._s[c], lits)])))
                add(z3.Or([r_i] + t))

    def _rlimit_count(self) -> int:
        st = self._solver.statistics()
        for key in st.keys():
            if key == "rlimit count":
                return int(st.get_key_value(key))
        return 0

    def solve(self, timeout: float, skip_pos: int = 0, skip_neg: int = 0, work: int | None = None) -> SolveResult:
        z3 = self._z3
        t0 = time.monotonic()
        if work is not None and int(work) <= 0:
            return SolveResult("unknown", limit="rlimit")
        if not timeout > 0:
            return SolveResult("unknown", limit="wall")
        self._solver.set("timeout", max(1, int(timeout * 1000)))
        self._solver.set("rlimit", 0 if work is None else int(work))  # z3 counts rlimit per check call
        # this round's skip budgets, switched on by an assumption literal (INCAL-style incremental solving)
        self._round += 1
        on = z3.Bool(f"round_{self._round}", self._ctx)
        for rs, budget in ((self._r_pos, skip_pos), (self._r_neg, skip_neg)):
            if rs:
                self._solver.add(z3.Implies(on, z3.AtMost(*rs, int(max(0, budget)))))
        before = self._rlimit_count()
        res = self._solver.check(on)
        used = max(0, self._rlimit_count() - before)
        if res == z3.unsat:
            return SolveResult("unsat", seconds=time.monotonic() - t0, work=used)
        if res != z3.sat:
            reason = self._solver.reason_unknown()
            if work is not None and used >= int(work):
                limit = "rlimit"
            elif "timeout" in reason or "canceled" in reason:
                limit = "wall"
            else:
                limit = None  # solver trouble (e.g. incomplete), no limit
            return SolveResult("unknown", seconds=time.monotonic() - t0, work=used, limit=limit)
        m = self._solver.model()

        def val(v) -> float:
            r = m.eval(v, model_completion=True)
            return float(Fraction(r.as_fraction())) if z3.is_rational_value(r) else float(r.as_decimal(20).rstrip("?"))

        hs = [[val(ax), val(ay), val(b)] for (ax, ay), b in zip(self._a, self._b)]
        rows = list(hs)
        if self.negations:
            # not(a.p <= b)  ~  (-a).p <= -b - margin (the false side keeps the margin)
            rows += [[-r[0], -r[1], -r[2] - self.margin] for r in hs]
        clauses = []
        for c in range(self.k):
            clauses.append(tuple(j for j, s in enumerate(self._s[c]) if z3.is_true(m.eval(s, model_completion=True))))
        hs_arr, clauses = _compact(np.asarray(rows, dtype=np.float64), clauses)
        out = self._checked(hs_arr, clauses, t0, skip_pos, skip_neg)
        out.work = used
        return out


def _compact(rows: np.ndarray, clauses) -> tuple[np.ndarray, tuple[tuple[int, ...], ...]]:
    """Drop halfspaces no clause uses and renumber."""
    used = sorted({j for c in clauses for j in c})
    remap = {j: n for n, j in enumerate(used)}
    return rows[used].reshape(-1, 3), tuple(tuple(remap[j] for j in c) for c in clauses)


# ---------------------------------------------------------------------------------- MILP


class MilpCnfSolver(CnfSolver):
    """Big-M mixed-integer encoding of ``CNF(k, h)`` learning, solved by HiGHS through cvxpy.

    Variables: ``a`` (h, 2) in [-1, 1], ``b`` (h,) bounded, membership ``s`` (k, h) binary;
    for a positive ``i`` and clause ``c``, binaries ``u_ic`` (h,) pick a selected literal
    that holds (``u <= s``, ``sum u >= 1``, ``a.p_i - b <= M (1 - u)``); for a negative
    ``j``, binaries ``t_j`` (k,) pick a clause (``sum t >= 1``) whose selected literals all
    fail (``a.p_j - b >= margin - M (2 - t_jc - s_ch)``). Rebuilt for every solve.
    """

    name = "milp"

    def __init__(self, k: int, h: int, seed: int = 0, margin: float = MARGIN, normalize: bool = True):
        super().__init__(k, h, seed, margin)
        self.normalize = bool(normalize)

    def solve(self, timeout: float, skip_pos: int = 0, skip_neg: int = 0, work: int | None = None) -> SolveResult:
        import cvxpy as cp

        t0 = time.monotonic()
        if work is not None and int(work) <= 0:
            return SolveResult("unknown", limit="nodes")
        if not timeout > 0:
            return SolveResult("unknown", limit="wall")
        P, y = self.points, self.labels
        pos, neg = P[y], P[~y]
        k, h = self.k, self.h
        pmax = float(np.abs(P).max()) if len(P) else 1.0
        bmax = 2.0 * pmax + 1.0
        big_m = 2.0 * pmax + bmax + 1.0
        a = cp.Variable((h, 2))
        b = cp.Variable(h)
        s = cp.Variable((k, h), boolean=True)
        cons = [a <= 1, a >= -1, b <= bmax, b >= -bmax, cp.sum(s, axis=1) >= 1]
        if self.normalize:  # |a|_inf = 1, as in the z3 encoding: one of four sign/axis choices is tight
            z = cp.Variable((h, 4), boolean=True)
            cons += [cp.sum(z, axis=1) >= 1, a[:, 0] >= 1 - 2 * (1 - z[:, 0]), -a[:, 0] >= 1 - 2 * (1 - z[:, 1]),
                     a[:, 1] >= 1 - 2 * (1 - z[:, 2]), -a[:, 1] >= 1 - 2 * (1 - z[:, 3])]
        if len(pos):
            r_pos = cp.Variable(len(pos), boolean=True)  # skipped positives (the tolerance budget)
            cons += [cp.sum(r_pos) <= int(max(0, skip_pos))]
            slack_pos = pos @ a.T - np.ones((len(pos), 1)) @ cp.reshape(b, (1, h), order="C")  # (n, h)
            for c in range(k):
                u = cp.Variable((len(pos), h), boolean=True)
                cons += [u <= np.ones((len(pos), 1)) @ cp.reshape(s[c], (1, h), order="C"),
                         cp.sum(u, axis=1) >= 1 - r_pos,
                         slack_pos <= big_m * (1 - u)]
        if len(neg):
            slack_neg = neg @ a.T - np.ones((len(neg), 1)) @ cp.reshape(b, (1, h), order="C")
            t = cp.Variable((len(neg), k), boolean=True)
            r_neg = cp.Variable(len(neg), boolean=True)
            cons += [cp.sum(t, axis=1) >= 1 - r_neg, cp.sum(r_neg) <= int(max(0, skip_neg))]
            for c in range(k):
                sc = np.ones((len(neg), 1)) @ cp.reshape(s[c], (1, h), order="C")
                tc = cp.reshape(t[:, c], (len(neg), 1), order="C") @ np.ones((1, h))
                cons += [slack_neg >= self.margin - big_m * (2 - tc - sc)]
        prob = cp.Problem(cp.Minimize(cp.sum(s)), cons)
        remaining = timeout - (time.monotonic() - t0)
        if remaining <= 0:
            return SolveResult("unknown", seconds=time.monotonic() - t0, limit="wall")
        opts = dict(time_limit=float(remaining), random_seed=self.seed % (2**31), mip_rel_gap=1.0, threads=1,
                    output_flag=False)
        if work is not None:
            opts["mip_max_nodes"] = int(work)
        try:
            with _quiet_stdout_fd():
                prob.solve(solver=cp.HIGHS, **opts)
        except cp.error.SolverError:
            return SolveResult("unknown", seconds=time.monotonic() - t0, work=1)
        info = getattr(prob.solver_stats, "extra_stats", None)
        nodes = int(getattr(info, "mip_node_count", 0) or 0)
        used = max(1, nodes)  # every solve costs at least one unit, so a budget always ends a loop of solves
        if prob.status in ("infeasible", "infeasible_inaccurate"):
            return SolveResult("unsat", seconds=time.monotonic() - t0, work=used)

        def _limit() -> str | None:
            if work is not None and nodes >= int(work):
                return "nodes"
            return "wall" if time.monotonic() - t0 >= timeout else None

        if a.value is None or b.value is None or s.value is None:
            return SolveResult("unknown", seconds=time.monotonic() - t0, work=used, limit=_limit())
        # "user_limit" with zero-filled variables, or any inaccurate answer, fails this re-check
        hs = np.column_stack([a.value, b.value])
        clauses = [tuple(int(j) for j in np.flatnonzero(s.value[c] > 0.5)) for c in range(k)]
        hs, clauses = _compact(hs, clauses)
        out = self._checked(hs, clauses, t0, skip_pos, skip_neg)
        out.work = used
        if out.status != "sat":
            out.limit = _limit()
        return out


@contextlib.contextmanager
def _quiet_stdout_fd():
    """Silence file descriptor 1 for a call: HiGHS prints its banner from C even with output_flag off,
    which would corrupt JSON written to stdout (benchmarks)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def make_solver(backend: str, k: int, h: int, seed: int = 0, **options) -> CnfSolver:
    """A fresh solver for ``CNF(k, h)``: ``backend`` is ``"z3"`` or ``"milp"``."""
    if backend == "z3":
        return Z3CnfSolver(k, h, seed=seed, **options)
    if backend == "milp":
        opts = {kk: v for kk, v in options.items() if kk in ("margin", "normalize")}
        return MilpCnfSolver(k, h, seed=seed, **opts)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
