"""``theta_data="veto"`` of learn_support_in_subareas: Eq. 4.5 measured on every point that vetoes."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from clsafe.envs import make_layout
from clsafe.support import learn_support_in_subareas
from clsafe.support.incremental import nn_distance, theta_for
from clsafe.support import smtlib


def _learn(theta_data, coverage="all"):
    lay = make_layout("PointGoal1", 5)
    X = lay.sample_safe(9 * 3 * 30, rng=0)
    det: list = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = learn_support_in_subareas(X, lay.extents, samples_per_area=30, workers=1, hops=1, rlimit=100_000,
                                      coverage=coverage, theta_data=theta_data, progress=False, details=det)
    return f, det


@pytest.mark.timeout(300)
def test_veto_measures_d_on_the_sample_and_the_veto_points():
    f_s, det_s = _learn("sample")
    f_v, det_v = _learn("veto")
    smaller = 0
    for a, b in zip(det_s, det_v):
        assert b["n_S"] == a["n_S"] and b["n_V"] == a["n_V"]
        if not a.get("theta") or not b.get("theta"):
            continue
        # one hop at mu0 = 1.5: theta = 1.5 d, and d (a max of nearest-neighbour distances) over more points of
        # the same sub-area is no larger; smaller unless the loneliest point of S_j stays as lonely
        assert b["theta"][0] <= a["theta"][0]
        smaller += b["theta"][0] < a["theta"][0]
    assert smaller >= len(det_v) // 2
    area = det_v[0]["area"]
    # the sub-area's own points: S_j plus the veto points are all of them with coverage="all"
    lay = make_layout("PointGoal1", 5)
    X = lay.sample_safe(9 * 3 * 30, rng=0)
    inside = X[(X[:, 0] >= area[0]) & (X[:, 0] < area[2]) & (X[:, 1] >= area[1]) & (X[:, 1] < area[3])]
    expect = theta_for(nn_distance(inside, area), 1.5, area)
    assert np.allclose(det_v[0]["theta"], expect)
    assert smtlib.dumps(f_s) != smtlib.dumps(f_v)


def test_theta_data_is_checked():
    lay = make_layout("PointGoal1", 5)
    with pytest.raises(ValueError, match="theta_data"):
        learn_support_in_subareas(lay.sample_safe(100, rng=0), lay.extents, theta_data="all", progress=False)
