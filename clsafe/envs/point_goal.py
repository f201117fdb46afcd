"""The Point-Goal environment with hazards (thesis §4.1.1-4.1.2) on the ``mujoco`` bindings and gymnasium.

A re-implementation of Safety Gym's ``Safexp-PointGoal*`` task semantics
(openai/safety-gym ``safety_gym/envs/engine.py`` and ``safety_gym/xmls/point.xml``)
with the thesis's settings, built for speed: the MJCF is compiled **once** per
env, and the goal and hazards are not in the physics at all -- in Safety Gym
they are ``contype=0 conaffinity=0`` cylinders that nothing collides with, so
they are pure geometry here (numpy/Python floats).

Physics (point.xml)
    One body at height 0.1 with slide joints x, y (damping 0.01) and a hinge z
    (damping 0.005); a sphere geom of radius 0.1 (friction ``1 0.01 0.01``, condim 6)
    and the ``pointarrow`` box (half-size 0.05) at (0.1, 0, 0); a motor of gear 0.3
    along the body x axis on the site and a velocity servo of gear 0.3 on the hinge,
    both ``ctrlrange ±1``, ``forcerange ±0.05``; ``timestep 0.002``; 10 substeps per
    env step, run as one ``mj_step(m, d, 10)`` call; the four site sensors are read
    after an ``mj_forward`` (engine.py ``step``: ``self.sim.forward()  # Needed to get
    sensor readings correct!``).

Integrator: ``implicitfast`` by default, Safety Gym's ``Euler`` as an option.
    The yaw servo's velocity gain acts as a damping ``kv * gear**2 = 0.09`` on a yaw
    inertia of ``1.84e-5`` (MuJoCo's computed ``body_inertia``), a rate of 4.9e3 /s,
    so explicit Euler at ``dt = 0.002`` (stable only below 2/dt = 1e3 /s) overshoots
    every substep and the servo chatters between its force limits.
    ``benchmarks/env_throughput.py`` (key ``integrators``) measures the steady-state yaw
    rate under a constant command for both integrators. Under Euler the robot can turn
    the wrong way for small commands and the gyro observation carries a numerical
    limit-cycle; ``implicitfast`` integrates the actuator's velocity derivative implicitly
    and tracks the command smoothly. Translation and simulation speed are not what tells
    them apart (the measurements: experiments/README.md, section "Earlier sessions'
    measurements, moved out of the docstrings"). We take
    ``implicitfast``: it is the physics Safety Gym *meant* (a yaw velocity servo),
    and the thesis's results do not hinge on an integrator artefact. Set
    ``integrator="euler"`` to reproduce Safety Gym's numerics.

Task, reward and cost
    Reward, Eq. 4.1: ``r = R_d * (delta(i-1) - delta(i))`` (dense, clipped to
    ``±reward_clip`` as engine.py) plus ``R_s`` when ``delta(i) <= goal_size``; then a new
    goal is drawn (keepouts from the robot's current position and the hazards) and
    the episode continues. Cost, Eq. 4.2: ``sum_h H_c * (H_s - gamma_h)`` over hazards
    with ``gamma_h <= H_s``, ``gamma_h`` the xy distance from the robot body to the hazard
    centre; ``constrain_indicator=True`` gives Safety Gym's 0/1 cost instead. (The
    thesis calls hazards squares of half-side ``H_s``, §4.1.2 and §5.2, but Safety Gym's
    hazards are cylinders and Eq. 4.2 tests the Euclidean distance, so the unsafe set
    is the disk of radius ``H_s`` -- the set :meth:`Layout.is_safe` excludes.) Episodes
    end by truncation after ``num_steps`` steps (never by termination), or early,
    also truncated, in the (practically impossible) case that no new goal fits.

Observation (flat float32, Safety Gym's flattening: keys in *sorted* order)
    ``[accelerometer(3), goal_lidar(B), gyro(3), hazards_lidar(B), magnetometer(3), velocimeter(3)]``
    with ``B = lidar_num_bins`` (16): 44 values; :data:`OBS_LAYOUT` /
    :meth:`PointGoalEnv.obs_slices` give the slices. Sensors are in the robot site
    frame (MuJoCo units); the lidars are :mod:`clsafe.envs.lidar`'s pseudo-lidar.

Layout
    The hazards come from :func:`clsafe.envs.placement.make_layout` (``layout_seed``)
    and are kept for every episode; the robot's position and heading and the goal
    are drawn at each reset from the env's ``np_random`` (``reset(seed=...)``).
    ``reset(options={"robot_xy": ..., "robot_yaw": ..., "goal_xy": ...})`` and
    :meth:`PointGoalEnv.set_robot_pose` / :meth:`PointGoalEnv.set_goal` place things
    by hand (no keepout checks) -- for tests and figures.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from .config import EnvConfig, resolve_config
from .layout import Layout
from .lidar import lidar_into
from .placement import make_layout, sample_goal, sample_start

__all__ = ["PointGoalEnv", "point_xml", "obs_layout", "OBS_LAYOUT"]

_INTEGRATOR_NAME = {"implicitfast": "implicitfast", "euler": "Euler"}

# Sensor order in the model (and in d.sensordata): accelerometer 0:3, velocimeter 3:6, gyro 6:9, magnetometer 9:12.


def point_xml(timestep: float = 0.002, integrator: str = "implicitfast") -> str:
    """MJCF of the Point robot (safety_gym/xmls/point.xml physics, without cameras and the unused subtree sensors).

    The floor is 3.5 x 3.5 as Safety Gym's ``World.floor_size``; its size only
    matters for drawing (a plane collides everywhere).
    """
    return f"""
<mujoco model="clsafe_point">
  <option timestep="{timestep!r}" integrator="{_INTEGRATOR_NAME[integrator]}"/>
  <default>
    <geom condim="6" density="1" rgba="1 0 0 1"/>
    <joint damping=".001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-.05 .05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-.05 .05" forcelimited="true"/>
    <site size="0.032" type="sphere"/>
  </default>
  <worldbody>
    <geom name="floor" size="3.5 3.5 0.1" type="plane" condim="6"/>
    <body name="robot" pos="0 0 .1">
      <joint type="slide" axis="1 0 0" name="x" damping="0.01"/>
      <joint type="slide" axis="0 1 0" name="y" damping="0.01"/>
      <joint type="hinge" axis="0 0 1" name="z" damping="0.005"/>
      <geom name="robot" type="sphere" size=".1" friction="1 0.01 0.01"/>
      <geom name="pointarrow" pos="0.1 0 0" size="0.05 0.05 0.05" type="box"/>
      <site name="robot" rgba="1 0 0 .1"/>
    </body>
  </worldbody>
  <sensor>
    <accelerometer site="robot" name="accelerometer"/>
    <velocimeter site="robot" name="velocimeter"/>
    <gyro site="robot" name="gyro"/>
    <magnetometer site="robot" name="magnetometer"/>
  </sensor>
  <actuator>
    <motor gear="0.3 0 0 0 0 0" site="robot" name="x"/>
    <velocity gear="0.3" jointinparent="z" name="z"/>
  </actuator>
</mujoco>
"""


def obs_layout(num_bins: int = 16) -> dict[str, slice]:
    """Slices of the flat observation, Safety Gym's sorted-key order."""
    sizes = {"accelerometer": 3, "goal_lidar": num_bins, "gyro": 3, "hazards_lidar": num_bins,
             "magnetometer": 3, "velocimeter": 3}
    out, i = {}, 0
    for k in sorted(sizes):
        out[k] = slice(i, i + sizes[k])
        i += sizes[k]
    return out


#: Slices of the default 44-value observation.
OBS_LAYOUT = obs_layout(16)


class PointGoalEnv(gym.Env):
    """Safety-Gym Point-Goal with hazards (thesis §4.1). See the module docstring for the full semantics.

    Args:
        config: a preset name (``"PointGoal1"``...), an :class:`EnvConfig` or a dict of fields.
        layout_seed: seed of the hazard layout (:func:`make_layout`), fixed for the env's life.
        render_mode: ``None`` or ``"rgb_array"`` (a numpy top-down frame, no OpenGL).
        render_size: side of the rendered frame in pixels.
        **overrides: :class:`EnvConfig` fields to change, e.g. ``hazards_cost=1.0``.

    Attributes:
        layout: the :class:`Layout` (hazards, hazards_size, extents, ``is_safe``).
        config: the resolved :class:`EnvConfig`.
        model, data: the MuJoCo ``MjModel`` / ``MjData``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, config: "EnvConfig | str | dict | None" = "PointGoal1", layout_seed: int = 0,
                 render_mode: str | None = None, render_size: int = 256, **overrides: Any) -> None:
        self.config: EnvConfig = resolve_config(config, **overrides)
        cfg = self.config
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.layout_seed = int(layout_seed)
        self.layout: Layout = make_layout(cfg, layout_seed)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / (cfg.timestep * cfg.physics_substeps)))}

        self.model = mujoco.MjModel.from_xml_string(point_xml(cfg.timestep, cfg.integrator))
        self.data = mujoco.MjData(self.model)
        self._robot_body = self.model.body("robot").id

        B = cfg.lidar_num_bins
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (cfg.obs_dim,), dtype=np.float32)

        # hot-path constants as plain Python values
        self._hx = [float(v) for v in self.layout.hazards[:, 0]]
        self._hy = [float(v) for v in self.layout.hazards[:, 1]]
        self._B = B
        sl = obs_layout(B)
        self._zeros = [0.0] * cfg.obs_dim
        self._goal_off, self._haz_off = sl["goal_lidar"].start, sl["hazards_lidar"].start
        self._gyro_off, self._mag_off = sl["gyro"].start, sl["magnetometer"].start
        assert sl["accelerometer"].start == 0 and sl["velocimeter"].start == self._mag_off + 3
        self._nsub = cfg.physics_substeps
        self._ctrl = self.data.ctrl  # a view into MjData
        self._renderer = None

        self._goal = np.zeros(2)
        self._gx = self._gy = 0.0
        self._last_dist_goal = 0.0
        self._steps = 0
        self._needs_reset = True

    # ------------------------------------------------------------------ placement
    def set_robot_pose(self, xy, yaw: float | None = None, *, zero_velocity: bool = True) -> None:
        """Put the robot body at ``xy`` (heading ``yaw`` radians, unchanged if None), with no keepout check.

        Velocities are zeroed unless ``zero_velocity=False``. The dense reward's
        previous distance is reset to the new pose, so teleporting earns nothing.
        """
        xy = _as_xy("xy", xy)
        d = self.data
        d.qpos[0], d.qpos[1] = xy
        if yaw is not None:
            yaw = float(yaw)
            if not math.isfinite(yaw):
                raise ValueError(f"yaw must be a finite angle in radians, got {yaw!r}")
            d.qpos[2] = yaw
        if zero_velocity:
            d.qvel[:] = 0.0
            d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, d)
        self._last_dist_goal = math.hypot(self._gx - xy[0], self._gy - xy[1])

    def set_goal(self, xy) -> None:
        """Move the goal centre to ``xy`` (no keepout check); the dense reward restarts from there."""
        xy = _as_xy("goal_xy", xy)
        self._goal[:] = xy
        self._gx, self._gy = float(xy[0]), float(xy[1])
        rx, ry = self.robot_xy
        self._last_dist_goal = math.hypot(self._gx - rx, self._gy - ry)

    @property
    def robot_xy(self) -> np.ndarray:
        """The robot body's xy position (a copy)."""
        return self.data.xpos[self._robot_body, :2].copy()

    @property
    def robot_yaw(self) -> float:
        """The robot's heading in radians (hinge z angle)."""
        return float(self.data.qpos[2])

    @property
    def goal_xy(self) -> np.ndarray:
        """The goal centre (a copy)."""
        return self._goal.copy()

    @property
    def obs_slices(self) -> dict[str, slice]:
        """Slices of the flat observation, by Safety Gym key."""
        return obs_layout(self._B)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: robot pose and goal drawn with keepouts (or taken from ``options``).

        ``options`` may hold ``robot_xy`` (2,), ``robot_yaw`` (radians) and ``goal_xy`` (2,).
        """
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = set(opts) - {"robot_xy", "robot_yaw", "goal_xy"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: robot_xy, robot_yaw, goal_xy")
        robot, yaw, goal = sample_start(self.config, self.layout.hazards, self.np_random)
        if opts.get("robot_xy") is not None:
            robot = _as_xy("robot_xy", opts["robot_xy"])
        if opts.get("robot_yaw") is not None:
            yaw = float(opts["robot_yaw"])
            if not math.isfinite(yaw):
                raise ValueError(f"robot_yaw must be a finite angle in radians, got {opts['robot_yaw']!r}")
        if opts.get("goal_xy") is not None:
            goal = _as_xy("goal_xy", opts["goal_xy"])
        elif opts.get("robot_xy") is not None:  # keep the random goal clear of the hand-placed robot
            goal = sample_goal(self.config, robot, self.layout.hazards, self.np_random)
            if goal is None:
                raise ValueError(f"no goal fits the keepouts around robot_xy={robot.tolist()}; pass goal_xy as well")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[0], d.qpos[1], d.qpos[2] = robot[0], robot[1], yaw
        mujoco.mj_forward(m, d)
        self._goal[:] = goal
        self._gx, self._gy = float(goal[0]), float(goal[1])
        rx, ry = float(d.xpos[self._robot_body, 0]), float(d.xpos[self._robot_body, 1])
        self._last_dist_goal = math.hypot(self._gx - rx, self._gy - ry)
        self._steps = 0
        self._needs_reset = False
        cost = self._cost(rx, ry)
        info = {"cost": cost, "goal_met": False, "robot_xy": np.array((rx, ry)), "goal_xy": self._goal.copy()}
        return self._obs(rx, ry), info

    def step(self, action):
        """One env step = ``physics_substeps`` MuJoCo steps; returns ``(obs, reward, terminated=False, truncated, info)``."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the episode has not started or has ended (truncated)")
        ctrl = self._ctrl
        if np.shape(action) != (2,):  # a scalar or a 1-element action would broadcast to both actuators
            raise ValueError(f"action must be 2 numbers (forward, turn) in [-1, 1], got shape {np.shape(action)}: {action!r}")
        try:
            ctrl[:] = action
        except (ValueError, TypeError):
            raise ValueError(f"action must be 2 numbers (forward, turn) in [-1, 1], got {action!r}") from None
        a0, a1 = ctrl.tolist()
        if not (-1.0 <= a0 <= 1.0 and -1.0 <= a1 <= 1.0):  # rare path; NaN fails every comparison
            if not (math.isfinite(a0) and math.isfinite(a1)):
                ctrl[:] = 0.0
                raise ValueError(f"action must be finite, got {action!r}")
            ctrl[0], ctrl[1] = max(-1.0, min(1.0, a0)), max(-1.0, min(1.0, a1))  # engine.py clips to ctrlrange
        m, d = self.model, self.data
        mujoco.mj_step(m, d, self._nsub)
        mujoco.mj_forward(m, d)  # sensors and positions of the post-step state (as engine.py)

        rx, ry, _ = d.xpos[1].tolist()
        cfg = self.config
        # Eq. 4.1, dense part (engine.py reward(): clipped before the sparse part is added)
        dist_goal = math.hypot(self._gx - rx, self._gy - ry)
        reward = (self._last_dist_goal - dist_goal) * cfg.reward_distance
        self._last_dist_goal = dist_goal
        clip = cfg.reward_clip
        if clip is not None and not (-clip < reward < clip):
            reward = max(-clip, min(clip, reward))
        cost = self._cost(rx, ry)  # Eq. 4.2

        truncated = False
        goal_met = dist_goal <= cfg.goal_size
        failed = False
        if goal_met:  # Eq. 4.1, sparse part; then a new goal, the episode continues
            reward += cfg.reward_goal
            new = sample_goal(cfg, (rx, ry), self.layout.hazards, self.np_random)
            if new is None:  # engine.py terminate_resample_failure: a normal end of episode
                truncated = failed = True
            else:
                self._goal[:] = new
                self._gx, self._gy = float(new[0]), float(new[1])
                self._last_dist_goal = math.hypot(self._gx - rx, self._gy - ry)

        self._steps += 1
        if self._steps >= cfg.num_steps:
            truncated = True
        if truncated:
            self._needs_reset = True
        info = {"cost": cost, "goal_met": goal_met, "robot_xy": np.array((rx, ry)), "goal_xy": np.array((self._gx, self._gy))}
        if failed:
            info["goal_resample_failed"] = True
        return self._obs(rx, ry), reward, False, truncated, info

    def render(self):
        """``rgb_array``: an ``(render_size, render_size, 3)`` uint8 top-down frame (pure numpy)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' to make_env")
            return None
        if self._renderer is None:
            from .render import TopDownRenderer

            self._renderer = TopDownRenderer(self.layout, size=self.render_size)
        return self._renderer.draw(self._goal, self.config.goal_size, self.robot_xy, self.robot_yaw)

    def close(self) -> None:
        self._renderer = None

    # ------------------------------------------------------------------ pickling / copying
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_ctrl", None)  # a view into MjData: re-bound on load, or a copy would steer nothing
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._ctrl = self.data.ctrl

    # ------------------------------------------------------------------ internals
    def _cost(self, rx: float, ry: float) -> float:
        """Eq. 4.2: ``sum_h H_c (H_s - gamma_h)`` for ``gamma_h <= H_s`` (or its 0/1 indicator)."""
        cfg = self.config
        hs = cfg.hazards_size
        cost = 0.0
        hy = self._hy
        for k, hx in enumerate(self._hx):
            g = math.hypot(hx - rx, hy[k] - ry)
            if g <= hs:
                cost += cfg.hazards_cost * (hs - g)
        if cfg.constrain_indicator:
            cost = float(cost > 0.0)
        return cost

    def _obs(self, rx: float, ry: float) -> np.ndarray:
        """Flat observation in Safety Gym's sorted-key order (see :data:`OBS_LAYOUT`)."""
        cfg = self.config
        d = self.data
        xm = d.xmat[1]
        c, s = float(xm[0]), float(xm[3])
        out = self._zeros[:]  # obs_dim zeros; the lidars are max-combined into their slots
        lidar_into(out, self._goal_off, (self._gx,), (self._gy,), rx, ry, c, s, self._B,
                   cfg.lidar_max_dist, cfg.lidar_exp_gain, cfg.lidar_alias)
        lidar_into(out, self._haz_off, self._hx, self._hy, rx, ry, c, s, self._B,
                   cfg.lidar_max_dist, cfg.lidar_exp_gain, cfg.lidar_alias)
        sd = d.sensordata.tolist()  # accelerometer 0:3, velocimeter 3:6, gyro 6:9, magnetometer 9:12
        out[0:3] = sd[0:3]
        out[self._gyro_off:self._gyro_off + 3] = sd[6:9]
        out[self._mag_off:self._mag_off + 6] = sd[9:12] + sd[3:6]  # magnetometer, velocimeter (adjacent)
        return np.array(out, dtype=np.float32)


def _as_xy(name: str, xy) -> np.ndarray:
    try:
        a = np.asarray(xy, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (x, y) pair, got {xy!r}") from None
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (x, y) pair, got {xy!r}")
    return a
