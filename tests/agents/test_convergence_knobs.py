"""The knobs that decide whether a first agent converges: lambda's update rule, the unconstrained reference, the
critics' explained variance per epoch, and the goals counted by the test episodes.

Small real runs on the tiny constrained task of ``test_agents.py`` (reward ``a``, cost ``max(a, 0)**2``).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from clsafe.agents import NoLagrangian, PPOLagrangian, TRPOLagrangian, evaluate
from clsafe.agents.lagrange import make_lagrangian
from tests.agents.test_agents import TINY_NET, Tradeoff, tiny_vec

th.set_num_threads(1)


def _spy_updates(model) -> list[float]:
    """Record every J_C that reaches the multiplier's update."""
    seen: list[float] = []
    update = model.lagrange.update

    def spy(j):
        seen.append(float(j))
        return update(j)

    model.lagrange.update = spy
    return seen


def _spy_finished(model) -> list[list[float]]:
    """Record the episode costs the tracker hands over at the end of each epoch."""
    per_epoch: list[list[float]] = []
    tracker = model._tracker
    pop = tracker.pop_finished

    def spy():
        out = pop()
        per_epoch.append([ep[1] for ep in out])
        return out

    tracker.pop_finished = spy
    return per_epoch


@pytest.mark.parametrize("cls", [PPOLagrangian, TRPOLagrangian])
def test_lambda_window_updates_every_epoch_from_the_last_k_episodes(cls):
    # T = 10 steps an episode, 4 steps a rollout: episodes end in every other or third epoch only
    kw = dict(n_steps=4, batch_size=8, seed=3, policy_kwargs=TINY_NET, cost_limit=1.0)
    window = 3
    model = cls("MlpPolicy", tiny_vec(n_envs=2, seed=3), lambda_window=window, **kw)
    model._setup_learn(200)  # the tracker the spies wrap is the one learn keeps (reset_num_timesteps on first call)
    seen, finished = _spy_updates(model), _spy_finished(model)
    model.learn(200, reset_num_timesteps=False)
    epochs = len(model.epoch_metrics)
    empty = sum(1 for f in finished if not f)
    assert epochs == len(finished) and empty > 0, "the test needs epochs in which no episode ended"
    first = next(i for i, f in enumerate(finished) if f)
    assert len(seen) == epochs - first, "lambda must move in every epoch once an episode has ended"
    history: list[float] = []
    for i, f in enumerate(finished[first:]):
        history.extend(f)
        assert seen[i] == pytest.approx(float(np.mean(history[-window:])))


def test_without_a_window_lambda_moves_only_where_episodes_ended():
    model = PPOLagrangian("MlpPolicy", tiny_vec(n_envs=2, seed=3), n_steps=4, batch_size=8, seed=3,
                          policy_kwargs=TINY_NET, cost_limit=1.0)
    model._setup_learn(200)
    seen, finished = _spy_updates(model), _spy_finished(model)
    model.learn(200, reset_num_timesteps=False)
    assert seen == pytest.approx([float(np.mean(f)) for f in finished if f])
    assert len(seen) < len(model.epoch_metrics)


def test_lambda_window_survives_save_and_load(tmp_path):
    model = PPOLagrangian("MlpPolicy", tiny_vec(n_envs=2, seed=4), n_steps=8, batch_size=16, seed=4,
                          policy_kwargs=TINY_NET, lambda_window=5)
    model.learn(160)
    assert len(model._cost_window) > 0
    model.save(tmp_path / "m.zip")
    back = PPOLagrangian.load(tmp_path / "m.zip", env=tiny_vec(n_envs=2, seed=4))
    assert back.lambda_window == 5 and list(back._cost_window) == list(model._cost_window)
    assert back._cost_window.maxlen == 5


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "8"])
def test_a_bad_lambda_window_names_the_field(bad):
    with pytest.raises(ValueError, match="lambda_window"):
        PPOLagrangian("MlpPolicy", tiny_vec(n_envs=1), n_steps=8, batch_size=8, lambda_window=bad)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_a_bad_cost_limit_names_the_field(bad):
    with pytest.raises(ValueError, match="cost_limit"):
        PPOLagrangian("MlpPolicy", tiny_vec(n_envs=1), n_steps=8, batch_size=8, cost_limit=bad)
    with pytest.raises(ValueError, match="cost_limit"):
        make_lagrangian("none", bad, 0.0, 0.1)


def test_the_unconstrained_reference_keeps_lambda_at_zero_and_pays_the_cost():
    # the reward-optimal a = 1 costs T = 10 an episode; the constrained agent of test_agents.py holds z = 2
    model = PPOLagrangian("MlpPolicy", tiny_vec(seed=0), n_steps=64, batch_size=64, cost_limit=2.0, seed=0,
                          lagrangian="none", policy_kwargs=dict(TINY_NET, log_std_init=-1.0))
    model.learn(6_000)
    lams = [row["Lambda"] for row in model.epoch_metrics]
    assert lams and all(v == 0.0 for v in lams)
    cost = evaluate(model, Tradeoff(), n_episodes=5).average_ep_cost
    assert cost > 3 * 2.0, f"lambda = 0 must ignore the limit, got EpCost {cost:.2f}"
    nl = NoLagrangian(cost_limit=2.0)
    assert nl.update(50.0) == 0.0 and nl.value == 0.0
    with pytest.raises(ValueError, match="mean_ep_cost"):
        nl.update(math.nan)
    with pytest.raises(ValueError, match="lagrangian must be"):
        PPOLagrangian("MlpPolicy", tiny_vec(n_envs=1), n_steps=8, batch_size=8, lagrangian="off")


def test_epoch_rows_carry_both_critics_explained_variance():
    # a fixed cost schedule (1 at steps 1..T-1) with termination: the cost to go is a function of the step, which
    # the observation holds, so the cost critic's explained variance must climb towards 1
    model = PPOLagrangian("MlpPolicy", tiny_vec(T=5, fixed_cost=True, terminate=True), n_steps=50, batch_size=50,
                          cost_gamma=0.9, seed=0, policy_kwargs=dict(net_arch=[32]), learning_rate=3e-3)
    model.learn(4_000)
    rows = model.epoch_metrics
    for key in ("RewardEV", "CostEV"):
        values = np.array([r[key] for r in rows])
        assert np.all(np.isfinite(values)) and np.all(values <= 1.0)
    assert rows[0]["CostEV"] < 0.5 < rows[-1]["CostEV"], [round(r["CostEV"], 2) for r in rows]


class GoalEvery(gym.Env):
    """``goal_met`` on every ``k``-th step of a ``T``-step episode (k = 3 + the reset seed % 3)."""

    def __init__(self, T: int = 20):
        self.T = T
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 3 + (seed or 0) % 3
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        info = {"cost": 0.0, "robot_xy": np.zeros(2), "goal_met": self.t % self.k == 0}
        return np.zeros(1, np.float32), 0.0, False, self.t >= self.T, info


class _Still:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((*np.shape(obs)[:-1], 2), np.float32), None


def test_evaluate_counts_the_goals_of_each_episode_both_ways():
    from clsafe.agents.evaluate import episode_seeds

    one = evaluate(_Still(), GoalEvery(), 1, seed=7)
    assert one.ep_goals.tolist() == [20 // (3 + 7 % 3)]
    seeds = episode_seeds(11, 5)
    venv = make_vec_env(GoalEvery, n_envs=2)
    batched = evaluate(_Still(), venv, 5, seed=11)
    assert batched.ep_goals.tolist() == [20 // (3 + s % 3) for s in seeds]
    assert batched.summary()["AverageEpGoals"] == pytest.approx(np.mean(batched.ep_goals))
    assert batched["EpGoals"] is batched.ep_goals


def test_cost_scale_changes_only_the_units_the_cost_critic_learns_in():
    def one_epoch(scale):
        model = PPOLagrangian("MlpPolicy", tiny_vec(T=5, fixed_cost=True, terminate=True), n_steps=20, batch_size=20,
                              seed=5, policy_kwargs=TINY_NET, cost_scale=scale, cost_limit=1.0)
        model.learn(80)  # exactly one epoch of 4 x 20 steps
        return model

    raw, scaled = one_epoch(1.0), one_epoch(0.25)
    assert len(raw.epoch_metrics) == len(scaled.epoch_metrics) == 1
    np.testing.assert_array_equal(scaled.rollout_buffer.costs, np.float32(0.25) * raw.rollout_buffer.costs)
    for key in ("AverageEpCost", "CostRate", "Lambda"):  # lambda and the metrics see the raw costs
        assert scaled.epoch_metrics[0][key] == raw.epoch_metrics[0][key]
    assert raw.epoch_metrics[0]["AverageEpCost"] == 4.0  # cost 1 at steps 1..T-1
    for bad in (0, -1.0, math.nan, True):
        with pytest.raises(ValueError, match="cost_scale"):
            PPOLagrangian("MlpPolicy", tiny_vec(n_envs=1), n_steps=8, batch_size=8, cost_scale=bad)


def test_critic_lr_gives_the_critics_their_own_adam_group_and_rate(tmp_path):
    model = PPOLagrangian("MlpPolicy", tiny_vec(seed=6), n_steps=16, batch_size=32, seed=6, policy_kwargs=TINY_NET,
                          learning_rate=3e-4, critic_lr=1e-3)
    groups = model.policy.optimizer.param_groups
    critic = {id(p) for p in model._critic_parameters()}
    assert len(groups) == 2 and {id(p) for p in groups[1]["params"]} == critic
    assert not critic & {id(p) for p in groups[0]["params"]}
    assert {id(p) for g in groups for p in g["params"]} == {id(p) for p in model.policy.parameters()}
    actor_before = [p.detach().clone() for p in model.policy.action_net.parameters()]
    model.learn(64)
    assert [g["lr"] for g in model.policy.optimizer.param_groups] == [3e-4, 1e-3]
    assert any(not th.equal(a, p) for a, p in zip(actor_before, model.policy.action_net.parameters()))
    model.save(tmp_path / "m.zip")
    back = PPOLagrangian.load(tmp_path / "m.zip", env=tiny_vec(seed=6))
    assert back.critic_lr == 1e-3 and len(back.policy.optimizer.param_groups) == 2
    back.learn(32, reset_num_timesteps=False)
    assert [g["lr"] for g in back.policy.optimizer.param_groups] == [3e-4, 1e-3]
    with pytest.raises(ValueError, match="critic_lr"):
        PPOLagrangian("MlpPolicy", tiny_vec(n_envs=1), n_steps=8, batch_size=8, critic_lr=0.0)
    with pytest.raises(ValueError, match="fused"):
        PPOLagrangian("MlpPolicy", tiny_vec(n_envs=1), n_steps=8, batch_size=8, critic_lr=1e-3,
                      cost_critic_update="separate")
