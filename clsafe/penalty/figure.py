"""Figure 4.5 of the thesis: the robot's neighbourhood, coloured by the learned formula.

:func:`draw_neighbourhood` draws, on a matplotlib axes, the two rings of N(i)
around a robot position: neighbours the formula calls safe in one colour, unsafe
ones in another, the two circles of radius ``d_s`` and ``2 d_s`` dashed, and the
resulting p(i) of Eq. 4.9 in the legend. Chapter 05 draws it on a real layout
with the learned formula. matplotlib is imported by the caller's axes only; this
module imports nothing heavy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from clsafe.penalty.coefficient import DEFAULT_P, check_P
from clsafe.penalty.neighbourhood import NEIGHBOURHOOD_SIZE, NeighbourhoodScorer, neighbourhood

__all__ = ["draw_neighbourhood"]


def draw_neighbourhood(
    ax: Any,
    formula: Any,
    xy: Any,
    d_s: float,
    P: float = DEFAULT_P,
    *,
    safe_color: str = "tab:green",
    unsafe_color: str = "tab:red",
    robot_color: str = "black",
    markersize: float = 18.0,
) -> dict:
    """Draw N(i) of one robot position on ``ax`` (thesis Fig. 4.5) and return its numbers.

    Args:
        ax: a matplotlib ``Axes``.
        formula: the learned chi-hat (``(N, 2) -> (N,) bool``, True = safe).
        xy: the robot position ``(2,)``.
        d_s: the mean step distance (ring radii ``d_s`` and ``2 d_s``).
        P: the penalty coefficient shown in the legend (Eq. 4.9).

    Returns:
        ``{"points": (32, 2), "safe": (32,) bool, "unsafe": int, "penalty": float}``.
    """
    coef = check_P(P)
    centre = np.asarray(xy, dtype=np.float64).reshape(2)
    pts = neighbourhood(centre, d_s)
    scorer = NeighbourhoodScorer(formula, d_s, compile=False)
    unsafe = int(scorer.unsafe_counts(centre[None, :])[0])
    safe = np.asarray(scorer.evaluator(pts), dtype=bool)
    penalty = coef * unsafe / NEIGHBOURHOOD_SIZE
    t = np.linspace(0.0, 2.0 * np.pi, 200)
    for r in (scorer.d_s, 2.0 * scorer.d_s):
        ax.plot(centre[0] + r * np.cos(t), centre[1] + r * np.sin(t), ls="--", lw=0.6, color="0.5")
    ax.scatter(pts[safe, 0], pts[safe, 1], s=markersize, color=safe_color, label=f"safe neighbours ({int(safe.sum())})")
    ax.scatter(pts[~safe, 0], pts[~safe, 1], s=markersize, color=unsafe_color, marker="x",
               label=f"unsafe neighbours ({unsafe}) -> p = {coef:g} * {unsafe}/32 = {penalty:.4f}")
    ax.scatter([centre[0]], [centre[1]], s=2 * markersize, color=robot_color, marker="o", label="robot")
    ax.set_aspect("equal")
    return {"points": pts, "safe": safe, "unsafe": unsafe, "penalty": penalty}
