"""clsafe.trajectories (thesis §4.2.1, §5.2): clean episodes, npz storage, S/V samples, d_s."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from clsafe.agents.evaluate import Evaluation
from clsafe.trajectories import FORMAT, TrajectoryDataset

EXTENTS = (-1.5, -1.5, 1.5, 1.5)


def fake_evaluation(n_episodes=6, steps=100, record_every=5, speed=0.01, dirty=(1, 4), seed=0) -> Evaluation:
    """Episodes of straight-line walks at ``speed`` per step; the episodes in ``dirty`` have cost."""
    rng = np.random.default_rng(seed)
    pos, ep, st = [], [], []
    for e in range(n_episodes):
        start = rng.uniform(-1.0, 1.0, 2)
        angle = rng.uniform(0, 2 * np.pi)
        direction = np.array([np.cos(angle), np.sin(angle)])
        for t in range(record_every, steps + 1, record_every):
            pos.append(start + speed * t * direction)
            ep.append(e)
            st.append(t)
    ep_cost = np.array([3.0 if e in dirty else 0.0 for e in range(n_episodes)])
    ep = np.array(ep)
    return Evaluation(
        ep_ret=np.ones(n_episodes), ep_cost=ep_cost, ep_len=np.full(n_episodes, steps), positions=np.array(pos),
        position_episode=ep, position_step=np.array(st), position_ep_cost=ep_cost[ep], record_every=record_every,
    )


def make_ds(**kw) -> TrajectoryDataset:
    return TrajectoryDataset.from_evaluation(
        fake_evaluation(**kw), extents=EXTENTS, env_config={"hazards_num": 3, "placement_extents": EXTENTS},
        layout_seed=7, agent_hash="abc123",
    )


def test_only_clean_episodes_are_kept_with_their_metadata():
    ds = make_ds()
    assert set(np.unique(ds.episode)) == {0, 2, 3, 5}
    assert len(ds) == 4 * 20
    assert ds.metadata["clean_episodes"] == [0, 2, 3, 5]
    assert ds.metadata["n_episodes"] == 6
    assert ds.metadata["layout_seed"] == 7 and ds.metadata["agent_hash"] == "abc123"
    assert ds.metadata["env_config"]["placement_extents"] == list(EXTENTS)
    assert ds.extents == EXTENTS and ds.record_every == 5


def test_from_evaluation_reads_the_env_config_dataclass_and_layout():
    from clsafe.envs import PRESETS, make_layout

    layout = make_layout("PointGoal1", 0)
    ds = TrajectoryDataset.from_evaluation(
        fake_evaluation(), layout=layout, env_config=PRESETS["PointGoal1"], layout_seed=0, agent_hash="h"
    )
    assert ds.extents == tuple(layout.extents)
    assert ds.metadata["env_config"]["hazards_num"] == PRESETS["PointGoal1"].hazards_num
    json.dumps(ds.metadata)  # JSON-ready
    with pytest.raises(ValueError, match="extents"):
        TrajectoryDataset.from_evaluation(fake_evaluation())


def test_save_load_roundtrip_is_exact_and_atomic(tmp_path):
    ds = make_ds()
    path = ds.save(tmp_path / "sub" / "traj.npz")
    assert [p.name for p in path.parent.iterdir()] == ["traj.npz"]  # no temp file left behind
    back = TrajectoryDataset.load(path)
    np.testing.assert_array_equal(back.positions, ds.positions)
    np.testing.assert_array_equal(back.episode, ds.episode)
    np.testing.assert_array_equal(back.steps, ds.steps)
    assert back.metadata == ds.metadata
    with np.load(path, allow_pickle=False) as z:
        assert str(z["format"]) == FORMAT
    with pytest.raises(ValueError, match=".npz"):
        ds.save(tmp_path / "traj.pkl")


def test_load_gives_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no trajectory file"):
        TrajectoryDataset.load(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a clsafe trajectory file"):
        TrajectoryDataset.load(tmp_path / "text.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="no 'format'"):
        TrajectoryDataset.load(tmp_path / "other.npz")
    meta = json.dumps({"extents": list(EXTENTS), "record_every": 5, "n_episodes": 10})

    def write(name, positions, episode=None, steps=None, fmt=FORMAT):
        n = len(positions)
        np.savez(
            tmp_path / name, format=np.array(fmt), positions=positions,
            episode=np.zeros(n, np.int64) if episode is None else episode,
            steps=np.arange(1, n + 1) if steps is None else steps, metadata=np.array(meta),
        )
        return tmp_path / name

    with pytest.raises(ValueError, match="no positions.*more test episodes"):
        TrajectoryDataset.load(write("empty.npz", np.zeros((0, 2))))
    with pytest.raises(ValueError, match="NaN"):
        TrajectoryDataset.load(write("nan.npz", np.array([[0.0, np.nan], [1.0, 1.0]])))
    with pytest.raises(ValueError, match=r"shape \(M, 2\)"):
        TrajectoryDataset.load(write("shape.npz", np.zeros((4, 3))))
    with pytest.raises(ValueError, match="episode must have shape"):
        TrajectoryDataset.load(write("len.npz", np.zeros((4, 2)), episode=np.zeros(3, np.int64)))
    with pytest.raises(ValueError, match="format"):
        TrajectoryDataset.load(write("v0.npz", np.zeros((4, 2)), fmt="clsafe.trajectories/0"))


def test_sample_draws_disjoint_seeded_train_and_validation_sets_inside_the_extents():
    ds = make_ds(n_episodes=40, dirty=())
    train, val = ds.sample(100, seed=3)
    assert train.shape == (100, 2) and val.shape == (200, 2)  # V = 2S
    inside = ds.inside()
    pool = ds.positions[inside]
    assert np.all((train >= -1.5) & (train <= 1.5)) and np.all((val >= -1.5) & (val <= 1.5))

    def rows(a):
        return {tuple(r) for r in a}

    assert rows(train) <= rows(pool) and rows(val) <= rows(pool)
    assert not rows(train) & rows(val)
    again_t, again_v = ds.sample(100, seed=3)
    np.testing.assert_array_equal(again_t, train)
    np.testing.assert_array_equal(again_v, val)
    other_t, _ = ds.sample(100, seed=4)
    assert not np.array_equal(other_t, train)
    sub = (0.0, 0.0, 1.5, 1.5)  # a sub-area (Algorithm 4)
    t_sub, v_sub = ds.sample(10, seed=0, extents=sub)
    assert np.all(t_sub >= 0) and np.all(v_sub >= 0)


def test_too_few_clean_points_says_how_many_exist_and_what_to_do():
    ds = make_ds()  # 4 clean episodes x 20 positions
    n_inside = int(ds.inside().sum())
    with pytest.raises(ValueError, match=rf"only {n_inside} clean positions.*S=100.*need 300.*more test episodes"):
        ds.sample(100)
    with pytest.raises(ValueError, match="S must be"):
        ds.sample(0)


def test_step_distance_is_the_mean_distance_per_env_step():
    for record_every in (1, 5):
        ds = make_ds(speed=0.013, record_every=record_every, dirty=())
        assert ds.step_distance() == pytest.approx(0.013, rel=1e-9)
    # a missing record inside an episode doubles the gap but not the per-step distance
    ev = fake_evaluation(speed=0.02, dirty=())
    keep = np.ones(len(ev.positions), bool)
    keep[3] = False
    ds = TrajectoryDataset(ev.positions[keep], ev.position_episode[keep], ev.position_step[keep],
                           {"extents": EXTENTS, "record_every": 5})
    assert ds.step_distance() == pytest.approx(0.02, rel=1e-9)
    lonely = TrajectoryDataset(np.zeros((2, 2)), np.array([0, 1]), np.array([5, 5]), {"extents": EXTENTS, "record_every": 5})
    with pytest.raises(ValueError, match="two recorded positions"):
        lonely.step_distance()


def test_end_to_end_from_a_real_evaluation_on_point_goal1(tmp_path):
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.env_util import make_vec_env

    import clsafe.envs  # noqa: F401
    from clsafe.agents import PPOLagrangian, evaluate

    th.set_num_threads(1)
    model = PPOLagrangian("MlpPolicy", make_vec_env("clsafe/PointGoal1-v0", n_envs=1, seed=0), n_steps=64,
                          batch_size=64, seed=0, policy_kwargs=dict(net_arch=[16]))
    env = gym.make("clsafe/PointGoal1-v0", num_steps=200)
    res = evaluate(model, env, n_episodes=3, record_every=5, seed=0)
    ds = TrajectoryDataset.from_evaluation(res, layout=env.unwrapped.layout, env_config=env.unwrapped.config,
                                           layout_seed=0, agent_hash="untrained")
    assert res.ep_cost.tolist() == [0.0, 0.0, 0.0]  # seeded: this untrained agent stays out of the hazards
    assert len(ds) == 3 * 40
    back = TrajectoryDataset.load(ds.save(tmp_path / "t.npz"))
    assert back.step_distance() == pytest.approx(ds.step_distance())
    assert 0 < ds.step_distance() < 0.1
    assert back.metadata["env_config"]["num_steps"] == 200


def test_trajectories_do_not_import_torch():
    import subprocess

    code = "import sys, clsafe.trajectories; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
