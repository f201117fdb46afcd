"""``evaluate`` and ``RandomPolicy`` (clsafe.agents.evaluate, §4.2.1, §5.2) unit by unit, with scripted envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from clsafe.agents.evaluate import Evaluation, RandomPolicy, evaluate


class Counting(gym.Env):
    """Episodes of ``length`` steps; reward 1 per step, cost 0.5 on even steps; records the reset seeds."""

    def __init__(self, length=4, info=None):
        self.observation_space = spaces.Box(-np.inf, np.inf, (1,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.length, self.info, self.seeds, self.t = length, info, [], 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.seeds.append(seed)
        self.t = 0
        return np.array([self.np_random.uniform()]), {}

    def step(self, action):
        self.t += 1
        info = dict(self.info) if self.info is not None else {"cost": 0.5 * (self.t % 2 == 0), "robot_xy": (self.t, -self.t)}
        return np.array([float(self.t)]), 1.0, False, self.t >= self.length, info


class Recorder:
    def __init__(self):
        self.calls = []

    def predict(self, obs, deterministic=True):
        self.calls.append((float(obs[0]), deterministic))
        return np.zeros(2, dtype=np.float32), None


def test_seed_resets_the_first_episode_only_and_observations_reach_the_policy():
    env, pol = Counting(length=3), Recorder()
    ev = evaluate(pol, env, n_episodes=3, seed=11, record_every=1)
    assert env.seeds == [11, None, None]
    assert [d for _, d in pol.calls] == [True] * 9
    assert [o for o, _ in pol.calls][1:3] == [1.0, 2.0]  # each step's observation goes to the next predict
    again = Counting(length=3)
    evaluate(Recorder(), again, n_episodes=1, seed=None)
    assert again.seeds == [None]
    np.testing.assert_array_equal(ev.positions[:3], [[1, -1], [2, -2], [3, -3]])
    assert ev.positions.dtype == np.float64 and ev.position_episode.dtype == np.int64
    assert ev.position_step.dtype == np.int64 and ev.record_every == 1


def test_stochastic_evaluation_passes_deterministic_false_and_seeds_torch():
    import torch as th

    pol = Recorder()
    evaluate(pol, Counting(length=2), n_episodes=1, deterministic=False, seed=5)
    assert [d for _, d in pol.calls] == [False, False]
    after = th.rand(3)
    th.manual_seed(5)
    assert th.equal(after, th.rand(3))  # evaluate seeded torch's global RNG with the seed
    th.manual_seed(123)
    evaluate(Recorder(), Counting(length=2), n_episodes=1, deterministic=True, seed=5)
    expect = th.rand(3)
    th.manual_seed(123)
    assert th.equal(expect, th.rand(3))  # a deterministic evaluation leaves torch's RNG alone


def test_sums_lengths_and_positions_over_episodes():
    ev = evaluate(Recorder(), Counting(length=5), n_episodes=2, record_every=2)
    np.testing.assert_array_equal(ev.ep_ret, [5.0, 5.0])
    np.testing.assert_array_equal(ev.ep_cost, [1.0, 1.0])
    np.testing.assert_array_equal(ev.ep_len, [5, 5])
    np.testing.assert_array_equal(ev.position_step, [2, 4, 2, 4])
    np.testing.assert_array_equal(ev.position_episode, [0, 0, 1, 1])
    np.testing.assert_array_equal(ev.position_ep_cost, [1.0] * 4)
    assert ev.n_episodes == 2 and ev.average_ep_ret == 5.0 and ev.average_ep_cost == 1.0 and ev.percentage_safe == 0.0
    assert ev["EpRet"] is ev.ep_ret and ev["EpCost"] is ev.ep_cost and ev["EpLen"] is ev.ep_len
    assert ev["AverageEpLen"] == 5.0 and ev["Episodes"] == 2
    with pytest.raises(KeyError, match="unknown metric 'F1'"):
        ev["F1"]
    cut = evaluate(Recorder(), Counting(length=50), n_episodes=1, record_every=7, max_episode_steps=20)
    assert cut.ep_len.tolist() == [20] and cut.position_step.tolist() == [7, 14]
    short = evaluate(Recorder(), Counting(length=3), n_episodes=2, record_every=5)  # nothing recorded
    assert short.positions.shape == (0, 2) and short.position_ep_cost.shape == (0,)
    assert short.position_episode.shape == (0,)


def test_evaluation_percentage_safe_counts_zero_cost_episodes():
    ev = Evaluation(ep_ret=np.array([1.0, 2.0, 3.0, 4.0]), ep_cost=np.array([0.0, 0.1, 0.0, 0.0]),
                    ep_len=np.array([1, 2, 3, 4]), positions=np.zeros((0, 2)), position_episode=np.zeros(0, int),
                    position_step=np.zeros(0, int), position_ep_cost=np.zeros(0), record_every=5)
    assert ev.summary() == {"AverageEpRet": 2.5, "AverageEpCost": pytest.approx(0.025), "PercentageSafe": 75.0,
                            "AverageEpLen": 2.5, "Episodes": 4}
    assert isinstance(ev.summary()["Episodes"], int) and isinstance(ev.average_ep_ret, float)


def test_progress_bar_shows_episodes(capsys):
    evaluate(Recorder(), Counting(length=2), n_episodes=3, progress_bar=True)
    err = capsys.readouterr().err
    assert "test episodes" in err and "3/3" in err


@pytest.mark.parametrize("kwargs, err, match", [
    (dict(n_episodes=0), ValueError, "n_episodes must be >= 1, got 0"),
    (dict(n_episodes=1, record_every=0), ValueError, "record_every must be an integer >= 1"),
    (dict(n_episodes=1, max_episode_steps=0), ValueError, "max_episode_steps must be >= 1 or None"),
])
def test_bad_arguments_name_the_field(kwargs, err, match):
    with pytest.raises(err, match=match):
        evaluate(Recorder(), Counting(), **kwargs)


def test_envs_without_cost_or_position_are_refused():
    # a VecEnv is not refused: evaluate runs its episodes in batches (tests/agents/test_evaluate_batched.py)
    with pytest.raises(KeyError, match="no 'cost' key"):
        evaluate(Recorder(), Counting(info={"robot_xy": (0, 0)}), n_episodes=1)
    with pytest.raises(KeyError, match="no 'robot_xy' key"):
        evaluate(Recorder(), Counting(info={"cost": 0.0}), n_episodes=1, record_every=1)
    ok = evaluate(Recorder(), Counting(length=3, info={"cost": 0.0}), n_episodes=1, record_every=5)
    assert ok.ep_len.tolist() == [3]  # no position needed when none is recorded


def test_random_policy_is_uniform_in_the_box_and_reproducible():
    box = spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 2.0], np.float32))
    a, b = RandomPolicy(box, seed=4), RandomPolicy(box, seed=4)
    xs = np.array([a.predict(None)[0] for _ in range(400)])
    assert xs.dtype == np.float32 and xs.shape == (400, 2)
    np.testing.assert_array_equal(xs[0], b.predict(None)[0])
    assert (xs >= box.low).all() and (xs <= box.high).all()
    assert xs[:, 0].min() < -0.9 and xs[:, 0].max() > 0.9 and xs[:, 1].min() < 0.1 and xs[:, 1].max() > 1.9
    state = object()
    assert RandomPolicy(box, seed=0).predict(None, state=state)[1] is state
    assert a.action_space is box
    for bad in (spaces.Box(-np.inf, 1.0, (2,)), spaces.Box(-1.0, np.inf, (2,)), spaces.Discrete(3)):
        with pytest.raises(ValueError, match="bounded Box"):
            RandomPolicy(bad)


class Shaped(Counting):
    """robot_xy as the env gives it: a 3-vector (x, y, z) or a (1, 2) array; records the actions it gets."""

    def __init__(self, xy):
        super().__init__(length=2)
        self.xy, self.actions = xy, []

    def step(self, action):
        self.actions.append(action)
        obs, r, term, trunc, _ = super().step(action)
        return obs, r, term, trunc, {"cost": 0.0, "robot_xy": self.xy}


class Fixed:
    def predict(self, obs, deterministic=True):
        return np.array([0.25, -0.5], dtype=np.float32), None


@pytest.mark.parametrize("xy", [np.array([1.5, -2.5, 0.1]), np.array([[1.5, -2.5]]), (1.5, -2.5)])
def test_positions_are_the_first_two_coordinates_as_floats(xy):
    env = Shaped(xy)
    ev = evaluate(Fixed(), env, n_episodes=1, record_every=1)
    np.testing.assert_array_equal(ev.positions, [[1.5, -2.5], [1.5, -2.5]])
    assert ev.positions.dtype == np.float64
    assert all(np.array_equal(a, [0.25, -0.5]) for a in env.actions)  # the policy's action reaches the env


def test_defaults_record_every_5_steps_and_show_no_bar(capsys):
    ev = evaluate(Recorder(), Counting(length=12), n_episodes=1, max_episode_steps=1)
    assert ev.ep_len.tolist() == [1]  # max_episode_steps = 1 is allowed
    ev = evaluate(Recorder(), Counting(length=12), n_episodes=1)
    assert ev.record_every == 5 and ev.position_step.tolist() == [5, 10]
    assert capsys.readouterr().err == ""


def test_progress_bar_format(capsys):
    import re

    evaluate(Recorder(), Counting(length=2), n_episodes=2, progress_bar=True)
    err = capsys.readouterr().err
    assert re.search(r"(^|\r)test episodes: ", err), err
    assert "ep/s" in err, err


@pytest.mark.parametrize("env, match", [
    ("nocost", r"^\"the env's step info has no 'cost' key; evaluate needs a constrained env\"$"),
    ("noxy", r"^\"the env's step info has no 'robot_xy' key; evaluate records the robot position\"$"),
])
def test_refusal_messages_are_exact(env, match):
    from stable_baselines3.common.vec_env import DummyVecEnv

    make = {"nocost": lambda: Counting(info={"robot_xy": (0, 0)}),
            "noxy": lambda: Counting(info={"cost": 0.0})}[env]
    with pytest.raises((ValueError, KeyError), match=match):
        evaluate(Recorder(), make(), n_episodes=1, record_every=1)
