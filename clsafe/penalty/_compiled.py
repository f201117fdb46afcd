"""Private: a learned formula (Eq. 5.2) compiled for the per-step neighbourhood penalty (Eq. 4.9, §5.3).

:func:`compile_formula` stacks the formula into :class:`CompiledFormula` (one product and one comparison
per call) and checks it against the formula's own ``__call__`` on a probe set (None on a disagreement:
the scorer then calls the formula itself). :meth:`CompiledFormula.around` gives the
:class:`NeighbourhoodEvaluator` that :class:`clsafe.penalty.NeighbourhoodScorer` calls at each step: most
robots cost a grid-cell lookup, the others a bitmask formula restricted to their cell. Only a point exactly
on a halfspace's line can round the other way. ``benchmarks/penalty_overhead.py`` measures the saving.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Any

import numpy as np

__all__ = ["CompiledFormula", "NeighbourhoodEvaluator", "compile_formula"]

# a grid cell's status: chi-hat at its robots' neighbours varies / is True at all / is False at all
MIXED, SAFE, UNSAFE = 0, 1, 2

_FALSE = (0.0, 0.0, -1.0)  # 0 <= -1: a literal that never holds (pads a clause)
_TRUE = (0.0, 0.0, 1.0)  # 0 <= 1: a literal that always holds (a padding clause)


class CompiledFormula:
    """``OR_j (in area_j AND CNF_j)`` over stacked arrays; call on ``(N, 2)``, returns ``(N,)`` bool."""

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


class _Part:
    """A part ``(area, halfspaces, clauses)`` with the structure of :class:`clsafe.support.Part` (a restricted copy)."""

    __slots__ = ("area", "halfspaces", "clauses")

    def __init__(self, area: Any, halfspaces: np.ndarray, clauses: tuple) -> None:
        self.area, self.halfspaces, self.clauses = area, halfspaces, clauses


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


class _Masks:
    """A small restricted formula at one robot's 32 neighbours in pure Python: bitmasks, no numpy call.

    For a literal ``a . (xy + o) <= b``, i.e. ``a . o <= b - a . xy``, the offsets that
    satisfy it are a prefix of the offsets sorted by ``a . o``: one bisection finds the
    prefix, and a precomputed bitmask (bit j = offset j) holds it. A clause is the OR of
    its literals' masks, a part the AND of its clauses (its area box is four more
    one-literal clauses), chi-hat the OR of the parts; the unsafe count is
    ``O - popcount``. The literals are those of :class:`_Dense` (``a . o`` from the same
    numpy product, compared by ``<=`` with ``b - a . xy``), with ``a . xy`` summed in
    Python. The undecided literals of a MIXED cell may pass through it, and there, as for any
    compiled evaluation, only a point exactly on a line can be classified differently
    from :meth:`clsafe.support.Formula.__call__` (rounding; module docstring).
    """

    def __init__(self, parts: list, offsets: np.ndarray) -> None:
        self.n_offsets = o = len(offsets)
        self.full = (1 << o) - 1
        rows: list[tuple[float, float, float]] = []
        self.parts: list[list[list[int]]] = []
        for part in parts:
            hs = np.asarray(part.halfspaces, dtype=np.float64).reshape(-1, 3)
            clauses = []
            for clause in part.clauses:
                lits = []
                for i in clause:
                    lits.append(len(rows))
                    rows.append(tuple(float(v) for v in hs[int(i)]))
                clauses.append(lits)
            if part.area is not None:
                x0, y0, x1, y1 = (float(v) for v in part.area)
                for row in ((-1.0, 0.0, -x0), (1.0, 0.0, x1), (0.0, -1.0, -y0), (0.0, 1.0, y1)):
                    clauses.append([len(rows)])
                    rows.append(row)
            self.parts.append(clauses)
        a = np.array([r[:2] for r in rows], dtype=np.float64).reshape(-1, 2)
        self.rows = rows
        ao = a @ np.asarray(offsets, dtype=np.float64).T  # (R, O), as _Dense computes it
        order = np.argsort(ao, axis=1, kind="stable")
        self.sorted: list[list[float]] = np.take_along_axis(ao, order, axis=1).tolist()
        prefix = np.bitwise_or.accumulate(np.left_shift(np.int64(1), order.astype(np.int64)), axis=1)
        self.prefix: list[list[int]] = [[0] + row for row in prefix.tolist()]  # int64 masks: at most 62 offsets

    def safe_mask(self, x: float, y: float) -> int:
        """Bit j set when chi-hat is True at ``(x, y) + offsets[j]``."""
        slack = [b - (ax * x + ay * y) for ax, ay, b in self.rows]
        srt, pre, full = self.sorted, self.prefix, self.full
        out = 0
        for clauses in self.parts:
            pm = full
            for lits in clauses:
                cm = 0
                for r in lits:
                    cm |= pre[r][bisect_right(srt[r], slack[r])]
                pm &= cm
                if not pm:
                    break
            out |= pm
            if out == full:
                break
        return out


def _boxes_cover(q: tuple, boxes: list) -> bool:
    """Whether the closed boxes ``(x0, y0, x1, y1)`` together cover the closed box ``q``.

    The boxes' edges cut ``q`` into elementary rectangles that no edge crosses; each
    lies in a box exactly when its centre does, so ``q`` is covered when every centre is.
    """
    qx0, qy0, qx1, qy1 = q
    xs = sorted({qx0, qx1, *(v for b in boxes for v in (b[0], b[2]) if qx0 < v < qx1)})
    ys = sorted({qy0, qy1, *(v for b in boxes for v in (b[1], b[3]) if qy0 < v < qy1)})
    for xa, xb in zip(xs[:-1], xs[1:]):
        cx = 0.5 * (xa + xb)
        for ya, yb in zip(ys[:-1], ys[1:]):
            cy = 0.5 * (ya + yb)
            if not any(b[0] <= cx <= b[2] and b[1] <= cy <= b[3] for b in boxes):
                return False
    return True


def _axis_edges(lo: np.ndarray, hi: np.ndarray, reach: float, max_cells: int) -> np.ndarray:
    """Cell edges along one axis: every area edge +- reach is an edge; segments are cut to ~2 reach.

    The segments between consecutive breakpoints are split into pieces about twice the
    reach wide; if that gives more than ``max_cells`` cells, the widest segments stay
    one wide cell between two cells of 2 reach (a far band of an ``outside_is_safe``
    formula needs no fine cells, but a robot just past the extents is in a small one).
    """
    br = np.unique(np.concatenate([lo - reach, lo + reach, hi - reach, hi + reach]))
    widths = np.diff(br)
    pieces = np.maximum(1, np.ceil(widths / (2.0 * reach))).astype(np.int64)
    whole = np.zeros(len(widths), dtype=bool)
    for j in np.argsort(-widths, kind="stable"):
        if pieces.sum() <= max_cells:
            break
        pieces[j], whole[j] = 3, True
    edges = [br[:1]]
    for a, b, n, w in zip(br[:-1], br[1:], pieces.tolist(), whole.tolist()):
        if w:  # one wide cell, with a cell of 2 reach at each end (robots just past an edge stay decidable)
            edges.append(np.array([a + 2.0 * reach, b - 2.0 * reach, b]) if b - a > 6.0 * reach else np.array([b]))
        else:
            edges.append(np.linspace(a, b, n + 1)[1:])
    out = np.concatenate(edges)
    out[-1] = br[-1]
    return out


class NeighbourhoodEvaluator:
    """How many of the points ``xy[i] + offsets[j]`` chi-hat calls unsafe, per robot ``i`` (Eq. 4.9's count).

    Exact pruning by locality: the neighbours lie within ``reach = max |o|`` of their
    robot, so a part whose area box, grown by ``reach``, misses the robot's grid
    cell cannot hold any of them, and its disjunct is False there. The bounded
    areas' bounding box, grown by the reach, is cut into a grid whose lines are the
    area edges plus and minus the reach, with the segments between them cut into
    cells about twice the reach wide (at most 256 per axis; the widest segments, such
    as the far bands of :func:`clsafe.pipeline.outside_is_safe`, stay one cell). Each
    cell lists the parts that can matter (plus every part without an area) and has a
    status (:meth:`_cell_status`): ``SAFE`` or ``UNSAFE`` when chi-hat provably has
    that value at every neighbour of every robot in the cell, else ``MIXED``.

    :meth:`unsafe_count_list` answers a robot in a decided cell by table lookup (most of
    an arena is far from every learned boundary), one in a ``MIXED`` cell with the cell's
    restricted bitmask formula (:meth:`_dense_of_cell`, no numpy call), and one outside
    the grid, which sees only the parts without an area, with a dense evaluation of those.
    """

    _MAX_CELLS = 256  # per axis
    _MAX_OFFSETS = 62  # the restricted formulas' masks are int64 (the neighbourhood has 32 offsets)
    _MAX_JOINT = 20000  # cells checked for joint coverage at construction (a Python loop)

    def __init__(self, parts: Any, offsets: np.ndarray) -> None:
        self.parts = list(parts)
        off = np.asarray(offsets, dtype=np.float64).reshape(-1, 2)
        if len(off) > self._MAX_OFFSETS:
            raise ValueError(f"at most {self._MAX_OFFSETS} offsets (the neighbourhood has 32), got {len(off)}")
        self.offsets = off
        self.n_offsets = len(off)
        reach = float(np.max(np.hypot(off[:, 0], off[:, 1]))) if len(off) else 0.0
        reach = reach * (1.0 + 1e-9) + 1e-12  # conservative against rounding of xy + o
        self.reach = reach
        bounded = [j for j, p in enumerate(self.parts) if p.area is not None]
        self._always = tuple(j for j, p in enumerate(self.parts) if p.area is None)
        self._outside: _Dense | None | bool = False  # the parts without an area, densely (built on first use)
        self._grid = None
        if not bounded:
            return
        boxes = np.array([self.parts[j].area for j in bounded], dtype=np.float64)
        ex = _axis_edges(boxes[:, 0], boxes[:, 2], reach, self._MAX_CELLS)
        ey = _axis_edges(boxes[:, 1], boxes[:, 3], reach, self._MAX_CELLS)
        nx, ny = len(ex) - 1, len(ey) - 1
        sx = 1e-9 * (1.0 + float(np.max(np.abs(ex))))  # rounding slack of the cell boxes
        sy = 1e-9 * (1.0 + float(np.max(np.abs(ey))))
        occupied = np.zeros((nx, ny, len(self.parts)), dtype=bool)
        occupied[:, :, list(self._always)] = True
        for j, (a0, b0, a1, b1) in zip(bounded, boxes):
            # cells [ex[i], ex[i+1]] x [ey[k], ey[k+1]] that meet the area grown by reach (and the slack)
            hit_x = (ex[:-1] - sx <= a1 + reach) & (ex[1:] + sx >= a0 - reach)
            hit_y = (ey[:-1] - sy <= b1 + reach) & (ey[1:] + sy >= b0 - reach)
            occupied[:, :, j] = hit_x[:, None] & hit_y[None, :]
        sets, ids = np.unique(occupied.reshape(nx * ny, -1), axis=0, return_inverse=True)
        self._sets = [tuple(int(j) for j in np.flatnonzero(row)) for row in sets]
        self._cell_ids = ids.reshape(nx, ny).tolist()  # nested lists: fast scalar lookup
        self._grid = (ex, ey)
        self._edges = (ex.tolist(), ey.tolist())
        self._slack = (sx, sy)
        self._status = self._cell_status(ex, ey, sx, sy).tolist()
        self._cell_dense: dict[tuple[int, int], _Masks | None] = {}

    def _cell_status(self, ex: np.ndarray, ey: np.ndarray, sx: float, sy: float) -> np.ndarray:
        """``(nx, ny)`` int8: ``SAFE`` / ``UNSAFE`` where chi-hat is provably constant at every neighbour, else MIXED.

        A robot in cell ``(i, k)`` has all its neighbours in the cell grown by the reach
        (plus a rounding slack), a box ``Q``. A part's CNF is True on all of ``Q`` clipped
        to its closed area when every clause has a literal ``a . q <= b`` whose maximum
        over the clipped box's corners is below ``b`` by a margin, and False on all of it
        when some clause has only literals whose minimum exceeds ``b`` by the margin (an
        empty clause is always False). The cell is ``SAFE`` when the areas of the parts
        True there cover ``Q`` (one area, or jointly, as a tiling of sub-areas does at
        its edges), ``UNSAFE`` when every part misses ``Q`` or is False on it. The
        margin, ``1e-9`` of the terms' magnitude, is millions of times any rounding
        error of ``a . (xy + o)``, so on a decided cell every evaluation order --
        :meth:`clsafe.support.Formula.__call__` on the points included -- gives the
        same answer. Both tests are sufficient, not necessary: a cell they cannot
        decide stays ``MIXED`` and is evaluated densely.
        """
        nx, ny = len(ex) - 1, len(ey) - 1
        qx0 = np.repeat(ex[:-1] - self.reach - sx, ny)
        qx1 = np.repeat(ex[1:] + self.reach + sx, ny)
        qy0 = np.tile(ey[:-1] - self.reach - sy, nx)
        qy1 = np.tile(ey[1:] + self.reach + sy, nx)
        n = nx * ny
        true_on = np.zeros((len(self.parts), n), dtype=bool)  # the part is True on all of Q inside its area
        unsafe = np.ones(n, dtype=bool)
        for j, part in enumerate(self.parts):
            if part.area is None:
                cx0, cx1, cy0, cy1 = qx0, qx1, qy0, qy1
                meets = np.ones(n, dtype=bool)
            else:  # Q clipped to the closed area: the part can only be True there
                a0, b0, a1, b1 = (float(v) for v in part.area)
                cx0, cx1 = np.maximum(qx0, a0), np.minimum(qx1, a1)
                cy0, cy1 = np.maximum(qy0, b0), np.minimum(qy1, b1)
                meets = (qx1 >= a0) & (qx0 <= a1) & (qy1 >= b0) & (qy0 <= b1)
            cnf_true, cnf_false = self._cnf_on_boxes(part, cx0, cx1, cy0, cy1)
            true_on[j] = meets & cnf_true
            unsafe &= ~meets | cnf_false
        covered = np.zeros(n, dtype=bool)  # one part's area holds all of Q and its CNF is True there
        for j, part in enumerate(self.parts):
            if part.area is None:
                covered |= true_on[j]
            else:
                a0, b0, a1, b1 = (float(v) for v in part.area)
                covered |= true_on[j] & (qx0 >= a0) & (qx1 <= a1) & (qy0 >= b0) & (qy1 <= b1)
        # Q straddling area edges (a tiling of sub-areas, Alg. 4): covered jointly by the True parts' areas
        joint = np.flatnonzero(~covered & ~unsafe & (true_on.sum(axis=0) >= 2))
        if len(joint) <= self._MAX_JOINT:
            areas = [p.area for p in self.parts]
            for c in joint.tolist():
                boxes = [areas[j] for j in np.flatnonzero(true_on[:, c]).tolist()]
                covered[c] = _boxes_cover((qx0[c], qy0[c], qx1[c], qy1[c]), boxes)
        status = np.full(n, MIXED, dtype=np.int8)
        status[unsafe] = UNSAFE
        status[covered] = SAFE
        return status.reshape(nx, ny)

    @staticmethod
    def _literal_bounds(part: Any, x0: np.ndarray, x1: np.ndarray, y0: np.ndarray,
                        y1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(C, h)``: each literal of ``part`` True on ALL / False on ALL of each of the ``C`` boxes
        (sufficient tests, with a margin far above rounding)."""
        hs = np.asarray(part.halfspaces, dtype=np.float64).reshape(-1, 3)
        ax, ay, b = hs[:, 0], hs[:, 1], hs[:, 2]
        big = np.maximum(np.maximum(np.abs(x0), np.abs(x1)), np.maximum(np.abs(y0), np.abs(y1)))[:, None]
        hi = (np.where(ax > 0, x1[:, None], x0[:, None]) * ax
              + np.where(ay > 0, y1[:, None], y0[:, None]) * ay)  # (C, h): max of a . q over the box
        lo = (np.where(ax > 0, x0[:, None], x1[:, None]) * ax
              + np.where(ay > 0, y0[:, None], y1[:, None]) * ay)  # min of a . q over the box
        margin = 1e-9 * (1.0 + np.abs(b) + (np.abs(ax) + np.abs(ay)) * big)
        return hi <= b - margin, lo > b + margin

    @classmethod
    def _cnf_on_boxes(cls, part: Any, x0: np.ndarray, x1: np.ndarray, y0: np.ndarray,
                      y1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether a part's CNF is True on ALL / False on ALL of each box (sufficient tests, with a margin)."""
        n = len(x0)
        lit_true, lit_false = cls._literal_bounds(part, x0, x1, y0, y1)
        cnf_true = np.ones(n, dtype=bool)
        cnf_false = np.zeros(n, dtype=bool)
        for clause in part.clauses:
            idx = [int(j) for j in clause]
            if idx:
                cnf_true &= lit_true[:, idx].any(axis=1)
                cnf_false |= lit_false[:, idx].all(axis=1)
            else:  # an empty clause is False everywhere
                cnf_true[:] = False
                cnf_false[:] = True
        return cnf_true, cnf_false

    def _evaluate(self, c: np.ndarray) -> np.ndarray:
        """chi-hat at every neighbour of robots ``c`` that no grid cell holds: the parts without an area, densely."""
        if self._outside is False:
            self._outside = _Dense([self.parts[j] for j in self._always], self.offsets) if self._always else None
        if self._outside is None:  # no part can hold a neighbour: all unsafe
            return np.zeros(len(c) * self.n_offsets, dtype=np.bool_)
        return self._outside(c)

    def _q_box(self, cell: tuple[int, int]) -> tuple[float, float, float, float]:
        """The box ``Q`` holding every neighbour of a robot in ``cell`` (see :meth:`_cell_status`)."""
        (ex, ey), (sx, sy), r = self._edges, self._slack, self.reach
        i, k = cell
        return ex[i] - r - sx, ey[k] - r - sy, ex[i + 1] + r + sx, ey[k + 1] + r + sy

    def _dense_of_cell(self, cell: tuple[int, int]) -> "_Masks | None":
        """A dense evaluator of chi-hat restricted to ``Q`` of a MIXED cell, built on first use and cached.

        On ``Q`` most literals are decided (the margin tests of :meth:`_cell_status`):
        a clause with a literal True on all of ``Q`` (clipped to the part's area) is
        dropped, a literal False on all of it is dropped from its clause, a part False
        on ``Q`` is dropped, and an area holding all of ``Q`` needs no box test. What
        remains is usually one clause of one or two literals: a few rows instead of
        every row of the cell's parts, evaluated by :class:`_Masks` without numpy.
        Decided literals are decided for every evaluation order (the margin), so the
        restricted formula equals chi-hat at every neighbour.
        """
        dense = self._cell_dense.get(cell, False)
        if dense is not False:
            return dense
        qx0, qy0, qx1, qy1 = self._q_box(cell)
        kept = []
        for j in self._sets[self._cell_ids[cell[0]][cell[1]]]:
            part = self.parts[j]
            area = part.area
            if area is not None:
                a0, b0, a1, b1 = (float(v) for v in area)
                if qx1 < a0 or qx0 > a1 or qy1 < b0 or qy0 > b1:
                    continue
                box = (max(qx0, a0), min(qx1, a1), max(qy0, b0), min(qy1, b1))
                if qx0 >= a0 and qx1 <= a1 and qy0 >= b0 and qy1 <= b1:
                    area = None  # Q lies in the area: no box test
            else:
                box = (qx0, qx1, qy0, qy1)
            one = [np.array([v]) for v in box]
            hs = np.asarray(part.halfspaces, dtype=np.float64).reshape(-1, 3)
            lit_true, lit_false = (v[0].tolist() for v in self._literal_bounds(part, *one))
            clauses, false_part = [], False
            for clause in part.clauses:
                idx = [int(i) for i in clause]
                if not idx:
                    false_part = True
                    break
                if any(lit_true[i] for i in idx):
                    continue  # True on the whole clipped box
                keep = [i for i in idx if not lit_false[i]]
                if not keep:
                    false_part = True
                    break
                clauses.append(tuple(keep))
            if false_part:
                continue
            used = sorted({i for c in clauses for i in c})
            remap = {i: n for n, i in enumerate(used)}
            kept.append(_Part(area, hs[used] if used else np.zeros((0, 3)),
                              tuple(tuple(remap[i] for i in c) for c in clauses)))
        dense = _Masks(kept, self.offsets) if kept else None
        if len(self._cell_dense) >= 4096:
            self._cell_dense.clear()
        self._cell_dense[cell] = dense
        return dense

    def cell_status(self, xy: np.ndarray) -> list[int]:
        """``SAFE``, ``UNSAFE`` or ``MIXED`` for each robot of ``xy`` ``(B, 2)`` (see :meth:`_cell_status`)."""
        c = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self._grid is None:
            return [MIXED] * len(c)
        (ex, ey), status = self._edges, self._status
        nx, ny = len(ex) - 1, len(ey) - 1
        out = []
        for x, y in c.tolist():
            i, k = bisect_right(ex, x) - 1, bisect_right(ey, y) - 1
            out.append(status[i][k] if (0 <= i < nx and 0 <= k < ny) else MIXED)
        return out

    def unsafe_count_list(self, positions: list) -> list[int]:
        """:meth:`unsafe_counts` for a list of ``(x, y)`` float pairs, as a list of ints (the wrappers' per-step call).

        Robots in decided cells and in MIXED cells need no numpy call at all.
        """
        o = self.n_offsets
        if self._grid is None:
            return self.unsafe_counts(np.array(positions, dtype=np.float64).reshape(-1, 2)).tolist()
        (ex, ey), status = self._edges, self._status
        nx, ny = len(ex) - 1, len(ey) - 1
        out = []
        for x, y in positions:
            i, k = bisect_right(ex, x) - 1, bisect_right(ey, y) - 1
            if not (0 <= i < nx and 0 <= k < ny):
                c = np.array([[x, y]], dtype=np.float64)
                out.append(int(o - np.count_nonzero(self._evaluate(c))))
                continue
            s = status[i][k]
            if s == SAFE:
                out.append(0)
            elif s == UNSAFE:
                out.append(o)
            else:
                masks = self._dense_of_cell((i, k))
                out.append(o if masks is None else o - masks.safe_mask(x, y).bit_count())
        return out

    def unsafe_counts(self, xy: np.ndarray) -> np.ndarray:
        """``(B,)`` int64: how many of each robot's neighbours chi-hat calls unsafe.

        A robot in a decided cell costs a table lookup (0 or ``n_offsets``, no numpy
        evaluation); a robot in a ``MIXED`` cell is evaluated with its cell's
        restricted formula (:meth:`_dense_of_cell`, bitmasks); a robot outside the
        grid densely, with the parts without an area (:meth:`unsafe_count_list`).
        """
        c = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        o = self.n_offsets
        if self._grid is None:
            return o - np.count_nonzero(self._evaluate(c).reshape(len(c), o), axis=1).astype(np.int64)
        return np.array(self.unsafe_count_list(c.tolist()), dtype=np.int64)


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
