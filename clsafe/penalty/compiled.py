"""A learned formula compiled to stacked arrays, for the per-step penalty (thesis §5.3, Eq. 5.2).

The thesis credits its 10-15% training overhead to "an evaluation in batch of the
neighborhood datapoints" (§5.3). With only ``num_envs * 32`` points per step, the
cost of a formula call is the number of numpy operations, not the arithmetic:
evaluating ``OR_j (in area_j AND CNF_j)`` part by part and clause by clause takes
hundreds of operations for a 16-area Env-3 formula. :class:`CompiledFormula`
evaluates the same formula in about ten, whatever its size:

1. every literal of every clause of every part is one row ``(a_x, a_y, b)`` of a
   stacked array laid out ``(W, K, M)`` -- literal slot, clause slot, part -- with
   clauses padded to the widest one by an always-False literal ``0 <= -1`` and
   parts padded to the most clauses by an always-True clause ``0 <= 1``;
2. one ``(W*K*M, 2) @ (2, N)`` product and one comparison give all literals;
3. OR over the leading ``W`` axis gives the clauses, AND over ``K`` the CNFs,
   the area boxes (closed, as :meth:`clsafe.support.formula.Part.in_area`) mask
   them, and OR over ``M`` gives chi-hat.

Reductions run over leading axes, so each is a handful of vectorised elementwise
operations rather than a slow reduction over a short trailing axis.

:func:`compile_formula` compiles anything with the structure of
:class:`clsafe.support.Formula` (``parts``, each with ``area``, ``halfspaces`` and
``clauses``) and checks that the compiled evaluator agrees with the formula's own
``__call__`` on a fixed probe set (area corners and edges plus seeded uniform
points) before it is used; on any disagreement it returns None and the scorer
keeps calling the formula itself. The two compute the same dot products, so they
can differ at most by rounding on a halfspace's boundary line.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CompiledFormula", "compile_formula"]

_FALSE = (0.0, 0.0, -1.0)  # 0 <= -1: a literal that never holds (pads a clause)
_TRUE = (0.0, 0.0, 1.0)  # 0 <= 1: a literal that always holds (a padding clause)


class CompiledFormula:
    """``OR_j (in area_j AND CNF_j)`` over stacked arrays; call on ``(N, 2)``, returns ``(N,)`` bool."""

    variables = ("x", "y")

    def __init__(self, parts: Any) -> None:
        parts = list(parts)
        m = len(parts)
        w = max([len(c) for p in parts for c in p.clauses] + [1])
        k = max([len(p.clauses) for p in parts] + [1])
        rows = np.empty((w, k, max(m, 1), 3), dtype=np.float64)
        rows[...] = _FALSE
        lo = np.full((max(m, 1), 2), -np.inf)
        hi = np.full((max(m, 1), 2), np.inf)
        for j, part in enumerate(parts):
            hs = np.asarray(part.halfspaces, dtype=np.float64).reshape(-1, 3)
            for kk in range(k):
                if kk < len(part.clauses):
                    for slot, idx in enumerate(part.clauses[kk]):
                        rows[slot, kk, j] = hs[int(idx)]
                else:
                    rows[0, kk, j] = _TRUE
            if part.area is not None:
                x0, y0, x1, y1 = (float(v) for v in part.area)
                lo[j] = (x0, y0)
                hi[j] = (x1, y1)
        if m == 0:  # no parts: False everywhere (an empty disjunction)
            rows[0, :, 0] = _FALSE
        flat = rows.reshape(-1, 3)
        self.n_parts, self.width, self.n_clauses = m, w, k
        self._a = np.ascontiguousarray(flat[:, :2])  # (W*K*M, 2)
        self._b = np.ascontiguousarray(flat[:, 2:3])  # (W*K*M, 1)
        self._x0, self._y0 = lo[:, 0:1].copy(), lo[:, 1:2].copy()  # (M, 1)
        self._x1, self._y1 = hi[:, 0:1].copy(), hi[:, 1:2].copy()

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        n = p.shape[0]
        m = max(self.n_parts, 1)
        lit = np.less_equal(self._a @ p.T, self._b).reshape(self.width, self.n_clauses * m, n)
        clauses = np.logical_or.reduce(lit, axis=0).reshape(self.n_clauses, m, n)
        cnf = np.logical_and.reduce(clauses, axis=0)  # (M, N)
        x, y = p[:, 0], p[:, 1]
        cnf &= self._x0 <= x
        cnf &= x <= self._x1
        cnf &= self._y0 <= y
        cnf &= y <= self._y1
        return np.logical_or.reduce(cnf, axis=0)


def _probe_points(parts: list, seed: int = 0, n: int = 4096) -> np.ndarray:
    boxes = np.array([p.area for p in parts if p.area is not None], dtype=np.float64).reshape(-1, 4)
    if len(boxes):
        x0, y0 = boxes[:, 0].min(), boxes[:, 1].min()
        x1, y1 = boxes[:, 2].max(), boxes[:, 3].max()
    else:
        x0 = y0 = -5.0
        x1 = y1 = 5.0
    mx, my = 0.1 * (x1 - x0), 0.1 * (y1 - y0)
    rng = np.random.default_rng(seed)
    uniform = rng.uniform((x0 - mx, y0 - my), (x1 + mx, y1 + my), size=(n, 2))
    edges = []
    for bx0, by0, bx1, by1 in boxes:  # corners and edge midpoints: the closed-box semantics
        xs, ys = (bx0, 0.5 * (bx0 + bx1), bx1), (by0, 0.5 * (by0 + by1), by1)
        edges += [(x, y) for x in xs for y in ys]
    return np.vstack([uniform, np.asarray(edges, dtype=np.float64).reshape(-1, 2)])


def compile_formula(formula: Any) -> CompiledFormula | None:
    """A :class:`CompiledFormula` equal to ``formula`` on the probe set, or None if it cannot be compiled.

    ``formula`` must have the structure of :class:`clsafe.support.Formula` (Eq. 5.2):
    ``formula.parts``, each with ``area`` (a box or None), ``halfspaces`` ``(h, 3)``
    and ``clauses`` (tuples of row indices). Anything else returns None.
    """
    parts = getattr(formula, "parts", None)
    if parts is None:
        return None
    try:
        parts = list(parts)
        for p in parts:
            _ = (p.area, p.halfspaces, p.clauses)
        compiled = CompiledFormula(parts)
        probe = _probe_points(parts)
        expected = np.asarray(formula(probe))
        if expected.shape != (len(probe),) or expected.dtype != np.bool_:
            return None
        if not np.array_equal(compiled(probe), expected):
            return None
    except (AttributeError, TypeError, ValueError, IndexError):
        return None
    return compiled
