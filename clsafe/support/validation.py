"""VALIDATION: pick the best of the formulas LEARN SUPPORTS ADAPTIVE returned (thesis §4.2.3, Algorithm 3).

For a candidate ``chi`` learned with threshold ``theta``, ``W_theta`` is the union of the
boxes ``b(v)`` of Eq. 4.6 around the validation points ``V`` (``V = 2S``, disjoint from
``S``, §5.2) -- an estimate of the true support. The score adds two error estimates
(Fig. 4.4):

* the false-positive area ``vol(W' n chi) / vol(W')``: the share of the complement of
  ``W_theta`` that ``chi`` calls safe, estimated by Monte Carlo with ``n_mc`` uniform
  points in the extents drawn from ``numpy.random.default_rng(seed)`` (defaults:
  10000 points, seed 0); when ``W'`` holds none of them the term is 0;
* the false-negative rate: the share of ``V`` that ``chi`` calls unsafe.

The lowest score wins.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .formula import Formula, check_extents, check_points
from .incremental import in_boxes

__all__ = ["validate", "validation_score"]


def validation_score(formula: Formula, theta: Sequence[float], V: np.ndarray, U: np.ndarray) -> dict:
    """Algorithm 3, line 9, for one candidate, with the Monte Carlo points ``U``."""
    outside = ~in_boxes(U, V, tuple(theta))
    fp = float(formula(U[outside]).mean()) if outside.any() else 0.0
    fn = float((~formula(V)).mean())
    return {"score": fp + fn, "false_positive_area": fp, "false_negative": fn,
            "w_complement_share": float(outside.mean())}


def validate(candidates: Sequence[tuple[Formula, Sequence[float]]], V: Any, extents: Sequence[float],
             n_mc: int = 10_000, seed: int = 0) -> tuple[Formula | None, tuple[float, float] | None, list[dict]]:
    """VALIDATION (Algorithm 3): the candidate with the lowest score.

    Args:
        candidates: ``[(formula, theta), ...]`` as returned by
            :func:`~clsafe.support.adaptive.learn_supports_adaptive`; ``theta`` is a
            number or an ``(theta_x, theta_y)`` pair.
        V: ``(N, 2)`` validation positions (positive only), disjoint from the training sample.
        extents: the domain ``(xmin, ymin, xmax, ymax)`` the Monte Carlo points are drawn in.
        n_mc: Monte Carlo sample size for the volume ratio.
        seed: seed of the Monte Carlo points.

    Returns:
        ``(best_formula, best_theta, scores)``; ``(None, None, [])`` for no candidates.
        ``scores[i]`` is the score dict of candidate ``i``; ties go to the earlier candidate.
    """
    V = check_points(V, "V", allow_empty=False)
    extents = check_extents(extents)
    if int(n_mc) <= 0:
        raise ValueError(f"n_mc must be a positive number of Monte Carlo points, got {n_mc!r}")
    if not candidates:
        return None, None, []
    x0, y0, x1, y1 = extents
    U = np.random.default_rng(seed).uniform((x0, y0), (x1, y1), size=(int(n_mc), 2))
    scores = []
    for f, theta in candidates:
        th = (float(theta), float(theta)) if np.isscalar(theta) else tuple(float(t) for t in theta)
        if len(th) != 2 or not all(t > 0 for t in th):
            raise ValueError(f"theta must be a positive number or (theta_x, theta_y) pair, got {theta!r}")
        scores.append(validation_score(f, th, V, U))
    best = int(np.argmin([s["score"] for s in scores]))
    f, theta = candidates[best]
    th = (float(theta), float(theta)) if np.isscalar(theta) else tuple(float(t) for t in theta)
    return f, th, scores
