"""mode="channel": the neighbourhood penalty as the agent's own advantage term of fixed weight (beyond the thesis);
the reward and the true cost untouched."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe.agents import PPOLagrangian
from clsafe.agents.buffers import CostRolloutBuffer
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


def _buffer(n_steps=4, n_envs=2, gamma=0.9, gae_lambda=0.5):
    buf = CostRolloutBuffer(n_steps, spaces.Box(0, 1, (1,)), spaces.Box(-1, 1, (1,)), device="cpu",
                            n_envs=n_envs, gamma=gamma, gae_lambda=gae_lambda)
    return buf


def test_the_penalty_advantage_is_the_discounted_penalty_to_go_within_each_episode():
    import torch as th

    buf = _buffer()
    pens = np.array([[1.0, 0.0], [0.0, 2.0], [4.0, 0.0], [0.0, 1.0]])
    starts = np.array([[1, 1], [0, 0], [1, 0], [0, 0]])  # env 0: a new episode starts at step 2
    for t in range(4):
        buf.add(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2), starts[t], th.zeros(2), th.zeros(2),
                cost=np.zeros(2), penalty=pens[t])
    buf.compute_returns_and_advantage(th.zeros(2), np.array([False, False]), th.zeros(2))
    k = 0.9 * 0.5
    want = np.array([[1.0, 2 * k + (k ** 3) * 1.0], [0.0, 2.0 + (k ** 2) * 1.0], [4.0, k * 1.0], [0.0, 1.0]])
    want[0, 0] = 1.0 + k * 0.0  # the episode of env 0 ends after step 1: step 2's 4.0 does not flow back
    np.testing.assert_allclose(buf.penalty_advantages, want, rtol=1e-6)

    rng = np.random.default_rng(0)
    buf.reward_advantages = rng.normal(size=(4, 2)).astype(np.float32)
    buf.cost_advantages = rng.normal(size=(4, 2)).astype(np.float32)
    ar = buf.reward_advantages.astype(np.float64)
    ar = (ar - ar.mean()) / (ar.std() + 1e-8)
    ac = buf.cost_advantages.astype(np.float64) - buf.cost_advantages.mean()
    ap = want - want.mean()
    buf.combine_advantages(2.0, penalty_weight=0.5)
    np.testing.assert_allclose(buf.advantages, (ar - 0.5 * ap / ap.std() - 2.0 * ac) / 3.0, rtol=0, atol=1e-6)
    buf.combine_advantages(2.0)  # weight 0: no penalty term
    np.testing.assert_allclose(buf.advantages, (ar - 2.0 * ac) / 3.0, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="penalty_weight"):
        buf.combine_advantages(2.0, penalty_weight=-1.0)


class _Channel(gym.Env):
    """Toy env whose reward is 0 and whose info carries a penalty_channel of 1 when the action is positive."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        pen = 1.0 if float(np.asarray(action).reshape(-1)[0]) > 0 else 0.0
        return np.zeros(1, np.float32), 0.0, False, self.t >= 5, {"cost": 0.0, "penalty_channel": pen}


def test_an_agent_learns_from_the_channel_and_refuses_it_without_a_weight():
    venv = DummyVecEnv([_Channel, _Channel])
    model = PPOLagrangian("MlpPolicy", venv, n_steps=50, batch_size=50, seed=0, penalty_advantage_weight=1.0,
                          policy_kwargs={"net_arch": [8]}, target_kl=None)
    obs = np.zeros((1, 1), np.float32)
    before = float(model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).distribution.mean)
    model.learn(2000)
    after = float(model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).distribution.mean)
    assert after < before - 0.05  # the only signal is the penalty of positive actions: the mean action falls
    assert model.epoch_metrics[-1]["AverageEpRet"] == 0.0  # the reward itself was never touched
    plain = PPOLagrangian("MlpPolicy", DummyVecEnv([_Channel]), n_steps=10, batch_size=10, seed=0)
    with pytest.raises(ValueError, match="penalty_advantage_weight"):
        plain.learn(10)
    with pytest.raises(ValueError, match="penalty_advantage_weight"):
        PPOLagrangian("MlpPolicy", DummyVecEnv([_Channel]), penalty_advantage_weight=-1.0)
