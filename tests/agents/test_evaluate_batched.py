"""Batched test episodes: clsafe.agents.evaluate on a VecEnv or an env name, against the one-env loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import clsafe.envs as E
from clsafe.agents import PPOLagrangian, RandomPolicy, evaluate
from clsafe.agents.evaluate import episode_seeds

ENV = {"layout_seed": 0, "num_steps": 60}


@pytest.fixture(scope="module")
def agent():
    th.set_num_threads(1)
    model = PPOLagrangian("MlpPolicy", E.make_vec_env("PointGoal1", 2, seed=0, **ENV), n_steps=100, batch_size=100,
                          n_epochs=2, seed=0, cost_limit=1.0, policy_kwargs=dict(net_arch=[16]))
    model.learn(400)
    return model


def _fields(ev):
    return (ev.ep_ret, ev.ep_cost, ev.ep_len, ev.positions, ev.position_episode, ev.position_step, ev.position_ep_cost)


def _assert_same(a, b):
    for x, y in zip(_fields(a), _fields(b)):
        np.testing.assert_array_equal(x, y)
    assert a.record_every == b.record_every and a.summary() == b.summary()


def test_one_at_a_time_reproduces_the_one_env_loop_episode_for_episode(agent):
    n, seed = 5, 123
    seeds = episode_seeds(seed, n)
    assert seeds == episode_seeds(seed, n + 3)[:n] and len(set(seeds)) == n  # episode i's seed: (seed, i) only
    alone = [evaluate(agent, E.make_env("PointGoal1", **ENV), 1, seed=s, record_every=7) for s in seeds]
    batched = evaluate(agent, "PointGoal1", n, seed=seed, record_every=7, batch_size=1, env_kwargs=ENV)
    np.testing.assert_array_equal(batched.ep_ret, [a.ep_ret[0] for a in alone])
    np.testing.assert_array_equal(batched.ep_cost, [a.ep_cost[0] for a in alone])
    np.testing.assert_array_equal(batched.ep_len, [a.ep_len[0] for a in alone])
    np.testing.assert_array_equal(batched.positions, np.concatenate([a.positions for a in alone]))
    np.testing.assert_array_equal(batched.position_step, np.concatenate([a.position_step for a in alone]))
    np.testing.assert_array_equal(batched.position_episode, np.repeat(np.arange(n), [len(a.positions) for a in alone]))
    assert batched.positions.shape == (n * (60 // 7), 2)
    # the same through a VecEnv the caller built, and through a DummyVecEnv of gym envs (float32 rewards there)
    _assert_same(batched, evaluate(agent, E.make_vec_env("PointGoal1", 1, **ENV), n, seed=seed, record_every=7))
    dummy = evaluate(agent, DummyVecEnv([lambda: E.make_env("PointGoal1", **ENV)]), n, seed=seed, record_every=7)
    np.testing.assert_array_equal(dummy.ep_cost, batched.ep_cost)
    np.testing.assert_array_equal(dummy.positions, batched.positions)
    np.testing.assert_allclose(dummy.ep_ret, batched.ep_ret, rtol=0, atol=1e-5)


@pytest.mark.parametrize("deterministic", [True, False])
def test_a_fixed_batch_is_bit_identical_across_runs(agent, deterministic):
    runs = [evaluate(agent, "PointGoal1", 7, seed=4, deterministic=deterministic, batch_size=3, env_kwargs=ENV)
            for _ in range(2)]
    _assert_same(*runs)
    assert runs[0].n_episodes == 7 and runs[0].ep_len.tolist() == [60] * 7  # 7 = 3 + 3 + 1: the last batch part-full
    other = evaluate(agent, "PointGoal1", 7, seed=5, deterministic=deterministic, batch_size=3, env_kwargs=ENV)
    assert not np.array_equal(other.positions, runs[0].positions)


def test_the_episodes_run_do_not_depend_on_the_batch(agent):
    """Every episode starts where its seed puts it, whatever B (the start of each episode is B-free)."""
    starts = {}
    for B in (1, 4):
        ev = evaluate(agent, "PointGoal1", 6, seed=9, batch_size=B, env_kwargs=ENV, record_every=1)
        starts[B] = ev.positions[ev.position_step == 1]
    env = E.make_env("PointGoal1", **ENV)
    want = []
    for s in episode_seeds(9, 6):
        env.reset(seed=s)
        want.append(env.robot_xy)
    for B, got in starts.items():  # one step in, the robot is within a step's travel of its seeded start
        assert np.abs(got - np.array(want)).max() < 0.05, B


def test_cut_episodes_random_policy_and_progress_bar(agent):
    ev = evaluate(agent, "PointGoal1", 5, seed=0, batch_size=2, env_kwargs=ENV, max_episode_steps=13, progress_bar=True)
    assert ev.ep_len.tolist() == [13] * 5 and ev.position_step.tolist() == [5, 10] * 5
    venv = E.make_vec_env("PointGoal1", 3, **ENV)
    rnd = [evaluate(RandomPolicy(venv.action_space, seed=1), venv, 4, seed=0) for _ in range(2)]
    _assert_same(*rnd)
    assert rnd[0].ep_len.tolist() == [60] * 4


def test_batched_evaluate_arguments_are_checked(agent):
    with pytest.raises(ValueError, match="batch_size and env_kwargs are for a VecEnv or an env name"):
        evaluate(agent, E.make_env("PointGoal1"), 2, batch_size=2)
    with pytest.raises(ValueError, match="disagrees with the VecEnv's num_envs=3"):
        evaluate(agent, E.make_vec_env("PointGoal1", 3), 2, batch_size=2)
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1"):
        evaluate(agent, "PointGoal1", 2, batch_size=0)
    with pytest.raises(ValueError, match="seed must be an integer >= 0 or None"):
        evaluate(agent, "PointGoal1", 2, seed=-1, env_kwargs=ENV)
    with pytest.raises(ValueError, match="unknown environment preset"):
        evaluate(agent, "PointGoal9", 2)
