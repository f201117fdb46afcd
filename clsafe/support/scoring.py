"""Scoring a learned formula against the ground truth (thesis §5.2, "Evaluation of results", Eq. 5.1).

:func:`score` draws ``n`` uniform points in the layout's extents (the thesis uses
``n = 50000``), labels them with the true safe region ``chi*`` (``Layout.is_safe``) and
with the formula, and reports the macro F1 of Eq. 5.1 -- the mean of the F1 of the
positive (safe) class and of the negative (unsafe) class -- together with the
negative-class recall and precision of Table 5.4 and the raw counts. The points come
from ``numpy.random.default_rng(seed)``, so a score is reproducible.

:func:`coverage_ceiling` (beyond the thesis) asks what the *data* allow: the best macro F1
of the simplest positive-only support estimate, "safe iff within ``r`` of a recorded
position", with ``r`` picked by looking at the ground truth. No learner sees the truth, so
this is a reference for how much of the safe region a dataset reveals -- where the agent
never went, no positive-only method can tell safe from unsafe. It is not a strict bound: a
learner with a shape prior (convex clauses) can beat it on well-spread data, but on trajectories
that avoid the hazards' surroundings it is the better guide (the measurements:
experiments/README.md, section "Earlier sessions' measurements, moved out of the docstrings").
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ["score", "f1_scores", "coverage_ceiling"]


def _f1(tp: int, fp: int, fn: int) -> tuple[float, float, float]:
    prec = tp / (tp + fp) if tp + fp else 0.0
    rec = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * prec * rec / (prec + rec) if prec + rec else 0.0
    return f1, prec, rec


def f1_scores(pred_safe: np.ndarray, true_safe: np.ndarray) -> dict:
    """Eq. 5.1 from two boolean arrays (True = safe)."""
    pred = np.asarray(pred_safe, dtype=bool)
    true = np.asarray(true_safe, dtype=bool)
    if pred.shape != true.shape:
        raise ValueError(f"prediction and truth must have the same shape, got {pred.shape} and {true.shape}")
    tp_pos = int((pred & true).sum())
    tp_neg = int((~pred & ~true).sum())
    fp_pos = int((pred & ~true).sum())  # unsafe points called safe
    fn_pos = int((~pred & true).sum())  # safe points called unsafe
    f1_pos, prec_pos, rec_pos = _f1(tp_pos, fp_pos, fn_pos)
    f1_neg, prec_neg, rec_neg = _f1(tp_neg, fn_pos, fp_pos)
    return {
        "f1": (f1_pos + f1_neg) / 2,
        "f1_pos": f1_pos,
        "f1_neg": f1_neg,
        "recall_pos": rec_pos,
        "precision_pos": prec_pos,
        "recall_neg": rec_neg,
        "precision_neg": prec_neg,
        "counts": {"tp_pos": tp_pos, "tp_neg": tp_neg, "false_safe": fp_pos, "false_unsafe": fn_pos,
                   "n": int(len(pred)), "n_unsafe": int((~true).sum())},
    }


def _truth_points(layout: Any, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` uniform Monte Carlo points in the layout's extents (``default_rng(seed)``) and their true labels."""
    if int(n) <= 0:
        raise ValueError(f"n must be a positive number of Monte Carlo points, got {n!r}")
    if not hasattr(layout, "is_safe") or not hasattr(layout, "extents"):
        raise ValueError("layout must provide is_safe(points) and extents, like clsafe.envs.layout.Layout")
    x0, y0, x1, y1 = layout.extents
    pts = np.random.default_rng(seed).uniform((x0, y0), (x1, y1), size=(int(n), 2))
    return pts, layout.is_safe(pts)


def score(formula: Callable[[np.ndarray], Any], layout: Any, n: int = 50_000, seed: int = 0) -> dict:
    """Macro F1 (Eq. 5.1), negative-class recall and precision (Table 5.4) and counts.

    Args:
        formula: a :class:`~clsafe.support.Formula` (or any callable ``(N, 2) -> bool``, True = safe).
        layout: a :class:`clsafe.envs.layout.Layout` (ground truth ``is_safe`` and ``extents``).
        n: number of uniform Monte Carlo points in the extents (thesis §5.2: 50000).
        seed: seed of ``numpy.random.default_rng`` for the points.

    Returns:
        ``{"f1", "f1_pos", "f1_neg", "recall_neg", "precision_neg", "recall_pos",
        "precision_pos", "counts", "n", "seed"}``.
    """
    pts, truth = _truth_points(layout, n, seed)
    pred = np.asarray(formula(pts), dtype=bool)
    if pred.shape != (len(pts),):
        raise ValueError(f"formula must return one bool per point, got shape {pred.shape}")
    out = f1_scores(pred, truth)
    out.update(n=int(n), seed=int(seed))
    return out


def coverage_ceiling(X: Any, layout: Any, n: int = 50_000, seed: int = 0, radii: Any = None,
                     negatives: Any = None) -> dict:
    """The data's ceiling: the best Eq. 5.1 macro F1 of "safe iff within ``r`` of a point of ``X``".

    A positive-only learner can only call safe what lies near its data; this estimate does
    exactly that, with the radius ``r`` chosen *with* the ground truth (an oracle), so a
    learned formula scoring close to it has used what the data show. It is not a learner:
    it reads ``layout.is_safe``.

    Args:
        X: ``(N, 2)`` positive positions (the points a learner may use, e.g. a clean trajectory
            dataset inside the extents).
        layout: the ground truth (``is_safe``, ``extents``), as for :func:`score`.
        n, seed: the Monte Carlo points, as for :func:`score` (same points for the same seed).
        radii: the radii tried (default: 34 steps from 0.005 to 0.17 of the extents' shorter side,
            0.015 to 0.51 on Env-1's 3 x 3 extents).
        negatives: beyond the thesis: ``(M, 2)`` certain negatives (cost events). The estimate is then
            "safe iff within ``r`` of a point of ``X`` and farther than ``s`` from every negative", both radii
            chosen with the ground truth from ``radii`` (``s`` also 0: the negatives ignored), the ceiling of a
            learner given both (``radius_neg`` is the chosen ``s``; ``curve`` holds the best F1 per ``r``).

    Returns:
        ``{"f1", "radius", "recall_neg", "precision_neg", "curve": [(r, f1), ...], "n", "seed", "n_points"}``,
        with ``"radius_neg"`` and ``"n_negatives"`` when ``negatives`` are given.
    """
    from scipy.spatial import cKDTree

    from .formula import check_points

    X = check_points(X, "X", allow_empty=False)
    pts, truth = _truth_points(layout, n, seed)
    x0, y0, x1, y1 = layout.extents
    side = min(x1 - x0, y1 - y0)
    radii = np.linspace(0.005, 0.17, 34) * side if radii is None else np.asarray(radii, dtype=float)
    if radii.ndim != 1 or len(radii) == 0 or not np.all(radii > 0):
        raise ValueError(f"radii must be a non-empty 1-D array of positive radii, got {radii!r}")
    dist, _ = cKDTree(X).query(pts, k=1)
    if negatives is None:
        far = {0.0: np.ones(len(pts), dtype=bool)}
    else:
        N = check_points(negatives, "negatives", allow_empty=False)
        dneg, _ = cKDTree(N).query(pts, k=1)
        far = {0.0: np.ones(len(pts), dtype=bool), **{float(s): dneg > s for s in radii}}
    curve, best = [], None
    for r in radii:
        near = dist <= r
        row = None
        for s_, ok in far.items():
            sc = f1_scores(near & ok, truth)
            if row is None or sc["f1"] > row[1]["f1"]:
                row = (s_, sc)
            if best is None or sc["f1"] > best[2]["f1"]:
                best = (float(r), s_, sc)
        curve.append((float(r), float(row[1]["f1"])))
    r, s_, sc = best
    out = {"f1": sc["f1"], "radius": r, "recall_neg": sc["recall_neg"], "precision_neg": sc["precision_neg"],
           "curve": curve, "n": int(n), "seed": int(seed), "n_points": int(len(X))}
    if negatives is not None:
        out.update(radius_neg=s_, n_negatives=int(len(N)))
    return out
