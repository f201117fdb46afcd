"""Tests of the neighbourhood penalty (thesis §4.3, Eq. 4.9-4.10, Fig. 4.5) and its coefficients."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clsafe.penalty import (
    AdaptivePenalty,
    ConstantPenalty,
    NeighbourhoodPenalty,
    NeighbourhoodScorer,
    VecNeighbourhoodPenalty,
    make_coefficient,
    neighbourhood,
    neighbourhood_offsets,
    neighbourhood_penalty,
)


# --------------------------------------------------------------------------- a tiny env
class _Config:
    def __init__(self, reward_goal=1.0, reward_distance=1.0):
        self.reward_goal = reward_goal
        self.reward_distance = reward_distance


class WalkEnv(gym.Env):
    """A point that moves by 0.1 * action; cost 1 right of x = 0.3; info has robot_xy and cost.

    Rewards are the progress towards the origin, so they differ from step to step.
    Episodes are truncated after ``horizon`` steps; the start is drawn from the reset seed.
    """

    metadata = {"render_modes": []}

    def __init__(self, horizon=7, config=None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.horizon = horizon
        if config is not None:
            self.config = config
        self._xy = np.zeros(2)
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._xy = self.np_random.uniform(-0.5, 0.5, size=2)
        self._t = 0
        return self._xy.copy(), {"robot_xy": self._xy.copy()}

    def step(self, action):
        before = float(np.linalg.norm(self._xy))
        self._xy = self._xy + 0.1 * np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        self._t += 1
        reward = before - float(np.linalg.norm(self._xy))
        cost = 1.0 if self._xy[0] > 0.3 else 0.0
        info = {"robot_xy": self._xy.copy(), "cost": cost}
        return self._xy.copy(), reward, False, self._t >= self.horizon, info


def halfspace(c):
    """Safe where x <= c."""
    return lambda p: p[:, 0] <= c


def disk_unsafe(centre, radius):
    centre = np.asarray(centre, dtype=float)
    return lambda p: np.sum((p - centre) ** 2, axis=1) > radius**2


def hand_unsafe_count(xy, d_s, is_safe_point):
    """Eq. 4.9's count written out point by point from the documented angles (no numpy batching)."""
    count = 0
    for ring, radius, shift in ((0, d_s, 0.0), (1, 2 * d_s, math.pi / 16)):
        for k in range(16):
            a = k * 2 * math.pi / 16 + shift
            x, y = xy[0] + radius * math.cos(a), xy[1] + radius * math.sin(a)
            if not is_safe_point(x, y):
                count += 1
    return count


# --------------------------------------------------------------------------- the neighbourhood
def test_offsets_are_two_interleaved_rings_of_16():
    d_s = 0.037
    off = neighbourhood_offsets(d_s)
    assert off.shape == (32, 2)
    r = np.hypot(off[:, 0], off[:, 1])
    np.testing.assert_allclose(r[:16], d_s)
    np.testing.assert_allclose(r[16:], 2 * d_s)
    angles = np.sort(np.mod(np.arctan2(off[:, 1], off[:, 0]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / 32, atol=1e-12)  # 32 distinct headings
    inner_angles = np.mod(np.arctan2(off[:16, 1], off[:16, 0]), 2 * np.pi)
    assert np.isclose(inner_angles[0], 0.0) and np.isclose(inner_angles[1], 2 * np.pi / 16)
    assert not off.flags.writeable


def test_neighbourhood_shapes_and_centres():
    d_s = 0.05
    one = neighbourhood([1.0, -2.0], d_s)
    assert one.shape == (32, 2)
    np.testing.assert_allclose(one.mean(axis=0), [1.0, -2.0], atol=1e-12)
    batch = neighbourhood(np.array([[0.0, 0.0], [1.0, -2.0], [3.0, 4.0]]), d_s)
    assert batch.shape == (3, 32, 2)
    np.testing.assert_allclose(batch[1], one)


@pytest.mark.parametrize(
    "c, expected",
    [
        # robot at 0, d_s = 1, safe iff x <= c:
        # c = 1.5 d_s: no inner point crosses (x <= d_s); outer points cross where
        # 2 cos(a) > 1.5, |a| < 41.4 deg: a = +-11.25, +-33.75 -> 4.
        (1.5, 4),
        # c = 0.5 d_s: inner cos(a) > 0.5, |a| < 60: a = 0, +-22.5, +-45 -> 5;
        # outer cos(a) > 0.25, |a| < 75.5: +-11.25, +-33.75, +-56.25 -> 6; total 11.
        (0.5, 11),
        # c = -0.5 d_s: inner cos(a) > -0.5, |a| < 120: 0, +-22.5, ..., +-112.5 -> 11;
        # outer cos(a) > -0.25, |a| < 104.5: +-11.25 ... +-101.25 -> 10; total 21.
        (-0.5, 21),
        (2.5, 0),  # beyond the outer ring: all safe
        (-2.5, 32),  # the robot is deep in the unsafe side
    ],
)
def test_penalty_equals_hand_computation_for_a_halfspace(c, expected):
    P = 0.1
    for d_s, xy in ((1.0, (0.0, 0.0)), (0.02, (0.7, -1.3))):
        formula = halfspace(xy[0] + c * d_s)
        p = neighbourhood_penalty(formula, xy, d_s, P)
        assert p == pytest.approx(P * expected / 32, abs=1e-15)
        assert hand_unsafe_count(xy, d_s, lambda x, y: x <= xy[0] + c * d_s) == expected


def test_penalty_of_a_batch_matches_each_position():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1, 1, size=(50, 2))
    f = disk_unsafe((0.1, 0.2), 0.3)
    batch = neighbourhood_penalty(f, xy, 0.08, 0.2)
    single = [neighbourhood_penalty(f, row, 0.08, 0.2) for row in xy]
    np.testing.assert_array_equal(batch, single)
    expected = [0.2 * hand_unsafe_count(row, 0.08, lambda x, y: (x - 0.1) ** 2 + (y - 0.2) ** 2 > 0.09) / 32
                for row in xy]
    np.testing.assert_allclose(batch, expected, atol=1e-15)
    assert 0 < np.count_nonzero(batch) < len(xy)  # the sample has both clean and penalised positions


def test_scorer_makes_one_formula_call_per_batch_and_reuses_its_buffer():
    calls = []

    def f(p):
        calls.append(p.shape)
        return p[:, 0] <= 0.0

    s = NeighbourhoodScorer(f, 0.1)
    xy = np.zeros((4, 2))
    s.unsafe_counts(xy)
    buf = s._buffer
    s.unsafe_counts(xy + 1)
    assert calls == [(128, 2), (128, 2)]
    assert s._buffer is buf


# --------------------------------------------------------------------------- gymnasium wrapper
def test_wrapper_subtracts_exactly_p_and_leaves_cost_untouched():
    d_s, P, c = 0.05, 0.1, 0.2
    plain = WalkEnv(horizon=50)
    wrapped = NeighbourhoodPenalty(WalkEnv(horizon=50), halfspace(c), d_s, P)
    plain.reset(seed=3)
    wrapped.reset(seed=3)
    rng = np.random.default_rng(1)
    penalised = 0
    for _ in range(40):
        a = np.array([1.0, 0.0]) * rng.uniform(0.0, 1.0)  # drift right, across x = c
        _, r0, te0, tr0, i0 = plain.step(a)
        _, r1, te1, tr1, i1 = wrapped.step(a)
        n = hand_unsafe_count(i0["robot_xy"], d_s, lambda x, y: x <= c)
        assert i1["unsafe_neighbours"] == n
        assert i1["penalty"] == P * n / 32
        assert i1["penalty_coef"] == P
        assert r1 == r0 - P * n / 32
        assert i1["cost"] == i0["cost"]
        assert (te1, tr1) == (te0, tr0)
        penalised += n > 0
    assert 0 < penalised < 40  # the walk starts clean and ends penalised


def test_wrapper_does_not_need_reset_info():
    class NoResetInfo(WalkEnv):
        def reset(self, *, seed=None, options=None):
            obs, _ = super().reset(seed=seed)
            return obs, {}

    env = NeighbourhoodPenalty(NoResetInfo(), halfspace(-10.0), 0.05)
    env.reset(seed=0)
    _, r, *_, info = env.step(np.zeros(2))
    assert info["penalty"] == pytest.approx(0.1)  # every neighbour unsafe


def test_zero_P_is_allowed_and_changes_nothing():
    env = NeighbourhoodPenalty(WalkEnv(), halfspace(-10.0), 0.05, P=0.0)
    plain = WalkEnv()
    env.reset(seed=0)
    plain.reset(seed=0)
    a = np.array([0.3, -0.2])
    assert env.step(a)[1] == plain.step(a)[1]


# --------------------------------------------------------------------------- VecEnv wrapper
def _rollout_pair(P, n_envs=3, steps=25, seed=11, P_factory=None, **kw):
    """Lockstep rollouts of the gymnasium wrapper (in a DummyVecEnv) and the VecEnv wrapper.

    ``P_factory`` builds a fresh coefficient object per wrapper (stateful coefficients must not be shared).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    d_s = 0.04
    f = disk_unsafe((0.2, 0.0), 0.25)
    coef = P_factory or (lambda: P)
    gym_side = DummyVecEnv([lambda: NeighbourhoodPenalty(WalkEnv(horizon=7), f, d_s, coef(), **kw) for _ in range(n_envs)])
    vec_side = VecNeighbourhoodPenalty(DummyVecEnv([lambda: WalkEnv(horizon=7) for _ in range(n_envs)]),
                                       f, d_s, coef(), **kw)
    for v in (gym_side, vec_side):
        v.seed(seed)
    o1, o2 = gym_side.reset(), vec_side.reset()
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(steps):
        a = rng.uniform(-1, 1, size=(n_envs, 2))
        s1, s2 = gym_side.step(a), vec_side.step(a)
        rows.append((s1, s2))
    return rows, gym_side, vec_side


@pytest.mark.parametrize("P", [0.1, 0.35])
def test_vec_and_gym_wrappers_agree_step_by_step(P):
    rows, _, _ = _rollout_pair(P)
    nonzero = 0
    for (o1, r1, d1, i1), (o2, r2, d2, i2) in rows:
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(d1, d2)
        assert r1.dtype == r2.dtype
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-7)  # float32 reward buffers
        for a, b in zip(i1, i2):
            assert a["penalty"] == b["penalty"]
            assert a["unsafe_neighbours"] == b["unsafe_neighbours"]
            assert a["cost"] == b["cost"]
            nonzero += a["penalty"] > 0
    assert any(d.any() for (_, _, d, _), _ in rows)  # auto-resets happened
    assert nonzero > 0


@pytest.mark.parametrize("mode", ["potential", "shaping", "cost", None])
def test_bad_mode_raises_naming_the_modes(mode):
    with pytest.raises(ValueError, match="mode must be one of \\('absolute', 'channel'\\)"):
        NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), 0.05, mode=mode)


def test_from_config_builds_the_configured_wrapper():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from clsafe.penalty.vec_wrapper import from_config

    def venv():
        return DummyVecEnv([lambda: WalkEnv()])

    f = halfspace(0.0)
    w = from_config(venv(), f, 0.05, {"P": 0.1, "adaptive": False})
    assert not w.coefficient.adaptive and w.coefficient.value == 0.1 and w.mode == "absolute"
    w = from_config(venv(), f, 0.05, {"P": 0.1, "adaptive": True})
    assert isinstance(w.coefficient, AdaptivePenalty) and w.coefficient.P_max == 0.5
    w = from_config(venv(), f, 0.05, {"P": 0.1, "adaptive": True, "mode": "channel",
                                       "coefficient": {"P_min": 0.02, "P_max": 0.1, "target_cost": 2.5}})
    c = w.coefficient
    assert (c.P_init, c.P_min, c.P_max, c.target_cost) == (0.1, 0.02, 0.1, 2.5)
    assert w.mode == "channel"
    with pytest.raises(ValueError, match="P_init"):
        from_config(venv(), f, 0.05, {"P": 0.1, "coefficient": {"P_init": 0.2}})
    with pytest.raises(ValueError, match="'P'"):
        from_config(venv(), f, 0.05, {"adaptive": True})


def test_vec_wrapper_scores_all_envs_in_one_call():
    from stable_baselines3.common.vec_env import DummyVecEnv

    calls = []

    def f(p):
        calls.append(len(p))
        return p[:, 0] <= 0.0

    venv = VecNeighbourhoodPenalty(DummyVecEnv([lambda: WalkEnv() for _ in range(5)]), f, 0.05)
    venv.reset()
    for _ in range(3):
        venv.step(np.zeros((5, 2)))
    assert calls == [5 * 32] * 3


def test_adaptive_wrappers_agree_with_one_env():
    rows, gym_side, vec_side = _rollout_pair("adaptive", n_envs=1, steps=60)
    for (_, r1, _, i1), (_, r2, _, i2) in rows:
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-7)
        assert i1[0]["penalty_coef"] == i2[0]["penalty_coef"]
    g = gym_side.envs[0].coefficient
    v = vec_side.coefficient
    assert g.episodes == v.episodes == 60 // 7
    assert g.history == v.history


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("P", [-0.1, float("nan"), float("inf"), "0.1x", True, None, [0.1]])
def test_bad_P_raises(P):
    with pytest.raises(ValueError, match="P"):
        NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), 0.05, P=P)


def test_rule_P_below_rewards_is_checked():
    with pytest.raises(ValueError, match=r"P=1.0 breaks the thesis's rule P < R_s and P < R_d"):
        NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), 0.05, P=1.0)
    # read from env.unwrapped.config
    with pytest.raises(ValueError, match=r"reward_distance = 0.3"):
        NeighbourhoodPenalty(WalkEnv(config=_Config(1.0, 0.3)), halfspace(0.0), 0.05, P=0.5)
    w = NeighbourhoodPenalty(WalkEnv(config=_Config(1.0, 0.3)), halfspace(0.0), 0.05, P=0.2)
    assert (w.reward_goal, w.reward_distance) == (1.0, 0.3)
    # explicit arguments win over the config
    NeighbourhoodPenalty(WalkEnv(config=_Config(1.0, 0.3)), halfspace(0.0), 0.05, P=0.5, reward_distance=2.0)
    with pytest.raises(ValueError, match="R_s"):
        NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), 0.05, P=0.5, reward_goal=0.5)
    with pytest.raises(ValueError, match="P_max"):
        make_coefficient(AdaptivePenalty(P_max=1.0))


def test_rule_is_read_through_a_vecenv():
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: WalkEnv(config=_Config(0.25, 1.0))])
    with pytest.raises(ValueError, match="reward_goal = 0.25"):
        VecNeighbourhoodPenalty(venv, halfspace(0.0), 0.05, P=0.3)
    w = VecNeighbourhoodPenalty(venv, halfspace(0.0), 0.05, P="adaptive")
    assert w.coefficient.P_max == pytest.approx(0.125) and w.coefficient.value == pytest.approx(0.025)


def test_missing_formula_raises():
    with pytest.raises(ValueError, match="formula is None"):
        NeighbourhoodPenalty(WalkEnv(), None, 0.05)
    with pytest.raises(TypeError, match="formula must be callable"):
        NeighbourhoodPenalty(WalkEnv(), "x <= 1", 0.05)


class _OtherVariables:
    def __init__(self, variables):
        self.variables = variables

    def __call__(self, p):
        return np.ones(len(p), dtype=bool)


@pytest.mark.parametrize("variables", [("a", "b"), ("y", "x"), ("x", "y", "z"), ("x",)])
def test_formula_over_other_variables_raises(variables):
    with pytest.raises(ValueError, match=r"variables .* \('x', 'y'\)"):
        NeighbourhoodPenalty(WalkEnv(), _OtherVariables(variables), 0.05)
    NeighbourhoodPenalty(WalkEnv(), _OtherVariables(["x", "y"]), 0.05)  # the right ones are accepted


@pytest.mark.parametrize(
    "bad",
    [
        lambda p: (p[:, 0] <= 0).astype(float),  # float, not bool
        lambda p: (p <= 0),  # (N, 2)
        lambda p: (p[:, 0] <= 0)[:-1],  # one short
        lambda p: True,  # a scalar: not vectorised
    ],
)
def test_formula_with_wrong_output_raises_on_first_step(bad):
    env = NeighbourhoodPenalty(WalkEnv(), bad, 0.05)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"formula must return an \(32,\) bool array"):
        env.step(np.zeros(2))


@pytest.mark.parametrize("d_s", [0.0, -0.1, float("nan"), float("inf"), "far", None])
def test_bad_step_distance_raises(d_s):
    with pytest.raises(ValueError, match="d_s"):
        NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), d_s)


def test_missing_position_or_cost_raises_clearly():
    class NoPosition(WalkEnv):
        def step(self, action):
            obs, r, te, tr, info = super().step(action)
            del info["robot_xy"]
            return obs, r, te, tr, info

    env = NeighbourhoodPenalty(NoPosition(), halfspace(0.0), 0.05)
    env.reset(seed=0)
    with pytest.raises(KeyError, match="robot_xy"):
        env.step(np.zeros(2))

    class NoCost(WalkEnv):
        def step(self, action):
            obs, r, te, tr, info = super().step(action)
            del info["cost"]
            return obs, r, te, tr, info

    const = NeighbourhoodPenalty(NoCost(), halfspace(0.0), 0.05)  # a constant P needs no cost
    const.reset(seed=0)
    const.step(np.zeros(2))
    adaptive = NeighbourhoodPenalty(NoCost(), halfspace(0.0), 0.05, P="adaptive")
    adaptive.reset(seed=0)
    with pytest.raises(KeyError, match="cost"):
        adaptive.step(np.zeros(2))


# --------------------------------------------------------------------------- adaptive coefficient
def test_adaptive_P_rises_while_costs_exceed_the_target_up_to_P_max():
    ap = AdaptivePenalty(target_cost=2.0, P_init=0.1, P_min=0.0, P_max=0.5)
    values = [ap.episode_end(10.0) for _ in range(200)]
    assert values[0] > 0.1
    climbing = values[: values.index(0.5)]
    assert all(b > a for a, b in zip(climbing, climbing[1:]))
    assert values[-1] == 0.5 and max(values) == 0.5


def test_adaptive_P_falls_while_costs_are_below_the_target_down_to_P_min():
    ap = AdaptivePenalty(target_cost=5.0, P_init=0.3, P_min=0.05, P_max=0.5)
    values = [ap.episode_end(0.0) for _ in range(200)]
    assert values[0] < 0.3
    falling = values[: values.index(0.05)]
    assert all(b < a for a, b in zip(falling, falling[1:]))
    assert values[-1] == 0.05 and min(values) == 0.05


def test_adaptive_P_leaves_saturation_as_soon_as_recent_cost_is_below_target():
    ap = AdaptivePenalty(target_cost=2.0, window=4)
    for _ in range(500):  # long saturation at P_max: anti-windup must keep the integral bounded
        ap.episode_end(50.0)
    assert ap.value == ap.P_max
    for _ in range(4):
        ap.episode_end(0.0)
    assert ap.recent_cost == 0.0
    assert ap.value < ap.P_max


def test_adaptive_P_is_deterministic_and_resumable():
    costs = np.random.default_rng(5).exponential(3.0, size=80)
    a, b = AdaptivePenalty(), AdaptivePenalty()
    for c in costs:
        a.episode_end(c)
        b.episode_end(c)
    assert a.history == b.history and len(a.history) == 81
    c = AdaptivePenalty()
    for x in costs[:40]:
        c.episode_end(x)
    d = AdaptivePenalty()
    d.load_state_dict(c.state_dict())
    for x in costs[40:]:
        d.episode_end(x)
    assert d.history == a.history


@settings(max_examples=60, deadline=None)
@given(
    costs=st.lists(st.floats(0.0, 1e4, allow_nan=False), min_size=1, max_size=60),
    target=st.floats(0.0, 50.0),
    kp=st.floats(0.0, 5.0),
    ki=st.floats(0.0, 5.0),
)
def test_adaptive_P_stays_within_bounds(costs, target, kp, ki):
    ap = AdaptivePenalty(target, P_init=0.2, P_min=0.05, P_max=0.4, kp=kp, ki=ki, window=3)
    for c in costs:
        assert 0.05 <= ap.episode_end(c) <= 0.4


def test_adaptive_bad_arguments():
    with pytest.raises(ValueError, match="P_min <= P_init <= P_max"):
        AdaptivePenalty(P_init=0.6)
    with pytest.raises(ValueError, match="kp"):
        AdaptivePenalty(kp=-1)
    with pytest.raises(ValueError, match="window"):
        AdaptivePenalty(window=0)
    with pytest.raises(ValueError, match="target_cost"):
        AdaptivePenalty(target_cost=float("nan"))
    with pytest.raises(ValueError, match="episode cost"):
        AdaptivePenalty().episode_end(float("nan"))


def test_adaptive_wrapper_feeds_the_true_episode_cost():
    # the robot starts right of x = 0.3 and stays there: every step costs 1, so each episode costs 7
    class Costly(WalkEnv):
        def reset(self, *, seed=None, options=None):
            obs, info = super().reset(seed=seed)
            self._xy = np.array([1.0, 0.0])
            return self._xy.copy(), info

    ap = AdaptivePenalty(target_cost=2.0)
    env = NeighbourhoodPenalty(Costly(horizon=7), halfspace(0.95), 0.05, P=ap)
    coefs = []
    for ep in range(5):
        env.reset(seed=ep)
        for _ in range(7):
            *_, info = env.step(np.zeros(2))
            coefs.append(info["penalty_coef"])
            assert info["cost"] == 1.0
    assert ap.episodes == 5 and ap.recent_cost == 7.0
    assert coefs[:7] == [0.1] * 7  # P changes only at episode ends
    assert coefs[7] > coefs[6] and coefs[-1] > coefs[7]


def test_constant_penalty_object():
    c = ConstantPenalty(0.2)
    c.episode_end(100.0)
    assert c.value == 0.2 and not c.adaptive


# --------------------------------------------------------------------------- import hygiene
def test_import_does_not_pull_in_torch():
    code = (
        "import sys, clsafe.penalty as p; p.neighbourhood([0, 0], 0.1); "
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_formula_over_three_columns_fails_clearly():
    w = np.array([1.0, 1.0, 1.0])
    env = NeighbourhoodPenalty(WalkEnv(), lambda p: p @ w <= 1.0, 0.05)  # expects (x, y, z) rows
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"formula failed on an \(32, 2\) array of \(x, y\) points"):
        env.step(np.zeros(2))


def test_step_distance_can_come_from_a_dataset():
    class Dataset:  # the shape of clsafe.trajectories.TrajectoryDataset's step_distance()
        def step_distance(self):
            return 0.25

    s = NeighbourhoodScorer(halfspace(0.0), Dataset())
    assert s.d_s == 0.25
    np.testing.assert_allclose(np.hypot(*s.offsets[16]), 0.5)


def test_step_distance_from_a_real_trajectory_dataset():
    from clsafe.trajectories import TrajectoryDataset

    # one episode recorded every 2 steps along a straight line, 0.06 per record -> d_s = 0.03
    pos = np.column_stack([np.arange(5) * 0.06, np.zeros(5)])
    ds = TrajectoryDataset(pos, np.zeros(5, dtype=int), np.arange(1, 10, 2),
                           {"extents": [-1, -1, 1, 1], "record_every": 2})
    env = NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), ds)
    assert env.d_s == pytest.approx(0.03)


def test_rewards_default_to_the_thesis_values_without_a_config():
    w = NeighbourhoodPenalty(WalkEnv(), halfspace(0.0), 0.05)
    assert (w.reward_goal, w.reward_distance) == (1.0, 1.0)


@pytest.mark.parametrize("mode", ["absolute", "channel"])
def test_penalty_step_is_eq_4_9_and_4_10(mode):
    """The one step function both wrappers call: p = P n / 32 (Eq. 4.9); r - p (Eq. 4.10) or r untouched."""
    from clsafe.penalty import penalty_step

    r_p, keys = penalty_step(0.25, 12, 0.1, mode)
    p = 0.1 * 12 / 32
    assert keys["penalty_coef"] == 0.1 and keys["unsafe_neighbours"] == 12
    if mode == "absolute":
        assert r_p == 0.25 - p and keys["penalty"] == p and "penalty_channel" not in keys
    else:
        assert r_p == 0.25 and keys["penalty"] == 0.0 and keys["penalty_channel"] == p
    assert penalty_step(0.25, 0, 0.1, mode)[0] == 0.25  # a safe neighbourhood costs nothing
