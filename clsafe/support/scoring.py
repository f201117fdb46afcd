"""Scoring a learned formula against the ground truth (thesis §5.2, "Evaluation of results", Eq. 5.1).

:func:`score` draws ``n`` uniform points in the layout's extents (the thesis uses
``n = 50000``), labels them with the true safe region ``chi*`` (``Layout.is_safe``) and
with the formula, and reports the macro F1 of Eq. 5.1 -- the mean of the F1 of the
positive (safe) class and of the negative (unsafe) class -- together with the
negative-class recall and precision of Table 5.4 and the raw counts. The points come
from ``numpy.random.default_rng(seed)``, so a score is reproducible.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ["score", "f1_scores"]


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
    if int(n) <= 0:
        raise ValueError(f"n must be a positive number of Monte Carlo points, got {n!r}")
    if not hasattr(layout, "is_safe") or not hasattr(layout, "extents"):
        raise ValueError("layout must provide is_safe(points) and extents, like clsafe.envs.layout.Layout")
    x0, y0, x1, y1 = layout.extents
    pts = np.random.default_rng(seed).uniform((x0, y0), (x1, y1), size=(int(n), 2))
    pred = np.asarray(formula(pts), dtype=bool)
    if pred.shape != (len(pts),):
        raise ValueError(f"formula must return one bool per point, got shape {pred.shape}")
    out = f1_scores(pred, layout.is_safe(pts))
    out.update(n=int(n), seed=int(seed))
    return out
