"""The robot's neighbourhood N(i) and its batched scoring by a learned formula (thesis §4.3.1).

Figure 4.5 of the thesis: at every step the robot's neighbourhood is 32 points on
two circles centred on the robot, of radius ``d_s`` and ``2 d_s``, where ``d_s`` is
the mean distance the first agent travelled in one step (estimated from its test
trajectories by :meth:`clsafe.trajectories.TrajectoryDataset.step_distance`).

Angular layout (our documented choice; the thesis's figure shows two rings of 16
but gives no angles)::

                 outer ring, r = 2 d_s: angles (k + 1/2) * 22.5 deg
               .   o   .   o   .            k = 0..15
             o               o
           .     x   x   x     .            inner ring, r = d_s: angles k * 22.5 deg
          o    x           x    o           (the first point on the +x axis)
          .   x      R      x   .
          o    x           x    o           R = robot, x = inner, o = outer
           .     x   x   x     .
             o               o
               .   o   .   o   .

The outer ring is rotated by half a step (11.25 deg), so the 32 directions
interleave and no outer point hides behind an inner one: together they probe 32
distinct headings, every 11.25 deg, at two look-ahead distances (one and two steps).

Rows ``0..15`` of :func:`neighbourhood_offsets` are the inner ring, rows ``16..31``
the outer ring, each counter-clockwise from its first angle.

Only numpy is imported here: this module does not pull in torch or stable-baselines3.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from clsafe.penalty.coefficient import check_P
from clsafe.penalty._compiled import compile_formula

__all__ = [
    "POINTS_PER_RING",
    "NEIGHBOURHOOD_SIZE",
    "OUTER_RING_ROTATION",
    "neighbourhood_offsets",
    "neighbourhood",
    "neighbourhood_penalty",
    "NeighbourhoodScorer",
    "check_formula",
    "check_step_distance",
]

POINTS_PER_RING = 16
"""Points on each circle (thesis Fig. 4.5: 32 samples on two circumferences)."""

NEIGHBOURHOOD_SIZE = 2 * POINTS_PER_RING
"""``|N(i)|`` = 32 in Eq. 4.9."""

OUTER_RING_ROTATION = math.pi / POINTS_PER_RING
"""Rotation of the outer ring: half the angular step (11.25 deg), so the rings interleave."""


def check_step_distance(d_s: Any) -> float:
    """Return ``d_s`` as a float, or raise ``ValueError`` if it is not a finite positive number.

    An object with a ``step_distance()`` method (a
    :class:`clsafe.trajectories.TrajectoryDataset`) is accepted too: its estimate is
    used, as the thesis estimates d_s from the first agent's test trajectories (§4.3.1).
    """
    method = getattr(d_s, "step_distance", None)
    if callable(method):
        d_s = method()
    if isinstance(d_s, bool):
        raise ValueError(f"d_s must be a positive float (the mean step distance), got {d_s!r}")
    try:
        value = float(d_s)
    except (TypeError, ValueError):
        raise ValueError(
            f"d_s must be a positive float (the mean step distance, e.g. dataset.step_distance()), got {d_s!r}"
        ) from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(
            f"d_s must be a finite number > 0 (the mean step distance, e.g. dataset.step_distance()), got {d_s!r}"
        )
    return value


def neighbourhood_offsets(d_s: float) -> np.ndarray:
    """The 32 offsets of N(i) relative to the robot, a read-only ``(32, 2)`` float64 array.

    Rows 0-15: radius ``d_s`` at angles ``k * 2pi/16``; rows 16-31: radius ``2 d_s``
    at angles ``(k + 1/2) * 2pi/16`` (thesis §4.3.1, Fig. 4.5; module docstring).
    """
    d = check_step_distance(d_s)
    k = np.arange(POINTS_PER_RING, dtype=np.float64)
    step = 2.0 * math.pi / POINTS_PER_RING
    inner = k * step
    outer = k * step + OUTER_RING_ROTATION
    angles = np.concatenate([inner, outer])
    radii = np.concatenate([np.full(POINTS_PER_RING, d), np.full(POINTS_PER_RING, 2.0 * d)])
    out = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    out[np.abs(out) < 1e-12 * radii[:, None]] = 0.0  # cos(pi/2) is 6e-17, not 0: keep the rings exactly symmetric
    out.setflags(write=False)
    return out


def _as_positions(xy: Any) -> tuple[np.ndarray, bool]:
    p = np.asarray(xy, dtype=np.float64)
    single = p.ndim == 1
    if single:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"xy must be a robot position (2,) or a batch (B, 2) of (x, y), got shape {np.shape(xy)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"xy must be finite, got {xy!r}")
    return p, single


def neighbourhood(xy: Any, d_s: float) -> np.ndarray:
    """The neighbourhood N(i) of a robot position (thesis §4.3.1, Fig. 4.5).

    Args:
        xy: robot position ``(2,)`` or a batch ``(B, 2)``.
        d_s: the mean step distance of the first agent.

    Returns:
        ``(32, 2)`` points for one position, ``(B, 32, 2)`` for a batch; the row
        order is that of :func:`neighbourhood_offsets`.
    """
    p, single = _as_positions(xy)
    pts = p[:, None, :] + neighbourhood_offsets(d_s)[None, :, :]
    return pts[0] if single else pts


def check_formula(formula: Any) -> Callable[[np.ndarray], np.ndarray]:
    """Check that ``formula`` can score (x, y) points; return it unchanged.

    A formula is any callable mapping an ``(N, 2)`` float array of (x, y) points to an
    ``(N,)`` bool array, True = safe (the learned chi-hat; the real one is
    :class:`clsafe.support.Formula`). When it exposes ``.variables`` they must be
    exactly ``("x", "y")`` in that order. The output's shape and dtype are checked on
    every call by :class:`NeighbourhoodScorer`.
    """
    if formula is None:
        raise ValueError(
            "formula is None: pass the learned formula chi-hat (a clsafe.support.Formula, or any callable "
            "mapping an (N, 2) array of (x, y) points to an (N,) bool array, True = safe)"
        )
    if not callable(formula):
        raise TypeError(
            f"formula must be callable on an (N, 2) array of (x, y) points, got {type(formula).__name__}"
        )
    variables = getattr(formula, "variables", None)
    if variables is not None:
        try:
            names = tuple(str(v) for v in variables)
        except TypeError:
            names = (str(variables),)
        if names != ("x", "y"):
            raise ValueError(
                f"formula is over the variables {names}, but the neighbourhood penalty scores robot positions "
                "(x, y): learn the formula on the 2-D (x, y) trajectory points, with variables ('x', 'y') in that order"
            )
    return formula


def neighbourhood_penalty(formula: Any, xy: Any, d_s: float, P: float = 0.1) -> float | np.ndarray:
    """Eq. 4.9: ``p(i) = P / |N(i)| * #{n in N(i) : formula(n) is False}``.

    A one-off helper (for figures and hand checks); the wrappers use a
    :class:`NeighbourhoodScorer`, which precomputes the offsets. Returns a float
    for one position, a ``(B,)`` array for a batch.
    """
    coef = check_P(P)
    p, single = _as_positions(xy)
    counts = NeighbourhoodScorer(formula, d_s, compile=False).unsafe_counts(p)
    pen = coef * counts / NEIGHBOURHOOD_SIZE
    return float(pen[0]) if single else pen


class NeighbourhoodScorer:
    """Counts the unsafe neighbours of a batch of robot positions with ONE formula call.

    The 32 offsets are computed once; the ``(B * 32, 2)`` point buffer is allocated
    once per batch size and reused, so a step allocates only what the formula itself
    allocates. This is the "evaluation in batch of the neighborhood datapoints" the
    thesis credits for its 10-15% overhead (§5.3).

    A formula with the structure of :class:`clsafe.support.Formula` (``parts`` of
    areas, halfspaces and clauses) is compiled once by
    :func:`clsafe.penalty._compiled.compile_formula` into a stacked evaluator, checked
    against the formula's own ``__call__`` first. A robot whose grid cell is provably
    all safe or all unsafe for every neighbour (most of the arena) then costs a table
    lookup; one in a cell near a boundary costs the formula restricted to that cell,
    as bitmasks over a precomputed ``a . o`` for the 32 offsets, with no numpy call
    (:meth:`~clsafe.penalty._compiled.CompiledFormula.around`). Any other callable is
    called on the ``(B * 32, 2)`` neighbourhood points.

    Args:
        formula: the learned chi-hat, see :func:`check_formula`.
        d_s: the mean step distance of the first agent (ring radii ``d_s``, ``2 d_s``).
        compile: compile a Formula-like formula (default True); False always calls it.

    Attributes:
        evaluator: what is called at each step (the compiled formula or ``formula``).
        compiled: whether ``evaluator`` is a compiled formula.
    """

    def __init__(self, formula: Any, d_s: float, compile: bool = True) -> None:
        self.formula = check_formula(formula)
        self.d_s = check_step_distance(d_s)
        fast = compile_formula(self.formula) if compile else None
        self.compiled = fast is not None
        self.evaluator = fast if fast is not None else self.formula
        self.offsets = neighbourhood_offsets(self.d_s)
        self._around = fast.around(self.offsets) if fast is not None else None
        self._buffer = np.empty((0, NEIGHBOURHOOD_SIZE, 2), dtype=np.float64)

    def points(self, xy: np.ndarray) -> np.ndarray:
        """``(B, 32, 2)`` neighbourhood points of ``xy`` ``(B, 2)``, written into the reused buffer."""
        b = xy.shape[0]
        if self._buffer.shape[0] != b:
            self._buffer = np.empty((b, NEIGHBOURHOOD_SIZE, 2), dtype=np.float64)
        np.add(xy[:, None, :], self.offsets[None, :, :], out=self._buffer)
        return self._buffer

    def unsafe_count_list(self, positions: list) -> list[int]:
        """:meth:`unsafe_counts` of a list of ``(x, y)`` float pairs, as a list of ints.

        The wrappers' per-step call: with a compiled formula it needs no numpy array
        for the positions, the counts or (in decided and MIXED grid cells) the evaluation.
        """
        if self._around is not None:
            return self._around.unsafe_count_list(positions)
        return self.unsafe_counts(np.array(positions, dtype=np.float64).reshape(-1, 2)).tolist()

    def unsafe_counts(self, xy: np.ndarray) -> np.ndarray:
        """``(B,)`` int64 number of neighbours of each position where the formula is False."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"xy must be a (B, 2) batch of robot positions, got shape {xy.shape}")
        b = xy.shape[0]
        if self._around is not None:  # compiled: decided cells by lookup, the rest with a . o precomputed
            return self._around.unsafe_counts(xy)
        flat = self.points(xy).reshape(b * NEIGHBOURHOOD_SIZE, 2)
        try:
            safe = self.evaluator(flat)
        except (IndexError, ValueError, TypeError) as exc:
            raise ValueError(
                f"formula failed on an ({b * NEIGHBOURHOOD_SIZE}, 2) array of (x, y) points "
                f"({type(exc).__name__}: {exc}); the penalty needs a formula over the robot's (x, y) only"
            ) from exc
        if not isinstance(safe, np.ndarray):
            safe = np.asarray(safe)
        if safe.shape != (b * NEIGHBOURHOOD_SIZE,) or safe.dtype != np.bool_:
            raise ValueError(
                f"formula must return an ({b * NEIGHBOURHOOD_SIZE},) bool array (True = safe) for an "
                f"({b * NEIGHBOURHOOD_SIZE}, 2) array of points, but returned shape {safe.shape} dtype {safe.dtype}: "
                "make it vectorised over rows and return a bool mask (e.g. `return (A @ p.T <= b).all(0)`)"
            )
        return NEIGHBOURHOOD_SIZE - np.count_nonzero(safe.reshape(b, NEIGHBOURHOOD_SIZE), axis=1)
