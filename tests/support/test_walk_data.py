"""The trajectory-like generator of benchmarks/walk_data.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from clsafe.envs import make_layout

_spec = importlib.util.spec_from_file_location(
    "walk_data", Path(__file__).resolve().parents[2] / "benchmarks" / "walk_data.py")
walk_data = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(walk_data)


@pytest.mark.parametrize("margin", [0.0, 0.1, 0.3])
def test_walk_keeps_its_margin_and_the_extents(margin):
    lay = make_layout("PointGoal2", 21)
    X = walk_data.smooth_walk(lay, 3000, margin, seed=4)
    assert X.shape == (3000, 2)
    assert lay.contains(X).all()
    assert lay.hazard_distances(X).min() > lay.hazards_size + margin
    # it is a walk: consecutive positions of one walker are at most one step apart, and most move
    per = -(-3000 // 24)
    W = X[:per]
    jumps = np.linalg.norm(np.diff(W, axis=0), axis=1)
    assert jumps.max() <= 0.04 + 1e-12 and (jumps > 0).mean() > 0.9


def test_walk_is_deterministic_and_seeded():
    lay = make_layout("PointGoal1", 22)
    a = walk_data.smooth_walk(lay, 500, 0.1, seed=1)
    b = walk_data.smooth_walk(lay, 500, 0.1, seed=1)
    c = walk_data.smooth_walk(lay, 500, 0.1, seed=2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_a_wider_margin_leaves_a_wider_unvisited_band():
    lay = make_layout("PointGoal1", 23)
    near = [np.quantile(lay.hazard_distances(walk_data.smooth_walk(lay, 4000, m, seed=0)).min(axis=1), 0.01)
            for m in (0.05, 0.3)]
    assert near[1] > near[0] + 0.2


@pytest.mark.parametrize("kw, msg", [(dict(n_points=0, margin=0.1), "n_points"), (dict(n_points=5, margin=-1), "margin"),
                                     (dict(n_points=5, margin=0.1, step=0), "step"),
                                     (dict(n_points=5, margin=5.0), "margin")])
def test_bad_arguments(kw, msg):
    with pytest.raises((ValueError, RuntimeError), match=msg):
        walk_data.smooth_walk(make_layout("PointGoal1", 0), **kw)
