"""Hand-computed checks of the numbers every stage reports.

Each test compares a stage's output with the same quantity written out by hand, on inputs
chosen so that a plausible bug changes the answer:

* the env's cost (Eq. 4.2) and dense reward (Eq. 4.1) on a robot that MOVES, so a cost
  taken from the position before the step differs from the one after it;
* ``evaluate``'s EpRet / EpCost / EpLen and recorded positions on a scripted episode
  (§4.2.1, §5.2), so "the last step's reward" is not the return;
* the unsafe-class precision and recall of Eq. 5.1 / Table 5.4 on an asymmetric formula,
  so swapping its false positives and false negatives changes them.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from clsafe.agents.evaluate import evaluate
from clsafe.envs import make_env
from clsafe.support.scoring import f1_scores, score


# --------------------------------------------------------------------------- env: Eq. 4.1 and 4.2 on a moving robot
def _eq_4_2(layout, cfg, xy) -> float:
    """Eq. 4.2 written out: sum over hazards within H_s of H_c * (H_s - distance)."""
    total = 0.0
    for hx, hy in layout.hazards:
        g = math.hypot(float(hx) - float(xy[0]), float(hy) - float(xy[1]))
        if g <= cfg.hazards_size:
            total += cfg.hazards_cost * (cfg.hazards_size - g)
    return total


def _drive_through_hazard(**overrides):
    """Start just outside hazard 0, facing its centre, and drive straight at it; yield each step."""
    env = make_env("PointGoal1", layout_seed=0, **overrides)
    layout = env.layout
    h = layout.hazards[0]
    start = h + np.array([-(layout.hazards_size + 0.05), 0.0])
    goal = h + np.array([-1.4, 1.2])  # far away and behind, so no goal is met on the way
    env.reset(seed=0, options={"robot_xy": start, "robot_yaw": 0.0, "goal_xy": goal})
    before = env.robot_xy
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        yield env, before, reward, info
        before = info["robot_xy"].copy()
        if terminated or truncated:
            break


def test_cost_is_eq_4_2_of_the_position_after_the_step():
    differs = inside = 0
    for env, before, _, info in _drive_through_hazard():
        after = info["robot_xy"]
        np.testing.assert_array_equal(after, env.robot_xy)  # info reports the post-step position
        expected = _eq_4_2(env.layout, env.config, after)
        assert info["cost"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
        inside += expected > 0
        # the robot moves, so the pre-step cost is a different number on most steps inside
        differs += abs(_eq_4_2(env.layout, env.config, before) - expected) > 1e-3
    assert inside >= 5, "the drive should spend several steps inside the hazard"
    assert differs >= 5, "the test must be able to tell the pre-step cost from the post-step one"


def test_indicator_cost_follows_the_moving_robot():
    seen = set()
    for env, before, _, info in _drive_through_hazard(constrain_indicator=True):
        expected = float(_eq_4_2(env.layout, env.config, info["robot_xy"]) > 0)
        assert info["cost"] == expected
        seen.add((expected, float(_eq_4_2(env.layout, env.config, before) > 0)))
    assert (1.0, 0.0) in seen, "the step that enters the hazard must cost 1 although the robot started outside"


def test_dense_reward_is_eq_4_1_of_the_step_taken():
    total = 0.0
    for env, before, reward, info in _drive_through_hazard(reward_distance=2.0):
        g = env.goal_xy
        expected = (math.dist(before, g) - math.dist(info["robot_xy"], g)) * 2.0
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)
        total += abs(expected)
    assert total > 0.1  # the robot moved relative to the goal


def test_reset_cost_is_eq_4_2_of_the_start():
    env = make_env("PointGoal1", layout_seed=0)
    h = env.layout.hazards[1]
    start = h + np.array([0.1, 0.05])
    _, info = env.reset(seed=0, options={"robot_xy": start})
    assert info["cost"] == pytest.approx(_eq_4_2(env.layout, env.config, info["robot_xy"]), rel=1e-12)
    assert info["cost"] > 0


# --------------------------------------------------------------------------- evaluate: EpRet, EpCost, EpLen
class ScriptedEnv(gym.Env):
    """An episode of known rewards and costs: step t (1-based) of episode e has reward
    ``REWARDS[e][t-1]`` and cost ``COSTS[e][t-1]``; the robot sits at ``(e, t)``.

    Episode 0 is truncated, episode 1 terminated; later episodes repeat episode 0.
    """

    REWARDS = ([0.5, -1.0, 2.0, 0.25, -0.75, 3.0, 1.5], [1.0, 1.0, -4.0, 0.5])
    COSTS = ([0.0, 2.0, 0.0, 0.5, 0.0, 0.0, 1.25], [0.0, 0.0, 0.0, 0.0])

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._ep = -1
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._ep += 1
        self._t = 0
        return np.zeros(2), {}

    def step(self, action):
        k = self._ep % 2
        r, c = self.REWARDS[k][self._t], self.COSTS[k][self._t]
        self._t += 1
        end = self._t == len(self.REWARDS[k])
        info = {"cost": c, "robot_xy": np.array([float(self._ep), float(self._t)])}
        return np.zeros(2), r, end and k == 1, end and k == 0, info


class _Still:
    def predict(self, obs, deterministic=True):
        return np.zeros(2, dtype=np.float32), None


def test_evaluate_matches_a_hand_computed_episode():
    ev = evaluate(_Still(), ScriptedEnv(), n_episodes=3, record_every=3)
    # episode 0: 0.5 - 1 + 2 + 0.25 - 0.75 + 3 + 1.5 = 5.5, cost 2 + 0.5 + 1.25 = 3.75, 7 steps
    # episode 1: 1 + 1 - 4 + 0.5 = -1.5, cost 0, 4 steps (terminated); episode 2 repeats episode 0
    np.testing.assert_array_equal(ev.ep_ret, [5.5, -1.5, 5.5])
    np.testing.assert_array_equal(ev.ep_cost, [3.75, 0.0, 3.75])
    np.testing.assert_array_equal(ev.ep_len, [7, 4, 7])
    assert ev.ep_len.dtype.kind == "i"
    s = ev.summary()
    assert s["AverageEpRet"] == pytest.approx(9.5 / 3)
    assert s["AverageEpCost"] == pytest.approx(7.5 / 3)
    assert s["PercentageSafe"] == pytest.approx(100.0 / 3)
    assert s["AverageEpLen"] == pytest.approx(6.0)
    assert s["Episodes"] == 3
    # positions after steps 3, 6 of episode 0, step 3 of episode 1, steps 3, 6 of episode 2
    np.testing.assert_array_equal(ev.positions, [[0, 3], [0, 6], [1, 3], [2, 3], [2, 6]])
    np.testing.assert_array_equal(ev.position_episode, [0, 0, 1, 2, 2])
    np.testing.assert_array_equal(ev.position_step, [3, 6, 3, 3, 6])
    np.testing.assert_array_equal(ev.position_ep_cost, [3.75, 3.75, 0.0, 3.75, 3.75])


def test_evaluate_max_episode_steps_cuts_the_sums():
    ev = evaluate(_Still(), ScriptedEnv(), n_episodes=2, record_every=2, max_episode_steps=3)
    np.testing.assert_array_equal(ev.ep_ret, [1.5, -2.0])  # 0.5 - 1 + 2 and 1 + 1 - 4
    np.testing.assert_array_equal(ev.ep_cost, [2.0, 0.0])
    np.testing.assert_array_equal(ev.ep_len, [3, 3])
    np.testing.assert_array_equal(ev.position_step, [2, 2])


# --------------------------------------------------------------------------- scoring: Eq. 5.1 on an asymmetric formula
def test_f1_scores_on_hand_counted_confusion():
    # 10 points: 6 truly safe, 4 truly unsafe.
    true = np.array([1, 1, 1, 1, 1, 1, 0, 0, 0, 0], dtype=bool)
    pred = np.array([1, 1, 1, 1, 0, 0, 1, 0, 0, 0], dtype=bool)
    # safe class: TP 4, FP 1 (unsafe called safe), FN 2 (safe called unsafe)
    # unsafe class: TP 3, FP 2 (safe called unsafe), FN 1 (unsafe called safe)
    out = f1_scores(pred, true)
    assert out["counts"] == {"tp_pos": 4, "tp_neg": 3, "false_safe": 1, "false_unsafe": 2, "n": 10, "n_unsafe": 4}
    assert out["precision_pos"] == pytest.approx(4 / 5)
    assert out["recall_pos"] == pytest.approx(4 / 6)
    assert out["precision_neg"] == pytest.approx(3 / 5)
    assert out["recall_neg"] == pytest.approx(3 / 4)
    f1_pos = 2 * (4 / 5) * (4 / 6) / (4 / 5 + 4 / 6)
    f1_neg = 2 * (3 / 5) * (3 / 4) / (3 / 5 + 3 / 4)
    assert out["f1_pos"] == pytest.approx(f1_pos)
    assert out["f1_neg"] == pytest.approx(f1_neg)
    assert out["f1"] == pytest.approx((f1_pos + f1_neg) / 2)


def test_f1_scores_empty_classes_are_zero_not_nan():
    true = np.array([True, True, True])
    out = f1_scores(np.array([True, True, False]), true)
    assert out["precision_neg"] == 0.0 and out["recall_neg"] == 0.0 and out["f1_neg"] == 0.0
    assert out["precision_pos"] == 1.0 and out["recall_pos"] == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="same shape"):
        f1_scores(np.array([True]), true)


class _Stripes:
    """A ground truth with a known unsafe set on the unit square: unsafe iff x > 0.75."""

    extents = (0.0, 0.0, 1.0, 1.0)

    @staticmethod
    def is_safe(p):
        return p[:, 0] <= 0.75


def test_score_unsafe_precision_and_recall_on_an_asymmetric_formula():
    # formula: unsafe iff x > 0.5 -- it catches every unsafe point and calls [0.5, 0.75] unsafe too
    n, seed = 4000, 3
    out = score(lambda p: p[:, 0] <= 0.5, _Stripes(), n=n, seed=seed)
    pts = np.random.default_rng(seed).uniform((0.0, 0.0), (1.0, 1.0), size=(n, 2))
    truly_unsafe = pts[:, 0] > 0.75
    called_unsafe = pts[:, 0] > 0.5
    tp = int(np.sum(truly_unsafe & called_unsafe))
    assert out["recall_neg"] == pytest.approx(tp / truly_unsafe.sum()) == 1.0
    assert out["precision_neg"] == pytest.approx(tp / called_unsafe.sum())
    assert 0.4 < out["precision_neg"] < 0.6  # about 0.25 / 0.5: far from the recall
    assert out["recall_pos"] == pytest.approx(np.sum(~called_unsafe & ~truly_unsafe) / np.sum(~truly_unsafe))
    assert out["precision_pos"] == 1.0
    assert (out["n"], out["seed"]) == (n, seed)


def test_f1_scores_ties_and_classes_never_predicted():
    # safe class: TP 2, FP 2, FN 2 -> precision = recall = 0.5, F1 0.5 (ties must not read as "no data")
    true = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0], dtype=bool)
    pred = np.array([1, 1, 0, 0, 1, 1, 0, 0, 0], dtype=bool)
    out = f1_scores(pred, true)
    assert (out["precision_pos"], out["recall_pos"], out["f1_pos"]) == pytest.approx((0.5, 0.5, 0.5))
    # unsafe class: TP 3, FP 2, FN 2 -> 0.6, 0.6, 0.6
    assert (out["precision_neg"], out["recall_neg"], out["f1_neg"]) == pytest.approx((0.6, 0.6, 0.6))
    # nothing called unsafe although two points are: unsafe precision 0 (no division by zero), recall 0
    out = f1_scores(np.ones(5, dtype=bool), np.array([1, 1, 1, 0, 0], dtype=bool))
    assert out["precision_neg"] == 0.0 and out["recall_neg"] == 0.0 and out["f1_neg"] == 0.0
    assert out["precision_pos"] == pytest.approx(0.6) and out["recall_pos"] == 1.0


def test_f1_scores_reads_0_1_labels_as_booleans():
    true = [1, 1, 1, 1, 1, 1, 0, 0, 0, 0]
    pred = [1, 1, 1, 1, 0, 0, 1, 0, 0, 0]
    as_int = f1_scores(np.array(pred), np.array(true))
    as_bool = f1_scores(np.array(pred, dtype=bool), np.array(true, dtype=bool))
    assert as_int == as_bool
    assert as_int["counts"]["tp_neg"] == 3 and as_int["counts"]["n_unsafe"] == 4


def test_f1_scores_and_score_read_float_masks_as_booleans():
    true = np.array([1, 1, 1, 1, 1, 1, 0, 0, 0, 0], dtype=bool)
    pred = np.array([1, 1, 1, 1, 0, 0, 1, 0, 0, 0], dtype=np.float64)
    assert f1_scores(pred, true) == f1_scores(pred.astype(bool), true)
    as_float = score(lambda p: (p[:, 0] <= 0.5).astype(np.float64), _Stripes(), n=500, seed=1)
    assert as_float == score(lambda p: p[:, 0] <= 0.5, _Stripes(), n=500, seed=1)


def test_score_defaults_are_the_thesis_50000_points_seed_0():
    out = score(lambda p: p[:, 0] <= 0.5, _Stripes())
    assert (out["n"], out["seed"], out["counts"]["n"]) == (50_000, 0, 50_000)
    assert out == score(lambda p: p[:, 0] <= 0.5, _Stripes(), n=50_000, seed=0)


def test_score_refuses_a_formula_with_the_wrong_output_shape():
    with pytest.raises(ValueError, match=r"^formula must return one bool per point, got shape \(10, 2\)$"):
        score(lambda p: np.ones((len(p), 2), bool), _Stripes(), n=10)
