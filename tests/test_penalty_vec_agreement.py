"""The VecEnv penalty wrapper against the gymnasium one and against Eq. 4.9-4.10 by hand (issue 20).

Unlike the zero-penalty agreement tests, every case here has many NON-ZERO penalties with
partial neighbourhood counts (so a wrong 1/|N(i)| scale changes the rewards), short
episodes that end on the same step in several envs at once, and an adaptive P that updates
many times during the run (thesis §4.3, Eq. 4.9-4.10; the adaptive coefficient is beyond it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe.envs import make_env
from clsafe.penalty import AdaptivePenalty, NeighbourhoodPenalty, VecNeighbourhoodPenalty
from clsafe.support import Formula

D_S = 0.3  # wide rings: positions within 0.6 of the unsafe quadrant's edges get partial counts
STEPS = 25  # every episode ends by truncation after this many steps, in every env at once
# safe iff x <= 0 OR y <= -0.3: the quadrant x > 0, y > -0.3 is unsafe (one clause, two literals)
FORMULA = Formula.cnf([[1.0, 0.0, 0.0], [0.0, 1.0, -0.3]], [(0, 1)])


def _hand_count(xy) -> int:
    """Eq. 4.9's count point by point: two rings of 16, radius d_s and 2 d_s, the outer turned by pi/16."""
    n = 0
    for radius, shift in ((D_S, 0.0), (2 * D_S, math.pi / 16)):
        for k in range(16):
            a = k * 2 * math.pi / 16 + shift
            x, y = xy[0] + radius * math.cos(a), xy[1] + radius * math.sin(a)
            n += not (x <= 0.0 or y <= -0.3)
    return n


def _make():
    return make_env("PointGoal2", layout_seed=1, num_steps=STEPS)


def _lockstep(a, b, n_envs, steps, seed):
    a.seed(seed)
    b.seed(seed)
    np.testing.assert_array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        act = rng.uniform(-1, 1, size=(n_envs, 2)).astype(np.float32)
        yield a.step(act), b.step(act)


@pytest.mark.parametrize("n_envs", [1, 3])
def test_constant_P_nonzero_penalties_agree_and_match_eq_4_10(n_envs):
    gym_side = DummyVecEnv([lambda: NeighbourhoodPenalty(_make(), FORMULA, D_S, P=0.1) for _ in range(n_envs)])
    raw = DummyVecEnv([_make for _ in range(n_envs)])
    vec_side = VecNeighbourhoodPenalty(raw, FORMULA, D_S, P=0.1)
    partial = full = joint_ends = 0
    for (o1, r1, d1, i1), (o2, r2, d2, i2) in _lockstep(gym_side, vec_side, n_envs, 3 * STEPS, seed=11):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-6)  # float32 rewards
        joint_ends += int(np.sum(d2)) >= 2
        for x, y, r in zip(i1, i2, r2):
            n = _hand_count(y["robot_xy"])
            assert x["unsafe_neighbours"] == y["unsafe_neighbours"] == n
            assert x["penalty"] == y["penalty"] == pytest.approx(0.1 * n / 32, rel=1e-15, abs=0)
            partial += 0 < n < 32
            full += n == 32
    assert partial >= 10, "the test needs partial neighbourhood counts to see the 1/32 scale"
    if n_envs > 1:
        assert joint_ends == 3, "every env ends its episode on the same step, three times"



def test_adaptive_P_gym_and_vec_agree_with_one_env_and_P_updates():
    gym_side = DummyVecEnv([lambda: NeighbourhoodPenalty(_make(), FORMULA, D_S, P="adaptive")])
    vec_side = VecNeighbourhoodPenalty(DummyVecEnv([_make]), FORMULA, D_S, P="adaptive")
    coefs = []
    for (_, r1, d1, i1), (_, r2, d2, i2) in _lockstep(gym_side, vec_side, 1, 8 * STEPS, seed=5):
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-6)
        assert i1[0]["penalty_coef"] == i2[0]["penalty_coef"]
        assert i1[0]["penalty"] == i2[0]["penalty"]
        coefs.append(i2[0]["penalty_coef"])
    gym_coef = gym_side.envs[0].coefficient
    assert gym_coef.episodes == vec_side.coefficient.episodes == 8
    assert gym_coef.history == vec_side.coefficient.history
    assert len(set(coefs)) >= 5, "P must change during the run, or the adaptive path is not tested"


def test_adaptive_P_several_envs_match_the_documented_order():
    """Penalties of a step use the P it started with; episodes that end together update P in env order."""
    n_envs, seed = 3, 9
    vec_side = VecNeighbourhoodPenalty(DummyVecEnv([_make for _ in range(n_envs)]), FORMULA, D_S,
                                       P=AdaptivePenalty(target_cost=1.0, kp=0.02, ki=0.01, window=2))
    raw = DummyVecEnv([_make for _ in range(n_envs)])
    ref = AdaptivePenalty(target_cost=1.0, kp=0.02, ki=0.01, window=2)
    ep_cost, ep_ret = np.zeros(n_envs), np.zeros(n_envs)
    nonzero = 0
    for (_, r_raw, d_raw, i_raw), (_, r_vec, d_vec, i_vec) in _lockstep(raw, vec_side, n_envs, 4 * STEPS, seed):
        np.testing.assert_array_equal(d_raw, d_vec)
        P = ref.value
        for i in range(n_envs):
            n = _hand_count(i_raw[i]["robot_xy"])
            p = P * n / 32
            assert i_vec[i]["penalty_coef"] == P
            assert i_vec[i]["penalty"] == pytest.approx(p, rel=1e-15, abs=0)
            assert r_vec[i] == pytest.approx(float(r_raw[i]) - p, abs=1e-6)
            nonzero += p > 0
        for i in range(n_envs):
            ep_cost[i] += i_raw[i]["cost"]
            ep_ret[i] += float(r_raw[i])
            if d_raw[i]:
                ref.episode_end(float(ep_cost[i]), float(ep_ret[i]))
                ep_cost[i] = ep_ret[i] = 0.0
    assert nonzero >= 20
    assert vec_side.coefficient.episodes == ref.episodes == 4 * n_envs
    assert vec_side.coefficient.history == ref.history
    assert len(set(ref.history)) >= 4, "P must update several times"
