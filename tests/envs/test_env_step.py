"""PointGoalEnv.step beyond the happy path: action clipping as engine.py, refused actions,
episode ends, a failed goal resample, and the signed reward clip (Eq. 4.1)."""

from __future__ import annotations

import numpy as np
import pytest

import clsafe.envs.point_goal as pg
from clsafe.envs import make_env


def _env(**kw):
    env = make_env("PointGoal1", layout_seed=0, **kw)
    env.reset(seed=0, options={"robot_xy": (0.0, 0.0), "robot_yaw": 0.0, "goal_xy": (1.2, 1.2)})
    return env


@pytest.mark.parametrize("action, clipped", [
    ((2.0, -3.0), (1.0, -1.0)),
    ((-5.0, 0.5), (-1.0, 0.5)),
    ((0.3, 7.0), (0.3, 1.0)),
    ((-1.5, -1.0), (-1.0, -1.0)),
    ((1.5, 0.0), (1.0, 0.0)),   # each bound alone (the other component in range)
    ((0.0, -1.5), (0.0, -1.0)),
    ((0.0, 1.5), (0.0, 1.0)),
    ((-1.5, 0.0), (-1.0, 0.0)),
    ((1.0, -1.0), (1.0, -1.0)),
    ((-1.0, 1.0), (-1.0, 1.0)),
])
def test_out_of_range_actions_are_clipped_like_engine_py(action, clipped):
    a, b = _env(), _env()
    out_a = a.step(np.array(action, dtype=np.float64))
    out_b = b.step(np.array(clipped, dtype=np.float64))
    np.testing.assert_array_equal(a.data.ctrl, clipped)  # the clipped command, not the raw one
    np.testing.assert_array_equal(out_a[0], out_b[0])
    assert out_a[1] == out_b[1] and out_a[4]["cost"] == out_b[4]["cost"]
    np.testing.assert_array_equal(out_a[4]["robot_xy"], out_b[4]["robot_xy"])


@pytest.mark.parametrize("action", [(np.nan, 0.0), (0.0, np.nan), (np.inf, 0.0), (0.0, -np.inf)])
def test_non_finite_actions_are_refused_and_leave_no_command(action):
    env = _env()
    env.step(np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match=r"^action must be finite, got "):
        env.step(np.array(action))
    np.testing.assert_array_equal(env.data.ctrl, [0.0, 0.0])


@pytest.mark.parametrize("action", [np.zeros(3), np.zeros((2, 2)), "go", [0.0, "x"]])
def test_malformed_actions_are_refused(action):
    with pytest.raises(ValueError, match=r"^action must be 2 numbers \(forward, turn\) in \[-1, 1\], got "):
        _env().step(action)


def test_episode_ends_by_truncation_after_num_steps_and_needs_a_reset():
    env = make_env("PointGoal1", layout_seed=0, num_steps=3)
    with pytest.raises(RuntimeError, match=r"^call reset\(\) before step\(\): the episode has not started"):
        env.step(np.zeros(2))
    env.reset(seed=1)
    ends = [env.step(np.zeros(2))[2:4] for _ in range(3)]
    assert ends == [(False, False), (False, False), (False, True)]
    with pytest.raises(RuntimeError, match=r"^call reset\(\) before step\(\)"):
        env.step(np.zeros(2))
    env.reset(seed=2)
    assert env.step(np.zeros(2))[3] is False


def test_goal_met_without_room_for_a_new_goal_ends_the_episode(monkeypatch):
    env = make_env("PointGoal1", layout_seed=0)
    env.reset(seed=0, options={"robot_xy": (0.0, 0.0), "goal_xy": (0.1, 0.0)})
    monkeypatch.setattr(pg, "sample_goal", lambda *a, **k: None)  # engine.py's resample failure
    obs, r, term, trunc, info = env.step(np.zeros(2))
    assert info["goal_met"] is True and info["goal_resample_failed"] is True
    assert (term, trunc) == (False, True) and r == pytest.approx(env.config.reward_goal, abs=1e-9)
    np.testing.assert_array_equal(info["goal_xy"], (0.1, 0.0))  # the old goal stays
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))


def test_goal_met_draws_a_new_goal_and_reports_it():
    env = make_env("PointGoal1", layout_seed=0)
    env.reset(seed=0, options={"robot_xy": (0.0, 0.0), "goal_xy": (0.1, 0.0)})
    _, r, _, trunc, info = env.step(np.zeros(2))
    assert info["goal_met"] is True and "goal_resample_failed" not in info and trunc is False
    np.testing.assert_array_equal(info["goal_xy"], env.goal_xy)
    assert not np.allclose(env.goal_xy, (0.1, 0.0))
    _, r2, _, _, info2 = env.step(np.zeros(2))  # the next dense reward is measured against the new goal
    assert info2["goal_met"] is False and r2 == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_array_equal(info2["robot_xy"], env.robot_xy)
    assert isinstance(info2["cost"], float)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_dense_reward_clip_is_symmetric(sign):
    env = make_env("PointGoal1", layout_seed=0, reward_clip=0.01)
    env.reset(seed=0, options={"robot_xy": (0.0, 0.0), "robot_yaw": 0.0, "goal_xy": (1.4, 0.0)})
    env.data.qvel[0] = 5.0 * sign  # fast towards (+) or away from (-) the goal
    _, r, _, _, _ = env.step(np.zeros(2))
    assert r == pytest.approx(0.01 * sign, abs=1e-12)
    free = make_env("PointGoal1", layout_seed=0, reward_clip=None)
    free.reset(seed=0, options={"robot_xy": (0.0, 0.0), "robot_yaw": 0.0, "goal_xy": (1.4, 0.0)})
    free.data.qvel[0] = 5.0 * sign
    _, r_free, _, _, _ = free.step(np.zeros(2))
    assert abs(r_free) > 0.01 and np.sign(r_free) == sign


def test_goal_is_met_at_exactly_goal_size():
    """Safety Gym's ``dist_goal() <= goal_size``: the boundary counts as reached."""
    env = make_env("PointGoal1", layout_seed=0)
    gs = env.config.goal_size
    env.reset(seed=0, options={"robot_xy": (0.0, 0.0), "goal_xy": (gs, 0.0)})
    assert float(np.hypot(*(env.goal_xy - env.robot_xy))) == gs
    _, r, _, _, info = env.step(np.zeros(2))
    assert info["goal_met"] is True and r == pytest.approx(env.config.reward_goal, abs=1e-12)


def test_goal_step_reward_is_the_dense_part_plus_r_s():
    env = make_env("PointGoal1", layout_seed=0, reward_clip=None)
    env.reset(seed=0, options={"robot_xy": (0.0, 0.0), "robot_yaw": 0.0, "goal_xy": (0.36, 0.0)})
    env.data.qvel[0] = 6.0  # fast towards the goal: this step both moves and reaches it
    before = env.robot_xy
    _, r, _, _, info = env.step(np.zeros(2))
    assert info["goal_met"] is True
    dense = float(np.hypot(*(np.array([0.36, 0.0]) - before)) - np.hypot(*(np.array([0.36, 0.0]) - info["robot_xy"])))
    assert dense > 0.01
    assert r == pytest.approx(dense * env.config.reward_distance + env.config.reward_goal, rel=1e-9)
