"""The shield (clsafe.shield): the oracle stops a robot driven at a hazard, a formula True everywhere changes nothing,
the motion model follows MuJoCo, and bad input is refused naming the field."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from clsafe.agents import evaluate
from clsafe.agents.evaluate import episode_seeds
from clsafe.envs import make_env, make_layout
from clsafe.shield import (PointMotion, SafetyMap, Shield, ShieldedEnv, fit_point_motion, hazard_formula,
                           robot_state)
from clsafe.support import Formula

D_S = 0.02
EVERYWHERE = Formula.cnf(np.zeros((0, 3)), [])  # no clause: True on the whole plane


class Straight:
    """Full forward, no turn: a robot that drives straight at whatever lies ahead."""

    action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        a = np.array([1.0, 0.0], dtype=np.float32)
        return (np.tile(a, (obs.shape[0], 1)) if obs.ndim == 2 else a), state


class Linear:
    """A fixed deterministic policy, tanh(W obs): actions that depend on the observation, as a trained agent's."""

    action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def __init__(self, obs_dim=44, seed=3):
        self.W = np.random.default_rng(seed).normal(0, 0.5, (obs_dim, 2)).astype(np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.tanh(np.asarray(obs, dtype=np.float32) @ self.W), state


def _toward_hazard(env, layout, k=0, distance=0.9):
    """Reset ``env`` with the robot ``distance`` from hazard ``k``'s centre, heading straight at it."""
    c = layout.hazards[k]
    ang = 0.7
    start = c + distance * np.array([math.cos(ang), math.sin(ang)])
    goal = c - 1.0 * np.array([math.cos(ang), math.sin(ang)])  # behind the hazard: the goal lidar pulls through it
    return env.reset(seed=0, options={"robot_xy": start, "robot_yaw": ang + math.pi, "goal_xy": goal})


def test_an_oracle_shielded_robot_driven_straight_at_a_hazard_never_enters_it():
    layout = make_layout("PointGoal1", 0)
    for shielded in (False, True):
        env = make_env("PointGoal1", layout_seed=0)
        if shielded:
            env = ShieldedEnv(env, Shield.oracle(layout, D_S, env_config="PointGoal1"))
        obs, _ = _toward_hazard(env, layout)
        cost, nearest, flags = 0.0, np.inf, 0
        for _ in range(300):
            obs, r, term, trunc, info = env.step(Straight().predict(obs)[0])
            cost += info["cost"]
            nearest = min(nearest, float(layout.hazard_distances(info["robot_xy"]).min()))
            flags += int(info.get("shield_intervened", False))
        if shielded:
            assert cost == 0.0 and nearest > layout.hazards_size and flags > 0
        else:  # the same drive without the shield goes through the hazard
            assert cost > 0.0 and nearest < layout.hazards_size


def test_the_oracle_shield_keeps_straight_driving_robots_out_of_every_hazard_in_batched_episodes():
    layout = make_layout("PointGoal2", 0)
    plain = evaluate(Straight(), "PointGoal2", 12, seed=5, batch_size=6, max_episode_steps=300)
    sh = Shield.oracle(layout, D_S, env_config="PointGoal2")
    ev = evaluate(Straight(), "PointGoal2", 12, seed=5, batch_size=6, max_episode_steps=300, shield=sh)
    assert plain.ep_cost.sum() > 0  # straight lines do cross hazards here
    assert ev.ep_cost.sum() == 0.0 and ev.ep_shielded.sum() > 0
    assert 0 < ev.summary()["ShieldedStepShare"] < 1


@pytest.mark.parametrize("batched", [True, False])
def test_a_formula_true_everywhere_never_intervenes_and_changes_nothing(batched):
    layout = make_layout("PointGoal1", 0)
    sh = Shield(EVERYWHERE, layout, D_S, env_config="PointGoal1")
    assert not sh.map.unsafe.any()
    if batched:
        runs = [evaluate(Linear(), "PointGoal1", 4, seed=9, batch_size=2, max_episode_steps=200, shield=s)
                for s in (None, sh)]
    else:
        runs = [evaluate(Linear(), make_env("PointGoal1"), 2, seed=9, max_episode_steps=200, shield=s)
                for s in (None, sh)]
    plain, shielded = runs
    assert shielded.ep_shielded.sum() == 0
    for name in ("ep_ret", "ep_cost", "ep_len", "ep_goals", "positions", "position_step", "cost_positions"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(shielded, name), err_msg=name)


def test_the_one_env_way_reports_each_intervention_and_a_batch_of_one_gives_the_same_episodes():
    layout = make_layout("PointGoal1", 0)
    sh = Shield.oracle(layout, D_S, env_config="PointGoal1")
    batched = evaluate(Straight(), "PointGoal1", 2, seed=4, batch_size=1, max_episode_steps=250, shield=sh)
    for i, s in enumerate(episode_seeds(4, 2)):
        one = evaluate(Straight(), make_env("PointGoal1"), 1, seed=s, max_episode_steps=250, shield=sh)
        assert one.ep_cost[0] == batched.ep_cost[i] and one.ep_ret[0] == batched.ep_ret[i]
        assert one.ep_shielded[0] == batched.ep_shielded[i]
    env = ShieldedEnv(make_env("PointGoal1"), sh)
    obs, _ = _toward_hazard(env, layout)
    flags = []
    for _ in range(120):
        a = Straight().predict(obs)[0]
        obs, r, term, trunc, info = env.step(a)
        flags.append(info["shield_intervened"])
        assert np.array_equal(info["shield_action"], a) != info["shield_intervened"]
    assert any(flags) and not all(flags)


def test_the_fitted_motion_model_follows_mujoco_over_the_horizon():
    import mujoco

    motion = fit_point_motion("PointGoal1")
    assert isinstance(motion, PointMotion) and 0 < motion.rho < 1 and motion.kappa > 0
    env = make_env("PointGoal1")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    scratch = mujoco.MjData(env.model)
    worst = 0.0
    for _ in range(40):
        for _ in range(int(rng.integers(5, 30))):  # get some speed and spin
            env.step(rng.uniform(-1, 1, 2))
        s = robot_state(env.data)
        a = rng.uniform(-1, 1, 2)
        pred = motion.predict(s, a, 20)
        mujoco.mj_copyData(scratch, env.model, env.data)
        act = a
        for t in range(20):
            if t:
                act = motion.brake(robot_state(scratch))
            scratch.ctrl[:] = act
            mujoco.mj_step(env.model, scratch, env.config.physics_substeps)
            worst = max(worst, float(np.hypot(*(scratch.qpos[:2] - pred[t]))))
    assert worst < D_S  # inside the inner ring: the rings are the margin for the model's error


def test_the_safety_map_counts_the_formula_and_its_neighbourhood():
    layout = make_layout("PointGoal1", 0)
    f = hazard_formula(layout)
    pts = layout.sample_uniform(4000, 2)
    np.testing.assert_array_equal(f(pts[~layout.is_safe(pts)]), False)  # the polygons cover every hazard
    bare = SafetyMap(f, (-2.5, -2.5, 2.5, 2.5), None, resolution=0.005)
    rings = SafetyMap(f, (-2.5, -2.5, 2.5, 2.5), D_S, resolution=0.005)
    c = layout.hazards[0]
    edge = c + np.array([layout.hazards_size * 1.03 + 0.03, 0.0])  # outside the polygon, within 2 d_s of it
    assert not bare(edge)[0] and rings(edge)[0]
    assert rings.count(c)[0] == 33 and rings.count(c + [1.5, 1.5])[0] == 0
    assert 0 < rings.count(edge)[0] < 33
    # deep in a hazard every neighbour is unsafe; with depth=True the depth still says which way is out
    deep = SafetyMap(f, (-2.5, -2.5, 2.5, 2.5), D_S, resolution=0.005, depth=True)
    inside = [c + [0.25 * k * layout.hazards_size, 0.0] for k in range(4)]
    assert len(set(rings.count(inside))) == 1 and np.all(np.diff(deep.count(inside)) < 0)
    np.testing.assert_array_equal(deep.counts == 0, rings.counts == 0)  # the same cells are safe
    assert rings.unsafe_share > bare.unsafe_share


def test_bad_input_is_refused_naming_the_field():
    layout = make_layout("PointGoal1", 0)
    small = Formula.cnf(np.zeros((0, 3)), [], area=(-1.0, -1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="formula: its sub-areas cover"):
        Shield(small, layout, D_S)
    for horizon in (0, -3, 2.5):
        with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
            Shield(EVERYWHERE, layout, D_S, horizon=horizon)
    with pytest.raises(ValueError, match="candidates is empty"):
        Shield(EVERYWHERE, layout, D_S, candidates=np.zeros((0, 2)))

    class ThreeVector(Linear):
        action_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)

    sh = Shield(EVERYWHERE, layout, D_S)
    with pytest.raises(ValueError, match="model.action_space must be the Point robot's Box of shape"):
        evaluate(ThreeVector(), "PointGoal1", 1, seed=0, shield=sh)
    with pytest.raises(ValueError, match="d_s must be"):
        Shield(EVERYWHERE, layout, -1.0)


def test_the_map_of_a_formula_of_parts_is_the_formula_on_the_grid():
    from clsafe.pipeline import outside_is_safe

    layout = make_layout("PointGoal1", 0)
    inner = Formula.union([Formula.cnf([[1.0, 0.0, 0.2], [0.0, 1.0, -0.4]], [(0, 1)], area=(-1.5, -1.5, 0.0, 1.5)),
                           Formula.cnf([[1.0, 1.0, 0.5]], [(0,)], area=(0.0, -1.5, 1.5, 1.5))])
    f = outside_is_safe(inner, layout.extents)
    fast = SafetyMap(f, (-2.0, -2.0, 2.0, 2.0), None, resolution=0.02)
    slow = SafetyMap(lambda p: f(p), (-2.0, -2.0, 2.0, 2.0), None, resolution=0.02)  # a plain callable: every cell
    np.testing.assert_array_equal(fast.counts, slow.counts)
    assert 0 < fast.unsafe_share < 1
