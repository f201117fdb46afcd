"""The VecEnv penalty wrapper against the gymnasium one and against Eq. 4.9-4.10 by hand.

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
    ep_cost = np.zeros(n_envs)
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
            if d_raw[i]:
                ref.episode_end(float(ep_cost[i]))
                ep_cost[i] = 0.0
    assert nonzero >= 20
    assert vec_side.coefficient.episodes == ref.episodes == 4 * n_envs
    assert vec_side.coefficient.history == ref.history
    assert len(set(ref.history)) >= 4, "P must update several times"


class _Recording:
    """A coefficient (the wrappers' protocol) that records every episode_end(cost) it gets."""

    adaptive = True
    upper_bound = 0.1

    def __init__(self):
        self.value, self.ends = 0.1, []

    def episode_end(self, cost):
        self.ends.append(cost)


def _episode_sums(n_envs, steps, seed):
    """The true cost of every finished episode of the raw envs, in the order the wrappers see them."""
    raw = DummyVecEnv([_make for _ in range(n_envs)])
    raw.seed(seed)
    raw.reset()
    rng = np.random.default_rng(seed)
    c, out = np.zeros(n_envs), []
    for _ in range(steps):
        _, rew, done, infos = raw.step(rng.uniform(-1, 1, size=(n_envs, 2)).astype(np.float32))
        for i in range(n_envs):
            c[i] += infos[i]["cost"]
            if done[i]:
                out.append(c[i])
                c[i] = 0.0
    return out


def test_both_wrappers_report_each_episodes_true_cost_to_the_coefficient():
    n_envs, steps, seed = 2, 2 * STEPS + 5, 4
    expected = _episode_sums(n_envs, steps, seed)
    vec_coef = _Recording()
    vec = VecNeighbourhoodPenalty(DummyVecEnv([_make for _ in range(n_envs)]), FORMULA, D_S, P=vec_coef)
    gym_coefs = [_Recording() for _ in range(n_envs)]
    gym_side = DummyVecEnv([lambda c=c: NeighbourhoodPenalty(_make(), FORMULA, D_S, P=c) for c in gym_coefs])
    for _ in _lockstep(gym_side, vec, n_envs, steps, seed):
        pass
    assert len(expected) == 2 * n_envs  # every finished episode reaches the coefficient, once
    np.testing.assert_allclose(vec_coef.ends, expected, rtol=0, atol=1e-9)
    gym_ends = [e for k in range(2) for c in gym_coefs for e in c.ends[k:k + 1]]  # episode k of env 0, env 1
    np.testing.assert_allclose(gym_ends, expected, rtol=0, atol=1e-9)
    # a reset mid-episode starts the sums again, in both wrappers
    vec.reset()
    gym_side.reset()
    assert vec._episode_cost.tolist() == [0.0] * n_envs
    assert all(e._episode_cost == 0.0 for e in gym_side.envs)


@pytest.mark.parametrize("mode, key", [("channel", "penalty_channel")])
def test_channel_mode_leaves_the_reward_and_reports_the_penalty(mode, key):
    gym_side = DummyVecEnv([lambda: NeighbourhoodPenalty(_make(), FORMULA, D_S, P=0.1, mode=mode) for _ in range(2)])
    raw = DummyVecEnv([_make for _ in range(2)])
    vec = VecNeighbourhoodPenalty(DummyVecEnv([_make for _ in range(2)]), FORMULA, D_S, P=0.1, mode=mode)
    seen = 0
    for ((_, r1, _, i1), (_, r2, _, i2)), ((_, r0, _, i0), _) in zip(_lockstep(gym_side, vec, 2, 40, 6),
                                                                    _lockstep(raw, DummyVecEnv([_make, _make]), 2, 40, 6)):
        np.testing.assert_array_equal(r1, r0)
        np.testing.assert_array_equal(r2, r0)
        for a, b, c in zip(i1, i2, i0):
            p = 0.1 * _hand_count(c["robot_xy"]) / 32
            assert a[key] == b[key] == pytest.approx(p, rel=1e-15, abs=0)
            assert a["penalty"] == b["penalty"] == 0.0
            assert "cost_shaping" not in a and "cost_shaping" not in b
            seen += p > 0
    assert seen > 5


class _Renamed:
    """A Point-Goal env whose info names the position "pos" (position_key=)."""

    def __new__(cls):
        import gymnasium as gym

        class W(gym.Wrapper):
            def step(self, action):
                o, r, te, tr, info = self.env.step(action)
                info = dict(info)
                info["pos"] = info.pop("robot_xy")
                return o, r, te, tr, info

        return W(_make())


def test_position_key_names_the_info_entry():
    gym_side = DummyVecEnv([lambda: NeighbourhoodPenalty(_Renamed(), FORMULA, D_S, P=0.1, position_key="pos")])
    vec = VecNeighbourhoodPenalty(DummyVecEnv([_Renamed]), FORMULA, D_S, P=0.1, position_key="pos")
    hit = 0
    for (_, r1, _, i1), (_, r2, _, i2) in _lockstep(gym_side, vec, 1, 30, 2):
        n = _hand_count(i2[0]["pos"])
        assert i1[0]["unsafe_neighbours"] == i2[0]["unsafe_neighbours"] == n
        hit += n > 0
    assert hit > 0
    default = VecNeighbourhoodPenalty(DummyVecEnv([_Renamed]), FORMULA, D_S)
    default.reset()
    with pytest.raises(KeyError, match="no 'robot_xy'"):
        default.step(np.zeros((1, 2), np.float32))
