"""Max-margin refinement of a learned CNF (beyond the thesis; cvxpy + OSQP).

The SMT and MILP solvers stop at the first model that fits, so a boundary can sit
anywhere between the positives and the bootstrapped negatives -- often hugging the
negatives, which shrinks the unsafe regions, or off centre, which the thesis's low
negative-class precision (Table 5.4: 0.55-0.73) hints at.

:func:`refine_formula` keeps the discrete structure the solver found and re-solves only
the halfspace coefficients:

1. for every correctly classified positive and every clause, the literal that satisfies
   it with the largest slack;
2. for every correctly classified negative, the clause that rejects it with the largest
   slack (all its literals are then required to be false on it).

Each halfspace ``j`` then has a set ``T_j`` of points that must satisfy it and ``F_j``
that must not, and the coefficient problem splits into one hard-margin SVM per
halfspace, solved together as one QP::

    minimise   sum_j |a_j|^2
    subject to a_j . p - b_j <= -1   (p in T_j),   a_j . q - b_j >= 1   (q in F_j)

The max-margin boundary lies midway between ``T_j`` and ``F_j``; ``position`` moves it
inside the gap: 0.5 is midway, smaller values move it towards the positives (their
side keeps ``position`` of the gap). Because the bootstrapped negatives lie at least
``theta`` inside the unsafe region (Eq. 4.6), the true boundary is closer to the
positives than to the negatives, so values below 0.5 can help -- the benchmark
(``benchmarks/support_learning.py``) measures it. The refined formula classifies every
example of ``T_j`` / ``F_j`` exactly as the unrefined one does (a halfspace whose QP fails keeps its old
coefficients); examples the solver already got wrong (tolerance) are left out.
"""

from __future__ import annotations

import numpy as np

from .formula import Formula, Part, check_points

__all__ = ["refine_formula", "refine_part"]


def _assign(part: Part, pos: np.ndarray, neg: np.ndarray):
    hs = part.halfspaces
    T = [[] for _ in range(len(hs))]
    F = [[] for _ in range(len(hs))]
    if len(pos):
        slack = hs[:, 2][None, :] - pos @ hs[:, :2].T  # >= 0 where the literal holds
        ok = part.cnf(pos)
        for c in part.clauses:
            cols = list(c)
            best = np.asarray(cols)[np.argmax(slack[:, cols], axis=1)]
            for i in np.flatnonzero(ok):
                T[best[i]].append(i)
    if len(neg):
        viol = neg @ hs[:, :2].T - hs[:, 2][None, :]  # > 0 where the literal fails
        ok = ~part.cnf(neg)
        per_clause = np.column_stack([viol[:, list(c)].min(axis=1) for c in part.clauses])
        chosen = np.argmax(per_clause, axis=1)
        for i in np.flatnonzero(ok):
            for j in part.clauses[chosen[i]]:
                F[j].append(i)
    return T, F


def refine_part(part: Part, positives: np.ndarray, negatives: np.ndarray, position: float = 0.5) -> Part:
    """Refine one part (see module doc); returns a new :class:`Part` with the same structure."""
    import cvxpy as cp

    if not 0 < position < 1:
        raise ValueError(f"position must be in (0, 1) (0.5 = max margin), got {position!r}")
    pos = check_points(positives, "positives")
    neg = check_points(negatives, "negatives")
    if not part.clauses or len(part.halfspaces) == 0:
        return part
    T, F = _assign(part, pos, neg)
    todo = [j for j in range(len(part.halfspaces)) if T[j] and F[j]]
    if not todo:
        return part
    # centre the points so the intercepts stay small (better conditioned QP)
    centre = np.vstack([pos, neg]).mean(axis=0)
    a = cp.Variable((len(todo), 2))
    b = cp.Variable(len(todo))
    cons = []
    for r, j in enumerate(todo):
        Pt = pos[T[j]] - centre
        Pf = neg[F[j]] - centre
        cons += [Pt @ a[r] - b[r] <= -1, Pf @ a[r] - b[r] >= 1]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(a)), cons)
    try:
        prob.solve(solver=cp.OSQP, eps_abs=1e-7, eps_rel=1e-7, max_iter=100_000, polish=True)
    except cp.error.SolverError:
        return part
    if a.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        return part
    hs = part.halfspaces.copy()
    for r, j in enumerate(todo):
        av, bv = np.asarray(a.value[r], dtype=np.float64), float(b.value[r])
        # the gap runs from b - 1 (positive side) to b + 1 (negative side); put the boundary at `position`
        b_new = bv - 1 + 2 * position
        scale = np.abs(av).max()
        if not np.isfinite(scale) or scale <= 0:
            continue
        row = np.array([av[0], av[1], b_new + av @ centre]) / scale
        lhs_t = pos[T[j]] @ row[:2] <= row[2]
        lhs_f = neg[F[j]] @ row[:2] > row[2]
        if lhs_t.all() and lhs_f.all():  # OSQP is approximate: keep the old halfspace if a point flipped
            hs[j] = row
    return Part(part.area, hs, part.clauses)


def refine_formula(formula: Formula, positives, negatives, position: float = 0.5) -> Formula:
    """Max-margin refinement of every part of ``formula`` on the given examples."""
    parts = []
    for p in formula.parts:
        if p.area is not None:
            pos = check_points(positives)
            neg = check_points(negatives)
            pos = pos[p.in_area(pos)]
            neg = neg[p.in_area(neg)]
        else:
            pos, neg = positives, negatives
        parts.append(refine_part(p, pos, neg, position))
    meta = dict(formula.meta)
    meta["refined"] = {"position": float(position)}
    return Formula(tuple(parts), meta)
