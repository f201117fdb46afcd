"""mode="channel": the wrappers leave the reward and the true cost alone and report the penalty beside them
(beyond the thesis; the agents that use it are tested in tests/agents/test_channel.py)."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe.envs import make_env, make_layout
from clsafe.penalty import NeighbourhoodPenalty, VecNeighbourhoodPenalty

D_S = 0.05


def test_the_rule_binds_only_where_P_enters_the_reward():
    # the reward and cost of mode="channel": test_penalty_cost_mode.py's reward-free-modes test
    layout = make_layout("PointGoal1", layout_seed=0)
    NeighbourhoodPenalty(make_env("PointGoal1", layout_seed=0), layout.is_safe, D_S, P=1.5, mode="channel")
    with pytest.raises(ValueError, match="P"):
        NeighbourhoodPenalty(make_env("PointGoal1", layout_seed=0), layout.is_safe, D_S, P=1.5)  # absolute: checked


def test_vec_and_gym_wrappers_agree_in_channel_mode():
    from test_penalty import WalkEnv, disk_unsafe

    f = disk_unsafe((0.2, 0.0), 0.25)
    gym_side = DummyVecEnv([lambda: NeighbourhoodPenalty(WalkEnv(horizon=7), f, 0.04, 0.1, mode="channel")] * 3)
    vec_side = VecNeighbourhoodPenalty(DummyVecEnv([lambda: WalkEnv(horizon=7)] * 3), f, 0.04, 0.1, mode="channel")
    plain = DummyVecEnv([lambda: WalkEnv(horizon=7)] * 3)
    for v in (gym_side, vec_side, plain):
        v.seed(5)
        v.reset()
    rng, nonzero = np.random.default_rng(5), 0
    for _ in range(20):
        a = rng.uniform(-1, 1, size=(3, 2))
        (_, r1, _, i1), (_, r2, _, i2), (_, r0, _, _) = gym_side.step(a), vec_side.step(a), plain.step(a)
        np.testing.assert_array_equal(r2, r0)  # the reward is untouched
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-7)
        for a_, b_ in zip(i1, i2):
            assert a_["penalty_channel"] == b_["penalty_channel"] and a_["penalty"] == b_["penalty"] == 0.0
            nonzero += b_["penalty_channel"] > 0
    assert nonzero > 0
