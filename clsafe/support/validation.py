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

__all__ = ["validate", "validation_score", "split_train_validation"]


def validation_score(formula: Formula, theta: Sequence[float], V: np.ndarray, U: np.ndarray) -> dict:
    """Algorithm 3, line 9, for one candidate, with the Monte Carlo points ``U``."""
    outside = ~in_boxes(U, V, tuple(theta))
    fp = float(formula(U[outside]).mean()) if outside.any() else 0.0
    fn = float((~formula(V)).mean())
    return {"score": fp + fn, "false_positive_area": fp, "false_negative": fn,
            "w_complement_share": float(outside.mean())}


def validate(candidates: Sequence[tuple[Formula, Sequence[float]]], V: Any, extents: Sequence[float],
             n_mc: int = 10_000, seed: int = 0, theta: Any = None
             ) -> tuple[Formula | None, tuple[float, float] | None, list[dict]]:
    """VALIDATION (Algorithm 3): the candidate with the lowest score.

    Args:
        candidates: ``[(formula, theta), ...]`` as returned by
            :func:`~clsafe.support.adaptive.learn_supports_adaptive`; ``theta`` is a
            number or an ``(theta_x, theta_y)`` pair.
        V: ``(N, 2)`` validation positions (positive only), disjoint from the training sample.
        extents: the domain ``(xmin, ymin, xmax, ymax)`` the Monte Carlo points are drawn in.
        n_mc: Monte Carlo sample size for the volume ratio.
        seed: seed of the Monte Carlo points.
        theta: ``None`` (the thesis): each candidate is scored against ``W`` built with its
            own ``theta``. A number, a pair or ``"V"`` scores every candidate against the
            same ``W`` (``"V"``: ``theta = d_V``, Eq. 4.5 on ``V`` itself). Beyond the
            thesis: with per-candidate ``theta`` a large ``theta`` empties ``W'`` and zeroes
            the false-positive term, so the coarsest (often trivial) formula tends to win.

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
    common = None
    if isinstance(theta, str):
        if theta != "V":
            raise ValueError(f"theta must be None, a number, a pair or 'V', got {theta!r}")
        from .incremental import nn_distance, theta_for

        common = theta_for(nn_distance(V, extents), 1.0, extents) if len(V) >= 2 else None
    elif theta is not None:
        common = _as_theta(theta)
    scores = []
    for f, th_c in candidates:
        th = _as_theta(th_c) if common is None else common
        scores.append(validation_score(f, th, V, U))
    best = int(np.argmin([s["score"] for s in scores]))
    f, th_best = candidates[best]
    return f, _as_theta(th_best), scores


def _as_theta(theta: Any) -> tuple[float, float]:
    try:
        th = (float(theta), float(theta)) if np.isscalar(theta) else tuple(float(t) for t in theta)
    except (TypeError, ValueError):
        raise ValueError(f"theta must be a positive number or (theta_x, theta_y) pair, got {theta!r}") from None
    if len(th) != 2 or not all(t > 0 for t in th):
        raise ValueError(f"theta must be a positive number or (theta_x, theta_y) pair, got {theta!r}")
    return th  # type: ignore[return-value]


def split_train_validation(X: Any, S: int, seed: int = 0, validation_factor: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Draw the training sample ``S`` and a disjoint validation sample ``V`` of ``validation_factor * S``
    points from ``X`` (thesis §5.2: ``V = 2S``). When fewer than ``S + V`` points exist, ``V`` gets the rest.

    Raises:
        ValueError: ``S`` is not a positive integer or larger than the data available.
    """
    X = check_points(X, "X", allow_empty=False)
    if int(S) != S or int(S) < 1:
        raise ValueError(f"S must be a positive integer, got {S!r}")
    S = int(S)
    if S > len(X):
        raise ValueError(f"S={S} is larger than the data available ({len(X)} points); lower S or collect more data")
    if not validation_factor > 0:
        raise ValueError(f"validation_factor must be > 0, got {validation_factor!r}")
    order = np.random.default_rng(seed).permutation(len(X))
    n_v = min(len(X) - S, int(round(validation_factor * S)))
    return X[order[:S]], X[order[S:S + n_v]]
