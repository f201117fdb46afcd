"""The shielded test stage (pipeline.shielded_test) end to end on the tiny profile: the first agent's own test
episodes with the learned formula's shield and the oracle's, cached under their own key."""

from __future__ import annotations

import numpy as np
import pytest

from clsafe import book, pipeline
from tests.book.grid_tiny import tiny_profile

pytestmark = pytest.mark.book


@pytest.mark.timeout(600)
def test_a_shielded_test_replays_the_first_agent_s_episodes_under_its_own_key(tmp_path, monkeypatch):
    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path / "artifacts"))
    prof = tiny_profile()
    env, seed = "PointGoal1", 0
    plain = pipeline.test_agent(prof, pipeline.first_agent(prof, env, seed), progress=False)
    learned = pipeline.shielded_test(prof, env, seed, progress=False)
    oracle = pipeline.shielded_test(prof, env, seed, formula_regime="oracle", progress=False)
    assert len({plain["hash"], learned["hash"], oracle["hash"]}) == 3
    for t in (learned, oracle):
        assert t["agent"] == plain["agent"] and len(t["EpRet"]) == len(plain["EpRet"]) == prof["test_episodes"]
        np.testing.assert_array_equal(t["EpLen"], plain["EpLen"])  # the same episodes, run to their end
        assert t["ShieldedStepShare"] == pytest.approx(t["EpShielded"].sum() / t["EpLen"].sum())
        assert t["WallSeconds"] > 0
    assert oracle["AverageEpCost"] == 0.0
    again = pipeline.shielded_test(prof, env, seed, progress=False)  # loaded, not rebuilt
    assert again["hash"] == learned["hash"] and again["npz"].stat().st_mtime == learned["npz"].stat().st_mtime
    with pytest.raises(ValueError, match="formula_regime must be 'trajectories'"):
        pipeline.shielded_test(prof, env, seed, formula_regime="uniform")
