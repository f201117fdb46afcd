"""learn_support_in_subareas(thin=...): how a sub-area with few points splits them into S_j and V_j."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from clsafe.support import learn_support_in_subareas


def _data():
    rng = np.random.default_rng(0)
    dense = rng.uniform((-1, -1), (0, 1), size=(700, 2))  # left half: ~350 per sub-area, more than S_j + V_j
    thin = rng.uniform((0, -1), (1, 1), size=(90, 2))  # right half: ~45 per sub-area, fewer than S_j
    return np.vstack([dense, thin])


@pytest.mark.parametrize("thin", ["reuse", "split"])
def test_thin_subarea_split(thin):
    det = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        learn_support_in_subareas(_data(), (-1, -1, 1, 1), dimension=1.0, samples_per_area=100, workers=1, hops=1,
                                  timeout=5, progress=False, thin=thin, details=det)
    assert len(det) == 4
    for d in det:
        n, s, v = d["n_points"], d["n_S"], d["n_V"]
        if n >= 300:  # enough for S_j = 100 and V_j = 200 (V = 2S): both modes agree
            assert (s, v) == (100, 200)
        elif thin == "split":  # disjoint, in the thesis's ratio
            assert s == n // 3 and v == min(n - s, 2 * s)
        else:  # all points train (up to 100), and validate on S_j itself
            assert s == min(100, n) and v == s
    assert any("fewer than samples_per_area" in str(w.message) for w in caught)


def test_thin_rejects_unknown_mode():
    with pytest.raises(ValueError, match="thin must be"):
        learn_support_in_subareas(_data(), (-1, -1, 1, 1), thin="drop", progress=False)
