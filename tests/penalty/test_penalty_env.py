"""The neighbourhood penalty on the real Point-Goal env (clsafe.envs, thesis §4.1 and §4.3)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from clsafe.envs import make_env, make_layout
from clsafe.penalty import NeighbourhoodPenalty, VecNeighbourhoodPenalty, neighbourhood_penalty

D_S = 0.05  # larger than a real step distance, so a short random walk meets the hazards' neighbourhoods


def _actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 2)).astype(np.float32)


def test_wrapper_on_point_goal_subtracts_p_and_keeps_cost():
    layout = make_layout("PointGoal1", layout_seed=0)
    formula = layout.is_safe  # the ground truth chi* as the formula: (N, 2) -> bool
    plain = make_env("PointGoal1", layout_seed=0)
    wrapped = NeighbourhoodPenalty(make_env("PointGoal1", layout_seed=0), formula, D_S)
    assert (wrapped.reward_goal, wrapped.reward_distance) == (1.0, 1.0)  # read from env.unwrapped.config
    penalised = 0
    for ep in range(3):
        # start next to a hazard (reset option robot_xy), so the neighbourhood meets it
        start = layout.hazards[ep] + np.array([layout.hazards_size + 0.06, 0.0])
        plain.reset(seed=ep, options={"robot_xy": start})
        wrapped.reset(seed=ep, options={"robot_xy": start})
        for a in _actions(150, seed=ep):
            _, r0, te0, tr0, i0 = plain.step(a)
            _, r1, te1, tr1, i1 = wrapped.step(a)
            np.testing.assert_array_equal(i1["robot_xy"], i0["robot_xy"])
            assert i1["cost"] == i0["cost"]
            p = neighbourhood_penalty(formula, i0["robot_xy"], D_S, 0.1)
            assert i1["penalty"] == pytest.approx(p, abs=1e-15)
            assert r1 == pytest.approx(r0 - p, abs=1e-12)
            penalised += p > 0
    assert penalised > 0


def test_rule_uses_the_env_config():
    env = gym.make("clsafe/PointGoal1-v0", layout_seed=0, reward_goal=0.5)
    with pytest.raises(ValueError, match=r"reward_goal = 0.5"):
        NeighbourhoodPenalty(env, make_layout("PointGoal1", 0).is_safe, D_S, P=0.6)
    NeighbourhoodPenalty(env, make_layout("PointGoal1", 0).is_safe, D_S, P=0.4)


def _lockstep(a, b, steps: int, seed: int):
    """Seed and reset two 2-env VecEnvs, then yield both ``step`` results for the same random actions."""
    a.seed(seed)
    b.seed(seed)
    np.testing.assert_array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        act = rng.uniform(-1, 1, size=(2, 2)).astype(np.float32)
        yield a.step(act), b.step(act)


def _pointgoal2_pair(**wrapper_kwargs):
    """Two gymnasium-wrapped PointGoal2 envs in a DummyVecEnv, and the raw pair for the VecEnv wrapper."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    formula = make_layout("PointGoal2", layout_seed=1).is_safe
    make = lambda: make_env("PointGoal2", layout_seed=1)  # noqa: E731
    a = DummyVecEnv([lambda: NeighbourhoodPenalty(make(), formula, D_S, **wrapper_kwargs) for _ in range(2)])
    return a, DummyVecEnv([make, make]), formula


def test_vec_and_gym_wrappers_agree_on_point_goal():
    a, raw, formula = _pointgoal2_pair(P="adaptive")
    b = VecNeighbourhoodPenalty(raw, formula, D_S, P="adaptive")
    for (o1, r1, d1, i1), (o2, r2, d2, i2) in _lockstep(a, b, 120, seed=7):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-7)
        for x, y in zip(i1, i2):
            assert x["penalty"] == y["penalty"] and x["cost"] == y["cost"]


