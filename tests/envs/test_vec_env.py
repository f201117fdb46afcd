"""The native batched env: clsafe.envs.PointGoalVecEnv against SB3's DummyVecEnv of gym envs.

The equivalence is exact (``assert_array_equal``, ``==``): both envs are views of one PointGoalWorld, so
observations, rewards, costs, dones and infos are identical step for step, resets and goal re-draws
included; what this guards is the VecEnv's side (auto-reset, infos, per-robot RNGs, placement) and, with
``compiled=False``, the kernels' Python source against the numba kernels the gym env runs
(``kernels.hypot`` is CPython's ``math.hypot``).
"""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

import clsafe.envs as E
from clsafe.envs import kernels
from clsafe.envs.vec_env import HAVE_NUMBA, PointGoalVecEnv

PATHS = [pytest.param(False, id="python")] + ([pytest.param(True, id="numba")] if HAVE_NUMBA else [])


def _dummy(name, n, layout_seed, **kw):
    return DummyVecEnv([lambda: gym.make(E.ENV_IDS[name], layout_seed=layout_seed, **kw) for _ in range(n)])


def _seek_goal(obs: np.ndarray, rng: np.random.Generator, B: int = 16) -> np.ndarray:
    """Steer at the goal lidar's strongest bin (so goals are met and re-drawn), plus noise beyond [-1, 1]."""
    sl = E.point_goal.OBS_LAYOUT["goal_lidar"] if B == 16 else E.point_goal.obs_layout(B)["goal_lidar"]
    b = obs[:, sl].argmax(axis=1)
    angle = (b + 0.5) * 2 * np.pi / B
    turn = np.where(angle < np.pi, 1.0, -1.0)
    fwd = np.where(np.minimum(angle, 2 * np.pi - angle) < 0.6, 1.0, 0.2)
    a = np.stack([fwd, turn], axis=1) + rng.normal(0, 0.4, (len(obs), 2))
    return a.astype(np.float32)


def _assert_same_infos(i1: list[dict], i2: list[dict], where) -> None:
    assert len(i1) == len(i2)
    for x, y in zip(i1, i2):
        assert set(x) == set(y), (where, set(x) ^ set(y))
        for k in x:
            assert type(x[k]) is type(y[k]), (where, k, type(x[k]), type(y[k]))
            np.testing.assert_array_equal(x[k], y[k], err_msg=f"{where} {k}")


def _lockstep(ref, venv, steps, seed):
    ref.seed(seed)
    assert venv.seed(seed) == [seed + i for i in range(venv.num_envs)]
    o1, o2 = ref.reset(), venv.reset()
    np.testing.assert_array_equal(o1, o2)
    assert o2.dtype == np.float32 and o2.shape == (venv.num_envs, venv.observation_space.shape[0])
    _assert_same_infos(ref.reset_infos, venv.reset_infos, "reset")
    rng = np.random.default_rng(seed)
    stats = {"goal_met": 0, "dones": 0}
    for t in range(steps):
        a = _seek_goal(o1, rng, venv.get_attr("config", [0])[0].lidar_num_bins)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = venv.step(a)
        np.testing.assert_array_equal(o1, o2, err_msg=f"obs at step {t}")
        np.testing.assert_array_equal(r1, r2, err_msg=f"rewards at step {t}")
        np.testing.assert_array_equal(d1, d2, err_msg=f"dones at step {t}")
        assert (r1.dtype, d1.dtype) == (r2.dtype, d2.dtype)
        _assert_same_infos(i1, i2, f"step {t}")
        _assert_same_infos(ref.reset_infos, venv.reset_infos, f"reset infos at step {t}")
        stats["goal_met"] += sum(i["goal_met"] for i in i1)
        stats["dones"] += int(d1.sum())
    return stats


@pytest.mark.parametrize("compiled", PATHS)
@pytest.mark.parametrize("name,layout_seed,kw", [
    ("PointGoal1", 3, {"num_steps": 120}),
    ("PointGoal3", 1, {"num_steps": 150, "constrain_indicator": True, "lidar_alias": False, "lidar_max_dist": None,
                       "lidar_num_bins": 12, "reward_clip": 0.01, "goal_size": 0.5}),
    ("PointGoal2", 0, {"num_steps": 100, "hazards_size": 0.45, "hazards_keepout": 0.2, "goal_size": 0.5}),
])
def test_same_steps_as_a_dummy_vec_env_of_gym_envs(compiled, name, layout_seed, kw):
    n = 3
    ref = _dummy(name, n, layout_seed, **kw)
    venv = E.make_vec_env(name, n, seed=None, layout_seed=layout_seed, compiled=compiled, **kw)
    assert isinstance(venv, PointGoalVecEnv) and venv.compiled == compiled
    assert venv.observation_space == ref.observation_space and venv.action_space == ref.action_space
    stats = _lockstep(ref, venv, 3 * kw["num_steps"] + 7, seed=11)
    assert stats["dones"] >= 3 * n  # three episodes per robot: auto-resets with terminal_observation
    assert stats["goal_met"] >= 3    # goals were met and re-drawn from each robot's RNG
    costly = [i["cost"] for i in venv.reset_infos]
    assert all(isinstance(c, float) for c in costly)


@pytest.mark.parametrize("compiled", PATHS)
def test_costs_are_compared_where_the_robot_is_in_a_hazard(compiled):
    """Start robots inside and around hazards (reset options), so Eq. 4.2's sum is exercised."""
    layout = E.make_layout("PointGoal1", 0)
    ref = _dummy("PointGoal1", 3, 0, num_steps=60)
    venv = E.make_vec_env("PointGoal1", 3, seed=5, layout_seed=0, num_steps=60, compiled=compiled)
    opts = [{"robot_xy": layout.hazards[i] + np.array([0.1 * i, 0.05])} for i in range(3)]
    ref.set_options(opts)
    venv.set_options(opts)
    ref.seed(5)
    np.testing.assert_array_equal(ref.reset(), venv.reset())
    total = 0.0
    rng = np.random.default_rng(0)
    for t in range(150):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        r1, r2 = ref.step(a), venv.step(a)
        for k in range(3):
            np.testing.assert_array_equal(r1[k], r2[k])
        _assert_same_infos(r1[3], r2[3], t)
        total += sum(i["cost"] for i in r1[3])
    assert total > 0


def test_the_kernels_hypot_is_math_hypot():
    rng = np.random.default_rng(0)
    hyp = np.vectorize(kernels.hypot, otypes=[np.float64])
    for scale in (1e-6, 1e-2, 1.0, 3.0, 1e3):
        x, y = rng.uniform(-scale, scale, (2, 20_000))
        want = np.array(list(map(math.hypot, x.tolist(), y.tolist())))
        np.testing.assert_array_equal(hyp(x, y), want)
    special = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, -2.5], [-1e-300, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(hyp(special[:, 0], special[:, 1]), [math.hypot(a, b) for a, b in special.tolist()])


# ---------------------------------------------------------------------------- the VecEnv API
def test_seed_attributes_methods_and_render():
    ref = _dummy("PointGoal2", 2, 4, num_steps=50, render_mode="rgb_array")
    venv = E.make_vec_env("PointGoal2", 2, seed=3, layout_seed=4, num_steps=50, render_mode="rgb_array")
    assert venv.render_mode == "rgb_array"
    layout = E.make_layout("PointGoal2", 4)
    for lay in venv.get_attr("layout"):
        np.testing.assert_array_equal(lay.hazards, layout.hazards)
    assert venv.get_attr("config")[0] == ref.get_attr("config")[0]
    assert venv.get_attr("layout_seed", indices=1) == [4]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    ref.seed(3)
    ref.reset()
    venv.reset()
    for name in ("robot_xy", "goal_xy", "robot_yaw"):
        np.testing.assert_array_equal(venv.get_attr(name), ref.get_attr(name))
    # hand placement through env_method, then the same steps
    for v in (ref, venv):
        v.env_method("set_robot_pose", (0.5, -0.5), 1.0, indices=[0])
        v.env_method("set_goal", (-1.0, 1.0), indices=1)
    np.testing.assert_array_equal(venv.get_attr("robot_xy"), ref.get_attr("robot_xy"))
    a = np.array([[0.5, 0.1], [1.0, -1.0]], dtype=np.float32)
    for _ in range(3):
        r1, r2 = ref.step(a), venv.step(a)
        for k in range(3):
            np.testing.assert_array_equal(r1[k], r2[k])
        _assert_same_infos(r1[3], r2[3], "after placement")
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].shape == (256, 256, 3) and frames[0].dtype == np.uint8
    np.testing.assert_array_equal(frames[0], ref.get_images()[0])
    tiled = venv.render()
    assert tiled.shape == (512, 256, 3) or tiled.shape == (256, 512, 3)
    venv.set_attr("note", 7, indices=[1])
    assert venv.get_attr("note", indices=[1]) == [7]
    with pytest.raises(AttributeError):
        venv.get_attr("note", indices=[0])
    assert isinstance(venv.get_attr("data")[0], type(ref.get_attr("data")[0]))
    venv.close()


def test_seed_none_draws_fresh_seeds_and_unseeded_robots_differ():
    venv = E.make_vec_env("PointGoal1", 3, seed=None)
    obs = venv.reset()
    assert not np.array_equal(obs[0], obs[1])
    seeds = venv.seed()
    assert len(seeds) == 3 and seeds[1] == seeds[0] + 1


@pytest.mark.parametrize("compiled", PATHS)
def test_pickled_vec_env_continues_identically(compiled):
    venv = E.make_vec_env("PointGoal1", 3, seed=2, num_steps=40, compiled=compiled)
    venv.reset()
    rng = np.random.default_rng(1)
    for _ in range(25):
        venv.step(rng.uniform(-1, 1, (3, 2)))
    copy = pickle.loads(pickle.dumps(venv))
    for t in range(60):  # past an auto-reset: the robots' RNGs travelled too
        a = rng.uniform(-1, 1, (3, 2))
        r1, r2 = venv.step(a), copy.step(a)
        for k in range(3):
            np.testing.assert_array_equal(r1[k], r2[k])
        _assert_same_infos(r1[3], r2[3], t)


# ---------------------------------------------------------------------------- bad input
def test_bad_inputs_name_the_field_and_the_fix():
    for n in (0, -2, 1.5, True, "4"):
        with pytest.raises(ValueError, match="n_envs must be an integer >= 1"):
            E.make_vec_env("PointGoal1", n)
    for s in (1.5, "0", None, -1):
        with pytest.raises(ValueError, match="layout_seed must be an integer >= 0"):
            E.make_vec_env("PointGoal1", 2, layout_seed=s)
    with pytest.raises(ValueError, match="unknown EnvConfig field"):
        E.make_vec_env("PointGoal1", 2, hazard_num=3)
    venv = E.make_vec_env("PointGoal1", 2, seed=0)
    with pytest.raises(RuntimeError, match="call reset"):
        venv.step(np.zeros((2, 2)))
    venv.reset()
    for bad in (np.zeros(2), np.zeros((2, 3)), np.zeros((3, 2)), np.zeros((2, 2, 1))):
        with pytest.raises(ValueError, match=r"actions must have shape \(n_envs, 2\) = \(2, 2\)"):
            venv.step(bad)
    with pytest.raises(ValueError, match="actions must be a numeric array"):
        venv.step([["a", "b"], ["c", "d"]])


@pytest.mark.parametrize("compiled", PATHS)
def test_nan_actions_never_reach_mujoco(compiled):
    venv = E.make_vec_env("PointGoal1", 3, seed=0, compiled=compiled)
    twin = E.make_vec_env("PointGoal1", 3, seed=0, compiled=compiled)
    venv.reset()
    twin.reset()
    ok = np.full((3, 2), 0.3)
    venv.step(ok)
    twin.step(ok)
    before = [(d.time, d.qpos.copy(), d.ctrl.copy()) for d in venv.datas]
    for bad in (np.nan, np.inf, -np.inf):
        a = ok.copy()
        a[2, 1] = bad
        with pytest.raises(ValueError, match=r"actions must be finite: rows \[2\]"):
            venv.step(a)
    for (t, q, c), d in zip(before, venv.datas):  # no robot moved, none got a control
        assert d.time == t and np.array_equal(d.qpos, q) and np.array_equal(d.ctrl, c)
    for _ in range(5):  # and the env goes on as one that never saw the NaN
        r1, r2 = venv.step(ok), twin.step(ok)
        for k in range(3):
            np.testing.assert_array_equal(r1[k], r2[k])


# ---------------------------------------------------------------------------- what runs on it
def test_penalty_vec_wrapper_on_the_batched_env_matches_the_dummy_path():
    from clsafe.penalty import VecNeighbourhoodPenalty
    from clsafe.support import Formula

    formula = Formula.cnf(np.array([[1.0, 0.0, 0.2]]), ((0,),))  # safe where x <= 0.2
    a = VecNeighbourhoodPenalty(_dummy("PointGoal2", 2, 1, num_steps=80), formula, 0.05, P="adaptive")
    b = VecNeighbourhoodPenalty(E.make_vec_env("PointGoal2", 2, layout_seed=1, num_steps=80), formula, 0.05,
                                P="adaptive")
    assert (b.reward_goal, b.reward_distance) == (1.0, 1.0)  # read through get_attr("config")
    a.seed(7)
    b.seed(7)
    np.testing.assert_array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(7)
    penalised = 0
    for t in range(200):
        act = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        r1, r2 = a.step(act), b.step(act)
        for k in range(3):
            np.testing.assert_array_equal(r1[k], r2[k])
        _assert_same_infos(r1[3], r2[3], t)
        penalised += sum(i["penalty"] > 0 for i in r1[3])
    assert a.coefficient.history == b.coefficient.history
    assert penalised > 0


def _train(venv, total=600):
    from clsafe.agents import PPOLagrangian

    th.set_num_threads(1)
    model = PPOLagrangian("MlpPolicy", venv, n_steps=100, batch_size=100, n_epochs=2, seed=0, cost_limit=1.0,
                          policy_kwargs=dict(net_arch=[16]))
    model.learn(total)
    return model


@pytest.mark.timeout(120)
def test_training_on_the_batched_env_is_bit_identical_to_the_dummy_path():
    a = _train(DummyVecEnv([lambda: E.make_env("PointGoal1", layout_seed=0, num_steps=150) for _ in range(2)]))
    b = _train(E.make_vec_env("PointGoal1", 2, layout_seed=0, num_steps=150))
    np.testing.assert_equal(a.epoch_metrics, b.epoch_metrics)
    for k, v in a.policy.state_dict().items():
        assert th.equal(v, b.policy.state_dict()[k]), k
    assert a.lam == b.lam


@pytest.mark.timeout(120)
def test_checkpoints_resume_on_the_batched_env(tmp_path):
    from clsafe.agents import PPOLagrangian
    from clsafe.checkpoint import latest_checkpoint, resume_or_start
    from clsafe.penalty import AdaptivePenalty, VecNeighbourhoodPenalty
    from clsafe.support import Formula

    def build():
        th.manual_seed(0)
        venv = E.make_vec_env("PointGoal1", 2, seed=0, layout_seed=0, num_steps=150)
        f = Formula.cnf(np.array([[1.0, 0.0, 0.5]]), ((0,),))  # safe where x <= 0.5
        venv = VecNeighbourhoodPenalty(venv, f, 0.02, P=AdaptivePenalty(P_init=0.1))
        return PPOLagrangian("MlpPolicy", venv, n_steps=100, batch_size=100, n_epochs=2, seed=0, cost_limit=1.0,
                             policy_kwargs=dict(net_arch=[16]))

    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 900:
                raise KeyboardInterrupt
            return True

    th.set_num_threads(1)
    full = resume_or_start(tmp_path / "full", build, 1400, every_epochs=2, verbose=False)
    with pytest.raises(KeyboardInterrupt):
        resume_or_start(tmp_path / "cut", build, 1400, every_epochs=2, callback=Stop(), verbose=False)
    cp = latest_checkpoint(tmp_path / "cut")
    assert cp is not None and cp.num_timesteps == 800 and cp.env_stored  # the pickled batched env, RNGs included
    resumed = resume_or_start(tmp_path / "cut", build, 1400, every_epochs=2, verbose=False)
    np.testing.assert_equal(full.epoch_metrics, resumed.epoch_metrics)
    for k, v in full.policy.state_dict().items():
        assert th.equal(v, resumed.policy.state_dict()[k]), k
    assert full.get_env().coefficient.history == resumed.get_env().coefficient.history
    assert isinstance(resumed.get_env().venv, PointGoalVecEnv)
