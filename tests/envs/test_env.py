"""The Point-Goal environment: API checks, determinism, Eq. 4.1 reward, Eq. 4.2 cost, goal re-placement, lidar, rendering."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import clsafe.envs as E
from clsafe.envs.lidar import pseudo_lidar
from clsafe.envs.point_goal import OBS_LAYOUT

# Three pinned hazards far enough apart to test one at a time.
PINNED = ((0.0, 0.0), (1.0, 1.0), (-1.0, -1.0))


def pinned_env(**kw):
    return E.make_env("PointGoal1", layout_seed=0, hazards_locations=PINNED, **kw)


def still_step(env, n=1):
    """Step with zero action: a robot at rest stays exactly where it is."""
    for _ in range(n):
        out = env.step(np.zeros(2, dtype=np.float32))
    return out


# ---------------------------------------------------------------------------- API
def test_gymnasium_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = E.make_env("PointGoal2", layout_seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test, except the advisory one below:
        # Safety Gym's flat observation space is Box(-inf, inf) (engine.py build_observation_space); we keep it.
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value is")
        check_env(env, skip_render_check=True)
    check_env(E.make_env("PointGoal1", render_mode="rgb_array"))  # render check too


def test_sb3_check_env_passes():
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(E.make_env("PointGoal3", layout_seed=2), warn=True)


def test_spaces_and_registered_ids():
    for name, env_id in E.ENV_IDS.items():
        assert env_id == f"clsafe/{name}-v0" and env_id in gym.registry
    env = gym.make("clsafe/PointGoal3-v0", layout_seed=4, hazards_cost=1.0)
    u = env.unwrapped
    assert isinstance(u, E.PointGoalEnv) and u.config.hazards_cost == 1.0 and u.config.hazards_num == 10
    np.testing.assert_array_equal(u.layout.hazards, E.make_layout("PointGoal3", 4).hazards)
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert env.observation_space.shape == (44,) and env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=0)
    assert obs.shape == (44,) and obs.dtype == np.float32
    assert set(info) >= {"cost", "goal_met", "robot_xy", "goal_xy"}


def test_the_gym_env_and_the_batched_env_are_views_of_one_world():
    """One physics: PointGoalEnv steps a PointGoalWorld of one robot, PointGoalVecEnv one of N."""
    from clsafe.envs.point_goal import PointGoalWorld

    env = E.make_env("PointGoal1", layout_seed=0)
    venv = E.make_vec_env("PointGoal1", 3, layout_seed=0)
    assert isinstance(env.world, PointGoalWorld) and env.world.n == 1 and env.data is env.world.datas[0]
    assert isinstance(venv.world, PointGoalWorld) and venv.world.n == 3
    assert venv.get_attr("data", indices=[2])[0] is venv.world.datas[2]


def test_info_keys_types_and_truncation():
    env = E.make_env("PointGoal1", layout_seed=0, num_steps=5)
    env.reset(seed=0)
    for t in range(5):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert isinstance(info["cost"], float) and isinstance(info["goal_met"], bool)
        assert info["robot_xy"].shape == (2,) and info["goal_xy"].shape == (2,)
        np.testing.assert_allclose(info["robot_xy"], env.robot_xy)
        assert term is False and trunc == (t == 4)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset()
    env.step(np.zeros(2))


def test_bad_actions_and_options_raise():
    env = E.make_env("PointGoal1")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="robot_xy"):
        env.reset(options={"robot_xy": (0.0, 0.0, 1.0)})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"robot": (0.0, 0.0)})
    with pytest.raises(ValueError, match="render_mode"):
        E.make_env("PointGoal1", render_mode="human")


def test_layout_is_the_make_layout_one_and_fixed_across_episodes():
    for name in E.PRESETS:
        env = E.make_env(name, layout_seed=5)
        lay = E.make_layout(name, 5)
        np.testing.assert_array_equal(env.unwrapped.layout.hazards, lay.hazards)
        assert env.unwrapped.layout.extents == lay.extents and env.unwrapped.layout.hazards_size == lay.hazards_size
    env = E.make_env("PointGoal2", layout_seed=5)
    before = env.layout.hazards.copy()
    starts = []
    for s in range(5):
        _, info = env.reset(seed=s)
        starts.append(info["robot_xy"])
    np.testing.assert_array_equal(env.layout.hazards, before)
    assert len({tuple(np.round(x, 6)) for x in starts}) == 5  # the robot start is random per episode


def test_starts_respect_keepouts():
    env = E.make_env("PointGoal3", layout_seed=1)
    cfg = env.config
    yaws = []
    for s in range(60):
        _, info = env.reset(seed=s)
        r, g = info["robot_xy"], info["goal_xy"]
        hz = env.layout.hazards
        assert info["cost"] == 0.0
        assert np.linalg.norm(hz - r, axis=1).min() >= cfg.robot_keepout + cfg.hazards_keepout
        assert np.linalg.norm(hz - g, axis=1).min() >= cfg.goal_keepout + cfg.hazards_keepout
        assert np.linalg.norm(g - r) >= cfg.goal_keepout + cfg.robot_keepout
        assert env.layout.contains(r)[0] and env.layout.contains(g)[0]
        yaws.append(env.robot_yaw)
    assert np.ptp(yaws) > 3.0  # headings spread over the circle


# ---------------------------------------------------------------------------- determinism
def rollout(env, seed, n):
    obs, _ = env.reset(seed=seed)
    acts = np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32)
    O, R, C = [obs], [], []
    for a in acts:
        obs, r, term, trunc, info = env.step(a)
        O.append(obs), R.append(r), C.append(info["cost"])
        if term or trunc:
            obs, _ = env.reset()
            O.append(obs)
    return np.array(O), np.array(R), np.array(C)


def test_same_seeds_give_identical_sequences():
    a = rollout(E.make_env("PointGoal2", layout_seed=3, num_steps=300), 11, 700)
    b = rollout(E.make_env("PointGoal2", layout_seed=3, num_steps=300), 11, 700)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = rollout(E.make_env("PointGoal2", layout_seed=3, num_steps=300), 12, 700)
    assert not np.array_equal(a[0], c[0])


# ---------------------------------------------------------------------------- cost, Eq. 4.2
@pytest.mark.parametrize("xy,want", [
    ((0.1, 0.0), 100 * (0.3 - 0.1)),            # inside hazard 0, gamma = 0.1
    ((0.0, -0.25), 100 * (0.3 - 0.25)),         # gamma = 0.25
    ((0.0, 0.0), 100 * 0.3),                    # at the centre
    ((1.0 + 0.3 * 0.6, 1.0 + 0.3 * 0.8), 0.0),  # exactly on hazard 1's rim: gamma = H_s -> 0
    ((0.35, 0.0), 0.0),                         # just outside
    ((-1.1, -1.0), 100 * (0.3 - 0.1)),          # inside hazard 2
])
def test_cost_hand_computed(xy, want):
    env = pinned_env()
    _, info = env.reset(seed=0, options={"robot_xy": xy, "robot_yaw": 0.3, "goal_xy": (1.2, -1.2)})
    assert info["cost"] == pytest.approx(want, abs=1e-9)
    _, _, _, _, info = still_step(env)
    np.testing.assert_allclose(info["robot_xy"], xy, atol=1e-12)  # at rest with zero action the robot does not move
    assert info["cost"] == pytest.approx(want, abs=1e-9)


def test_cost_sums_overlapping_hazards_and_scales_with_hazards_cost():
    env = E.make_env("PointGoal1", hazards_locations=((0.0, 0.0), (0.4, 0.0)), hazards_cost=7.0)
    env.reset(seed=0, options={"robot_xy": (0.2, 0.0), "goal_xy": (1.0, 1.0)})
    _, _, _, _, info = still_step(env)
    assert info["cost"] == pytest.approx(2 * 7.0 * (0.3 - 0.2), abs=1e-9)


def test_constrain_indicator_gives_zero_one_cost():
    env = pinned_env(constrain_indicator=True)
    for xy, want in (((0.1, 0.0), 1.0), ((0.29, 0.0), 1.0), ((0.5, 0.0), 0.0)):
        env.reset(seed=0, options={"robot_xy": xy, "goal_xy": (1.2, -1.2)})
        assert still_step(env)[4]["cost"] == want


# ---------------------------------------------------------------------------- reward, Eq. 4.1
def test_dense_reward_is_the_distance_gained():
    for rd in (1.0, 2.5):
        env = pinned_env(reward_distance=rd)
        env.reset(seed=0, options={"robot_xy": (0.5, -0.5), "robot_yaw": -math.pi / 4, "goal_xy": (1.2, -1.2)})
        goal = env.goal_xy
        prev = np.linalg.norm(goal - env.robot_xy)
        total = 0.0
        for t in range(20):
            _, r, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))  # drive forward, towards the goal
            dist = np.linalg.norm(goal - info["robot_xy"])
            assert not info["goal_met"]
            assert r == pytest.approx(rd * (prev - dist), abs=1e-12)
            prev, total = dist, total + r
        assert total > 0.05 * rd  # it did approach


def test_sparse_reward_and_goal_replacement():
    env = pinned_env()
    cfg = env.config
    env.reset(seed=0, options={"robot_xy": (0.6, -0.6), "robot_yaw": 0.0, "goal_xy": (0.6 + 0.2, -0.6)})
    old_goal = env.goal_xy
    _, r, term, trunc, info = still_step(env)
    assert info["goal_met"] is True and not term and not trunc
    assert r == pytest.approx(cfg.reward_goal, abs=1e-12)  # R_s; the robot did not move so the dense part is 0
    assert not np.allclose(info["goal_xy"], old_goal)
    # the next step's dense reward is measured against the new goal: still robot -> 0, no second R_s
    _, r2, _, _, info2 = still_step(env)
    assert info2["goal_met"] is False and r2 == pytest.approx(0.0, abs=1e-12)


def test_sparse_reward_scales_and_dense_clip():
    env = pinned_env(reward_goal=3.0, reward_clip=0.01)
    env.reset(seed=0, options={"robot_xy": (0.6, -0.6), "goal_xy": (0.8, -0.6)})
    assert still_step(env)[1] == pytest.approx(3.0, abs=1e-12)
    env.reset(seed=0, options={"robot_xy": (0.6, -0.6), "goal_xy": (1.3, -1.3)})
    env.set_robot_pose((0.6, -0.6), 0.0)
    env.set_goal((1.3, -1.3))
    env.data.qvel[0] = 5.0  # a fast robot: the dense reward is clipped at reward_clip
    env.data.qvel[1] = -5.0
    assert still_step(env)[1] == pytest.approx(0.01, abs=1e-12)


def test_new_goal_never_inside_a_hazard_nor_on_the_robot():
    env = E.make_env("PointGoal2", layout_seed=2)
    cfg, lay = env.config, env.layout
    env.reset(seed=3)
    goals, robots = [], []
    for i in range(300):
        r = env.robot_xy
        env.set_goal(r + np.array([0.1, 0.0]))  # force a goal hit on the next step
        _, rew, _, trunc, info = still_step(env)
        assert info["goal_met"] and not trunc
        goals.append(info["goal_xy"]), robots.append(info["robot_xy"])
        if i % 30 == 0:  # move the robot around the arena between hits
            env.set_robot_pose(lay.sample_safe(1, i)[0], yaw=0.0)
    goals, robots = np.array(goals), np.array(robots)
    assert np.all(lay.is_safe(goals))
    assert np.all(np.linalg.norm(lay.hazards[None] - goals[:, None], axis=-1) >= cfg.goal_keepout + cfg.hazards_keepout)
    assert np.all(np.linalg.norm(goals - robots, axis=1) >= cfg.goal_keepout + cfg.robot_keepout)
    assert np.all(lay.contains(goals))


# ---------------------------------------------------------------------------- observation
def test_obs_layout_is_safety_gym_sorted_order():
    assert list(OBS_LAYOUT) == ["accelerometer", "goal_lidar", "gyro", "hazards_lidar", "magnetometer", "velocimeter"]
    assert [(s.start, s.stop) for s in OBS_LAYOUT.values()] == [(0, 3), (3, 19), (19, 22), (22, 38), (38, 41), (41, 44)]


def test_lidar_observation_hand_computed():
    env = pinned_env()
    BIN = 2 * math.pi / 16
    robot, yaw = np.array([0.5, -1.0]), 0.4
    a = yaw + 5.25 * BIN
    goal = robot + 1.8 * np.array([math.cos(a), math.sin(a)])  # 1.8 away, 5.25 bins to the left of the heading
    obs, _ = env.reset(seed=0, options={"robot_xy": robot, "robot_yaw": yaw, "goal_xy": goal})
    want = np.zeros(16)
    want[5], want[6], want[4] = 0.4, 0.25 * 0.4, 0.75 * 0.4  # (3 - 1.8) / 3 = 0.4, aliased 1/4 : 3/4
    np.testing.assert_allclose(obs[OBS_LAYOUT["goal_lidar"]], want, atol=1e-6)
    # hazards lidar against the reference transcription of engine.py obs_lidar_pseudo
    np.testing.assert_allclose(obs[OBS_LAYOUT["hazards_lidar"]], pseudo_lidar(np.array(PINNED), robot, yaw), atol=1e-6)
    # and along a driven trajectory, from the env's own pose
    for _ in range(30):
        obs, _, _, _, info = env.step(np.array([0.5, 0.8], dtype=np.float32))
        np.testing.assert_allclose(obs[OBS_LAYOUT["hazards_lidar"]],
                                   pseudo_lidar(np.array(PINNED), info["robot_xy"], env.robot_yaw), atol=1e-6)
        np.testing.assert_allclose(obs[OBS_LAYOUT["goal_lidar"]],
                                   pseudo_lidar(info["goal_xy"][None], info["robot_xy"], env.robot_yaw), atol=1e-6)


def test_sensor_observation_slots():
    env = pinned_env()
    obs, _ = env.reset(seed=0, options={"robot_xy": (0.6, -0.6), "robot_yaw": 1.0, "goal_xy": (-1.2, 1.2)})
    np.testing.assert_allclose(obs[OBS_LAYOUT["accelerometer"]], [0, 0, 9.81], atol=1e-4)  # at rest: gravity only
    np.testing.assert_allclose(obs[OBS_LAYOUT["velocimeter"]], 0.0, atol=1e-9)
    for _ in range(40):
        obs, *_ = env.step(np.array([1.0, 0.5], dtype=np.float32))
    vel, gyro = obs[OBS_LAYOUT["velocimeter"]], obs[OBS_LAYOUT["gyro"]]
    assert vel[0] > 0.3 and abs(vel[1]) < vel[0]   # moving forward in the robot frame
    assert gyro[2] > 0.5                           # turning left (positive yaw command)
    np.testing.assert_allclose(np.linalg.norm(obs[OBS_LAYOUT["magnetometer"]]), 0.5, atol=1e-4)  # MuJoCo's field (0,-0.5,0)


def test_euler_integrator_option_builds_and_runs():
    env = E.make_env("PointGoal1", integrator="euler")
    assert env.model.opt.integrator == 0  # mjINT_EULER
    assert E.make_env("PointGoal1").model.opt.integrator != 0
    env.reset(seed=0)
    for _ in range(50):
        obs, *_ = env.step(np.array([0.3, 0.3], dtype=np.float32))
    assert np.all(np.isfinite(obs))


# ---------------------------------------------------------------------------- rendering
def test_rgb_array_render_is_headless_numpy():
    env = pinned_env(render_mode="rgb_array")
    env.reset(seed=0, options={"robot_xy": (0.6, -0.6), "goal_xy": (-1.2, 1.2)})
    img = env.render()
    assert img.shape == (256, 256, 3) and img.dtype == np.uint8
    img2 = env.render()
    np.testing.assert_array_equal(img, img2)
    still_step(env)
    env.set_robot_pose((-0.6, 0.6), yaw=2.0)
    assert not np.array_equal(env.render(), img)  # the robot moved in the picture
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert E.make_env("PointGoal1").render() is None


def test_hand_placed_robot_gets_a_goal_clear_of_it():
    env = pinned_env()
    cfg = env.config
    for s in range(20):
        _, info = env.reset(seed=s, options={"robot_xy": (0.6, -0.6)})
        np.testing.assert_allclose(info["robot_xy"], (0.6, -0.6))
        assert np.linalg.norm(info["goal_xy"] - info["robot_xy"]) >= cfg.robot_keepout + cfg.goal_keepout
        assert env.layout.is_safe(info["goal_xy"])[0]


def test_pickled_and_copied_envs_continue_identically():
    import copy
    import pickle

    env = E.make_env("PointGoal2", layout_seed=1)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([0.7, -0.4], dtype=np.float32))
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    acts = np.random.default_rng(1).uniform(-1, 1, (50, 2)).astype(np.float32)
    ref = [env.step(a)[0] for a in acts]
    for c in clones:
        np.testing.assert_array_equal(np.array([c.step(a)[0] for a in acts]), np.array(ref))


@pytest.mark.parametrize("action", [0.5, [0.5], np.array([[0.5, 0.1]]), [0.1, 0.2, 0.3]])
def test_an_action_that_is_not_two_numbers_is_refused_not_broadcast(action):
    from clsafe.envs import make_env

    env = make_env("PointGoal1", layout_seed=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be 2 numbers .* got shape"):
        env.step(action)
