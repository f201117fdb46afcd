"""A learned formula compiled to stacked arrays, for the per-step penalty (thesis §5.3, Eq. 5.2).

The thesis credits its 10-15% training overhead to "an evaluation in batch of the
neighborhood datapoints" (§5.3). With only ``num_envs * 32`` points per step, the
cost of a formula call is the number of numpy operations, not the arithmetic --
and inside a training loop, between torch and mujoco, every small numpy call costs
several times what it costs in a micro-benchmark (cold caches; measured by
``benchmarks/penalty_overhead.py``). Evaluating ``OR_j (in area_j AND CNF_j)``
part by part and clause by clause takes hundreds of calls for a 16-area Env-3
formula; :class:`CompiledFormula` needs five, whatever the formula's size:

1. every literal of every clause of every part is one row ``(a_x, a_y, b)`` of a
   stacked array laid out ``(W, K, M)`` -- literal slot, clause slot, part. A
   part's closed area box is four more one-literal clauses (``-x <= -x_min``,
   ``x <= x_max``, ``-y <= -y_min``, ``y <= y_max``); clauses are padded to the
   widest one by the never-true literal ``0 <= -1``, parts to the most clauses by
   the always-true clause ``0 <= 1``;
2. one ``(W*K*M, 2) @ (2, N)`` product and one comparison give all literals;
3. OR over the leading ``W`` axis gives the clauses, AND over ``K`` the parts
   (CNF and area), OR over ``M`` gives chi-hat. Reductions over leading axes are
   vectorised elementwise operations, not slow reductions over short trailing axes.

For the neighbourhood, :meth:`CompiledFormula.around` goes two steps further.
``a . (xy + o) <= b`` is ``a . o <= b - a . xy``, and the ``a . o`` of the 32
fixed offsets are computed once, so a step needs one ``(R, 2) @ (2, B)`` product
for the B robots and one broadcast comparison, with no neighbourhood points
built. And only the parts whose area can reach the robots are evaluated (exact
pruning on a grid, :class:`NeighbourhoodEvaluator`), so the arrays a step touches
are those of one or a few areas, not of all 16: in a training loop every
kilobyte a step touches evicts torch's and mujoco's working set, which costs
more than the arithmetic.

:func:`compile_formula` compiles anything with the structure of
:class:`clsafe.support.Formula` (``parts``, each with ``area``, ``halfspaces`` and
``clauses``) and checks that the compiled evaluator agrees with the formula's own
``__call__`` on a fixed probe set (area corners and edges plus seeded uniform
points) before it is used; on any disagreement it returns None and the scorer
keeps calling the formula itself. Sums of products are grouped differently, so
a point lying exactly on a halfspace's line may be classified differently
(rounding); any other point gets the formula's answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CompiledFormula", "NeighbourhoodEvaluator", "compile_formula"]

_FALSE = (0.0, 0.0, -1.0)  # 0 <= -1: a literal that never holds (pads a clause)
_TRUE = (0.0, 0.0, 1.0)  # 0 <= 1: a literal that always holds (a padding clause)


class CompiledFormula:
    """``OR_j (in area_j AND CNF_j)`` over stacked arrays; call on ``(N, 2)``, returns ``(N,)`` bool."""

    variables = ("x", "y")

    def __init__(self, parts: Any) -> None:
        parts = list(parts)
        m = max(len(parts), 1)
        w = max([len(c) for p in parts for c in p.clauses] + [1])
        n_box = 4 if any(p.area is not None for p in parts) else 0
        k = max([len(p.clauses) for p in parts] + [1 if n_box == 0 else 0]) + n_box
        rows = np.empty((w, k, m, 3), dtype=np.float64)
        rows[...] = _FALSE
        for j, part in enumerate(parts):
            hs = np.asarray(part.halfspaces, dtype=np.float64).reshape(-1, 3)
            for kk in range(k - n_box):
                if kk < len(part.clauses):
                    for slot, idx in enumerate(part.clauses[kk]):
                        rows[slot, kk, j] = hs[int(idx)]
                else:
                    rows[0, kk, j] = _TRUE
            if n_box:
                if part.area is None:
                    box = [_TRUE] * 4
                else:
                    x0, y0, x1, y1 = (float(v) for v in part.area)
                    box = [(-1.0, 0.0, -x0), (1.0, 0.0, x1), (0.0, -1.0, -y0), (0.0, 1.0, y1)]
                for i, row in enumerate(box):
                    rows[0, k - n_box + i, j] = row
        # no parts: rows stay all-False, so every clause of the one dummy part fails (empty disjunction)
        self.parts = tuple(parts)
        flat = rows.reshape(-1, 3)
        self.n_parts, self.width, self.n_clauses = len(parts), w, k
        self._m = m
        self._a = np.ascontiguousarray(flat[:, :2])  # (R, 2), R = W*K*M
        self._b = np.ascontiguousarray(flat[:, 2:3])  # (R, 1)

    @property
    def n_rows(self) -> int:
        """R = W*K*M, the stacked literal rows."""
        return self._a.shape[0]

    def _reduce(self, lit: np.ndarray, n: int) -> np.ndarray:
        clauses = np.logical_or.reduce(lit.reshape(self.width, self.n_clauses * self._m * n), axis=0)
        parts = np.logical_and.reduce(clauses.reshape(self.n_clauses, self._m * n), axis=0)
        return np.logical_or.reduce(parts.reshape(self._m, n), axis=0)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        lit = np.less_equal(self._a @ p.T, self._b)  # (R, N)
        return self._reduce(lit, p.shape[0])

    def around(self, offsets: np.ndarray) -> "NeighbourhoodEvaluator":
        """An evaluator of the points ``xy + offsets`` for batches of centres ``xy`` (see module docstring)."""
        return NeighbourhoodEvaluator(self.parts, offsets)


class _Dense:
    """chi-hat of some parts at ``xy[i] + offsets[j]``: ``a . o <= b - a . xy`` with ``a . o`` precomputed."""

    def __init__(self, parts: list, offsets: np.ndarray) -> None:
        self.formula = CompiledFormula(parts)
        self.n_offsets = len(offsets)
        self._ao = np.ascontiguousarray((self.formula._a @ offsets.T)[:, None, :])  # (R, 1, O)
        self._lit: dict[int, np.ndarray] = {}

    def __call__(self, c: np.ndarray) -> np.ndarray:
        b = c.shape[0]
        lit = self._lit.get(b)
        if lit is None:
            lit = self._lit[b] = np.empty((self.formula.n_rows, b, self.n_offsets), dtype=np.bool_)
        slack = self.formula._b - self.formula._a @ c.T  # (R, B): b - a . xy
        np.less_equal(self._ao, slack[:, :, None], out=lit)  # (R, B, O)
        return self.formula._reduce(lit, b * self.n_offsets)


class NeighbourhoodEvaluator:
    """chi-hat at ``xy[i] + offsets[j]`` for all i, j: ``(B, 2) -> (B * O,)`` bool, row ``i * O + j``.

    Exact pruning by locality: the neighbours lie within ``reach = max |o|`` of their
    robot, so a part whose area box, grown by ``reach``, misses the robot's grid
    cell cannot hold any of them, and its disjunct is False there. The bounded
    areas' bounding box, grown by the reach, is cut into a grid of cells about twice
    the reach wide (at most 256 per axis), so most cells see a single area; each
    cell lists the parts that can matter (plus every part without an area);
    a robot outside the grid sees only the parts without an area. A step takes the
    union of the robots' lists and calls ONE dense evaluator over just those parts
    (built once per distinct list and cached), so a 16-area Env-3 formula costs a
    step about what a single area's CNF costs.
    """

    _MAX_CELLS = 256  # per axis
    _MAX_CACHED = 256

    def __init__(self, parts: Any, offsets: np.ndarray) -> None:
        self.parts = list(parts)
        off = np.asarray(offsets, dtype=np.float64).reshape(-1, 2)
        self.offsets = off
        self.n_offsets = len(off)
        reach = float(np.max(np.hypot(off[:, 0], off[:, 1]))) if len(off) else 0.0
        reach = reach * (1.0 + 1e-9) + 1e-12  # conservative against rounding of xy + o
        self.reach = reach
        bounded = [j for j, p in enumerate(self.parts) if p.area is not None]
        self._always = tuple(j for j, p in enumerate(self.parts) if p.area is None)
        self._dense: dict[tuple[int, ...], _Dense | None] = {}
        self._grid = None
        if not bounded:
            return
        boxes = np.array([self.parts[j].area for j in bounded], dtype=np.float64)
        x0, y0 = boxes[:, 0].min() - reach, boxes[:, 1].min() - reach
        x1, y1 = boxes[:, 2].max() + reach, boxes[:, 3].max() + reach
        # cells of about twice the reach (most cells then see one area), at most _MAX_CELLS per axis
        cell = max(2.0 * reach, (x1 - x0) / self._MAX_CELLS, (y1 - y0) / self._MAX_CELLS)
        nx, ny = max(1, int(np.ceil((x1 - x0) / cell))), max(1, int(np.ceil((y1 - y0) / cell)))
        cw, ch = (x1 - x0) / nx, (y1 - y0) / ny
        occupied = np.zeros((nx, ny, len(self.parts)), dtype=bool)
        occupied[:, :, list(self._always)] = True
        for j, (a0, b0, a1, b1) in zip(bounded, boxes):
            # cells [i*cw, (i+1)*cw] that meet the area grown by reach (one cell of slack on each side)
            i0 = max(0, int(np.floor((a0 - reach - x0) / cw)) - 1)
            i1 = min(nx - 1, int(np.floor((a1 + reach - x0) / cw)) + 1)
            k0 = max(0, int(np.floor((b0 - reach - y0) / ch)) - 1)
            k1 = min(ny - 1, int(np.floor((b1 + reach - y0) / ch)) + 1)
            ci = x0 + np.arange(i0, i1 + 1) * cw
            ck = y0 + np.arange(k0, k1 + 1) * ch
            hit_x = (a0 - reach <= ci + cw) & (a1 + reach >= ci)
            hit_y = (b0 - reach <= ck + ch) & (b1 + reach >= ck)
            occupied[i0:i1 + 1, k0:k1 + 1, j] = hit_x[:, None] & hit_y[None, :]
        sets, ids = np.unique(occupied.reshape(nx * ny, -1), axis=0, return_inverse=True)
        self._sets = [tuple(int(j) for j in np.flatnonzero(row)) for row in sets]
        self._cell_ids = ids.reshape(nx, ny).tolist()  # nested lists: fast scalar lookup
        self._grid = (x0, y0, cw, ch, nx, ny)

    def _relevant(self, c: np.ndarray) -> tuple[int, ...]:
        if self._grid is None:
            return self._always
        x0, y0, cw, ch, nx, ny = self._grid
        ids, sets = self._cell_ids, self._sets
        if len(c) == 1:
            fx, fy = (float(c[0, 0]) - x0) / cw, (float(c[0, 1]) - y0) / ch
            if 0.0 <= fx < nx and 0.0 <= fy < ny:
                return sets[ids[int(fx)][int(fy)]]
            return self._always
        union: set[int] = set()
        for fx, fy in zip(((c[:, 0] - x0) / cw).tolist(), ((c[:, 1] - y0) / ch).tolist()):
            union.update(sets[ids[int(fx)][int(fy)]] if (0.0 <= fx < nx and 0.0 <= fy < ny) else self._always)
        return tuple(sorted(union))

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        c = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        key = self._relevant(c)
        dense = self._dense.get(key, False)
        if dense is False:
            if len(self._dense) >= self._MAX_CACHED:
                self._dense.clear()
            dense = self._dense[key] = _Dense([self.parts[j] for j in key], self.offsets) if key else None
        if dense is None:  # no part can hold a neighbour: all unsafe
            return np.zeros(len(c) * self.n_offsets, dtype=np.bool_)
        return dense(c)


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
