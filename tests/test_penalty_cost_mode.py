"""mode="cost": the neighbourhood penalty as a cost for the cost critic, the reward and the true cost untouched
(the VecEnv/gymnasium agreement in this mode is in test_penalty_env.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe.agents import PPOLagrangian
from clsafe.envs import make_env, make_layout
from clsafe.penalty import NeighbourhoodPenalty, neighbourhood_penalty

D_S = 0.05


@pytest.mark.parametrize("mode, key, other, P", [("cost", "cost_shaping", "penalty_channel", 0.1),
                                                  ("channel", "penalty_channel", "cost_shaping", 1.5)])
def test_reward_free_modes_keep_reward_and_cost_and_report_p_in_their_key(mode, key, other, P):
    """mode="cost" reports p as info["cost_shaping"], mode="channel" as info["penalty_channel"]; both leave
    the reward and the true cost alone (P = 1.5 breaks P < R_s, R_d, which binds only where P enters the reward)."""
    layout = make_layout("PointGoal1", layout_seed=0)
    plain = make_env("PointGoal1", layout_seed=0)
    wrapped = NeighbourhoodPenalty(make_env("PointGoal1", layout_seed=0), layout.is_safe, D_S, P=P, mode=mode)
    start = layout.hazards[0] + np.array([layout.hazards_size + 0.06, 0.0])
    plain.reset(seed=1, options={"robot_xy": start})
    wrapped.reset(seed=1, options={"robot_xy": start})
    seen = 0
    for a in np.random.default_rng(1).uniform(-1, 1, size=(150, 2)).astype(np.float32):
        _, r0, _, _, i0 = plain.step(a)
        _, r1, _, _, i1 = wrapped.step(a)
        p = neighbourhood_penalty(layout.is_safe, i0["robot_xy"], D_S, P)
        assert r1 == r0 and i1["cost"] == i0["cost"] and i1["penalty"] == 0.0 and other not in i1
        assert i1[key] == pytest.approx(p, abs=1e-15)
        seen += p > 0
    assert seen > 0


class _Flat(gym.Env):
    """One-step-per-action toy env: cost 0 always, and a wrapper-like ``cost_shaping`` of 0.5 per step."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, False, self.t >= 5, {"cost": 0.0, "cost_shaping": 0.5}


def test_the_cost_critic_sees_the_shaping_but_lambda_and_metrics_see_the_true_cost():
    venv = DummyVecEnv([_Flat, _Flat])
    model = PPOLagrangian("MlpPolicy", venv, n_steps=20, batch_size=20, seed=0, cost_limit=1.0,
                          policy_kwargs={"net_arch": [8]})
    model.learn(40)
    row = model.epoch_metrics[-1]
    assert row["AverageEpCost"] == 0.0 and row["CostRate"] == 0.0  # the true cost
    # lambda only fell (true cost 0 < z = 1), although the shaped cost (2.5 per episode) exceeds z
    assert row["Lambda"] < 1.0
    costs = model.rollout_buffer.costs.reshape(-1)
    # every stored step cost is the shaping (0.5); the last step of each 5-step episode adds the critic's bootstrap
    assert np.mean(np.isclose(costs, 0.5)) >= 0.8 - 1e-9


def test_unknown_mode_is_refused_with_the_choices():
    with pytest.raises(ValueError, match=r"'shaping', 'cost', 'channel'\)"):
        NeighbourhoodPenalty(make_env("PointGoal1", layout_seed=0), make_layout("PointGoal1", 0).is_safe, D_S, mode="costs")
