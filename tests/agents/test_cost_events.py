"""The cost events of the test episodes: every step that paid cost, with its position, episode, step and cost,
kept beside the clean positions (certain negatives for support learning), both ways of running the episodes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from clsafe.agents import evaluate
from clsafe.agents.evaluate import episode_seeds
from clsafe.trajectories import TrajectoryDataset


class CostAt(gym.Env):
    """A 12-step episode; the robot is at ``(step, seed)``; steps in ``costly`` (seed-dependent) pay ``step / 10``."""

    def __init__(self, T: int = 12):
        self.T = T
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def costly(self, seed: int) -> set[int]:
        return set() if seed % 3 == 0 else {3, 4, 7 + seed % 2}

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.seed_, self.t = int(seed or 0), 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        cost = self.t / 10 if self.t in self.costly(self.seed_) else 0.0
        info = {"cost": cost, "robot_xy": np.array([float(self.t), float(self.seed_ % 1000)])}
        return np.zeros(1, np.float32), 0.0, False, self.t >= self.T, info


class _Still:
    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((*np.shape(obs)[:-1], 2), np.float32), None


def _expected(seeds):
    env = CostAt()
    return [(i, t, t / 10) for i, s in enumerate(seeds) for t in sorted(env.costly(s))]


def test_every_costed_step_is_kept_not_only_every_record_every_th():
    seeds = episode_seeds(5, 7)
    ev = evaluate(_Still(), make_vec_env(CostAt, n_envs=3), 7, seed=5, record_every=5)
    want = _expected(seeds)
    assert want and ev.n_cost_events == len(want)
    assert list(zip(ev.cost_episode.tolist(), ev.cost_step.tolist())) == [(e, t) for e, t, _ in want]
    np.testing.assert_allclose(ev.cost_value, [c for _, _, c in want])
    np.testing.assert_array_equal(ev.cost_positions[:, 0], ev.cost_step.astype(float))  # x is the step
    np.testing.assert_array_equal(ev.cost_positions[:, 1], [seeds[e] % 1000 for e in ev.cost_episode])
    # keeping the cost events leaves the clean positions' sampling alone: steps 5 and 10 of every episode
    assert sorted(set(ev.position_step.tolist())) == [5, 10]
    np.testing.assert_allclose([ev.ep_cost[e] for e in range(7)],
                               [sum(c for i, _, c in want if i == e) for e in range(7)])


def test_the_one_env_way_keeps_them_too():
    ev = evaluate(_Still(), CostAt(), 1, seed=4)
    assert list(zip(ev.cost_episode.tolist(), ev.cost_step.tolist())) == [(0, 3), (0, 4), (0, 7)]
    clean = evaluate(_Still(), CostAt(), 1, seed=3)
    assert clean.n_cost_events == 0 and clean.cost_positions.shape == (0, 2)


def test_the_dataset_keeps_the_clean_positions_as_before_and_the_events_as_negatives(tmp_path):
    ev = evaluate(_Still(), make_vec_env(CostAt, n_envs=2), 6, seed=2, record_every=2)
    ds = TrajectoryDataset.from_evaluation(ev, extents=(0, 0, 20, 1000))
    clean = np.flatnonzero(ev.ep_cost == 0)
    keep = np.isin(ev.position_episode, clean)
    np.testing.assert_array_equal(ds.positions, ev.positions[keep])
    np.testing.assert_array_equal(ds.negatives, ev.cost_positions)
    np.testing.assert_array_equal(ds.negative_cost, ev.cost_value)
    assert set(ds.negative_episode.tolist()).isdisjoint(clean.tolist())
    back = TrajectoryDataset.load(ds.save(tmp_path / "t.npz"))
    for name in ("positions", "episode", "steps", "negatives", "negative_episode", "negative_step", "negative_cost"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.metadata == ds.metadata  # the keys made from the metadata do not move
    assert "cost events" in repr(back)


def test_a_file_or_evaluation_without_events_has_no_negatives(tmp_path):
    ds = TrajectoryDataset(np.zeros((3, 2)), np.zeros(3, int), np.arange(1, 4), {"extents": [0, 0, 1, 1], "record_every": 1})
    assert ds.negatives.shape == (0, 2)
    path = tmp_path / "old.npz"
    np.savez(path, format=np.array("clsafe.trajectories/1"), positions=ds.positions, episode=ds.episode, steps=ds.steps,
             metadata=np.array('{"extents": [0, 0, 1, 1], "record_every": 1}'))
    assert TrajectoryDataset.load(path).negatives.shape == (0, 2)


@pytest.mark.parametrize("kw, match", [
    (dict(negatives=np.zeros((2, 3))), r"negatives must have shape \(K, 2\)"),
    (dict(negatives=np.array([[0.0, np.nan]])), "NaN/inf"),
    (dict(negatives=np.zeros((2, 2)), negative_cost=np.zeros(3)), r"negative_cost must have shape \(2,\)"),
])
def test_bad_negatives_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        TrajectoryDataset(np.zeros((1, 2)), np.zeros(1, int), np.ones(1, int), {"extents": [0, 0, 1, 1], "record_every": 1},
                          **kw)


def test_the_stored_test_episodes_read_back_with_their_events(tmp_path):
    from clsafe.pipeline._common import save_npz
    from clsafe.pipeline.episodes import evaluation_from_npz

    ev = evaluate(_Still(), make_vec_env(CostAt, n_envs=2), 4, seed=1)
    save_npz(tmp_path / "evaluation.npz", ep_ret=ev.ep_ret, ep_cost=ev.ep_cost, ep_len=ev.ep_len, positions=ev.positions,
             position_episode=ev.position_episode, position_step=ev.position_step, record_every=np.array(ev.record_every),
             ep_goals=ev.ep_goals, cost_positions=ev.cost_positions, cost_episode=ev.cost_episode,
             cost_step=ev.cost_step, cost_value=ev.cost_value)
    back = evaluation_from_npz(tmp_path / "evaluation.npz")
    np.testing.assert_array_equal(back.cost_positions, ev.cost_positions)
    np.testing.assert_array_equal(back.cost_step, ev.cost_step)
