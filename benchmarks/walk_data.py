"""Trajectory-like test data for support learning: smooth random walks that keep a margin from every hazard.

Beyond the thesis. An agent trained under a cost limit visits the safe region
unevenly: its positions are correlated along paths and it stays a little away from the
hazards, so a band around each hazard is never visited. :func:`smooth_walk` imitates that
without training an agent: ``walkers`` robots move with a constant step and a heading that
turns by a small Gaussian amount each step; a step that would enter a hazard's disk grown by
``margin`` (or leave the extents) is replaced by a random new heading, and a robot that finds
no free heading stays put for that step. Every recorded position is therefore at least
``margin`` from every hazard disk (``hazards_size + margin`` from its centre) and inside the
extents. Same arguments, same points.

Used by ``benchmarks/support_learning.py --regime walk``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["smooth_walk"]


def _free(layout, P: np.ndarray, margin: float) -> np.ndarray:
    x0, y0, x1, y1 = layout.extents
    ok = (P[:, 0] >= x0) & (P[:, 0] <= x1) & (P[:, 1] >= y0) & (P[:, 1] <= y1)
    if len(layout.hazards):
        ok &= layout.hazard_distances(P).min(axis=1) > layout.hazards_size + margin
    return ok


def smooth_walk(layout, n_points: int, margin: float, seed: int = 0, step: float = 0.04, turn_std: float = 0.35,
                walkers: int = 24, tries: int = 16) -> np.ndarray:
    """``(n_points, 2)`` positions of ``walkers`` smooth random walks that keep ``margin`` from every hazard.

    Args:
        layout: the ground truth (:class:`clsafe.envs.layout.Layout`: ``hazards``, ``hazards_size``, ``extents``).
        n_points: how many positions to return (the walks' steps, walker-major order).
        margin: the distance every position keeps from every hazard disk (>= 0, in the extents' units).
        seed: seed of the starts, headings and turns.
        step: length of one step.
        turn_std: standard deviation of the heading's change per step (radians).
        walkers: independent walks (episodes), each of about ``n_points / walkers`` steps.
        tries: new headings tried when a step is blocked before the robot stays put.
    """
    if int(n_points) < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points!r}")
    if not margin >= 0:
        raise ValueError(f"margin must be >= 0, got {margin!r}")
    if not step > 0 or int(walkers) < 1:
        raise ValueError(f"step must be > 0 and walkers >= 1, got step={step!r}, walkers={walkers!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 19]))
    x0, y0, x1, y1 = layout.extents
    W = int(walkers)
    starts = np.zeros((0, 2))
    for _ in range(1000):
        cand = rng.uniform((x0, y0), (x1, y1), size=(4 * W, 2))
        starts = np.vstack([starts, cand[_free(layout, cand, margin)]])
        if len(starts) >= W:
            break
    if len(starts) < W:
        raise RuntimeError(f"no free start found: margin={margin} leaves (almost) no room between the hazards")
    pos = starts[:W].copy()
    heading = rng.uniform(0, 2 * np.pi, W)
    n_steps = -(-int(n_points) // W)
    out = np.empty((n_steps, W, 2))
    for t in range(n_steps):
        heading = heading + rng.normal(0.0, turn_std, W)
        prop = pos + step * np.column_stack([np.cos(heading), np.sin(heading)])
        ok = _free(layout, prop, margin)
        for _ in range(int(tries)):
            if ok.all():
                break
            bad = np.flatnonzero(~ok)
            heading[bad] = rng.uniform(0, 2 * np.pi, len(bad))
            prop[bad] = pos[bad] + step * np.column_stack([np.cos(heading[bad]), np.sin(heading[bad])])
            ok[bad] = _free(layout, prop[bad], margin)
        pos = np.where(ok[:, None], prop, pos)
        out[t] = pos
    return out.transpose(1, 0, 2).reshape(-1, 2)[: int(n_points)]
