"""The Point-Goal environment with hazards (thesis §4.1.1-4.1.2) on the ``mujoco`` bindings and gymnasium.

A re-implementation of Safety Gym's ``Safexp-PointGoal*`` task semantics
(openai/safety-gym ``safety_gym/envs/engine.py`` and ``safety_gym/xmls/point.xml``)
with the thesis's settings, built for speed: the MJCF is compiled **once** per
env, and the goal and hazards are not in the physics at all -- in Safety Gym
they are ``contype=0 conaffinity=0`` cylinders that nothing collides with, so
they are pure geometry here (the kernels of :mod:`clsafe.envs.kernels`).

The physics, reward, cost and observation are written once, in :class:`PointGoalWorld` (N robots
of one layout); :class:`PointGoalEnv` is its gym view of one robot and
:class:`~clsafe.envs.vec_env.PointGoalVecEnv` its SB3 VecEnv of N.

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

from . import kernels
from .config import EnvConfig, resolve_config
from .layout import Layout
from .placement import make_layout, sample_goal, sample_start

__all__ = ["PointGoalEnv", "PointGoalWorld", "RobotView", "point_xml", "obs_layout", "OBS_LAYOUT"]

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


class PointGoalWorld:
    """``n`` Point robots in one layout: the physics, Eq. 4.1, Eq. 4.2 and the observation, once.

    Both envs are views of it: :class:`PointGoalEnv` of a world of one robot, the batched
    :class:`~clsafe.envs.vec_env.PointGoalVecEnv` of ``n``. One compiled ``MjModel`` and one ``MjData`` per
    robot; only the physics runs per robot (``mj_step(m, d, substeps)`` and the ``mj_forward`` that
    reads the post-step sensors), and the reward, the cost, the goal test, the lidar and the observation
    are :mod:`clsafe.envs.kernels` over all robots at once. What the envs add is their API: the gym
    env's single action and info, the VecEnv's auto-reset and per-robot RNGs (the world takes an RNG
    where it draws).

    Args:
        config: the resolved :class:`EnvConfig`.
        layout: the hazard :class:`Layout`.
        n: number of robots (>= 1).
        compiled: True: the numba kernels; False: their Python source (:mod:`clsafe.envs.kernels`);
            None: numba when installed. Both give the same floats.

    Attributes:
        model, datas: the ``MjModel`` and each robot's ``MjData``.
        goal, last_dist, steps: each robot's goal centre ``(n, 2)``, last goal distance (Eq. 4.1's
            delta(i-1)) and steps in the episode.
        actions: the ``(n, 2)`` clipped commands the next :meth:`step` applies.
    """

    def __init__(self, config: EnvConfig, layout: Layout, n: int, compiled: bool | None = None) -> None:
        if compiled and not kernels.HAVE_NUMBA:
            raise ValueError("compiled=True needs numba (pip install -r requirements.txt); pass compiled=None or False")
        self.compiled = kernels.HAVE_NUMBA if compiled is None else bool(compiled)
        self.config, self.layout = config, layout
        cfg = config
        self.model = mujoco.MjModel.from_xml_string(point_xml(cfg.timestep, cfg.integrator))
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        if self.model.nu != 2 or self.model.nsensordata != 12:
            raise RuntimeError("the Point robot's model must have 2 actuators and 12 sensor values")
        sl = obs_layout(cfg.lidar_num_bins)
        assert sl["accelerometer"].start == 0 and sl["velocimeter"].start == sl["magnetometer"].start + 3
        self._hx = layout.hazards[:, 0].copy()
        self._hy = layout.hazards[:, 1].copy()
        md = -1.0 if cfg.lidar_max_dist is None else cfg.lidar_max_dist
        clip = -1.0 if cfg.reward_clip is None else cfg.reward_clip
        self._fparams = np.array([cfg.hazards_size, cfg.hazards_cost, md, cfg.lidar_exp_gain, cfg.reward_distance, clip,
                                  cfg.goal_size])
        self._iparams = np.array([cfg.lidar_num_bins, sl["goal_lidar"].start, sl["hazards_lidar"].start,
                                  sl["gyro"].start, sl["magnetometer"].start, cfg.num_steps,
                                  int(cfg.constrain_indicator), int(cfg.lidar_alias)], dtype=np.int64)
        self.goal = np.zeros((n, 2))
        self.last_dist = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self._pos = np.zeros((n, 3))    # d.xpos[1] of every robot
        self._mat = np.zeros((n, 9))    # d.xmat[1]
        self._sens = np.zeros((n, 12))  # d.sensordata: accelerometer 0:3, velocimeter 3:6, gyro 6:9, magnetometer 9:12
        self.actions = np.zeros((n, 2))
        self._bind()

    @property
    def n(self) -> int:
        return len(self.datas)

    def _bind(self) -> None:
        """Per-robot views into MjData and the kernels of the chosen path (re-made after unpickling)."""
        self._io = [(d, d.ctrl, d.xpos[1], d.xmat[1], d.sensordata, self.actions[i]) for i, d in enumerate(self.datas)]
        chosen = (lambda f: f) if self.compiled else (lambda f: getattr(f, "py_func", f))  # a numba kernel's source
        self._observe, self._step, self._clip = (chosen(f) for f in (kernels.observe, kernels.step, kernels.clip_actions))
        if self.compiled:  # addresses of each robot's ctrl, xpos[1], xmat[1] and sensordata (MjData never moves them)
            for d in self.datas:
                if not all(a.flags.c_contiguous for a in (d.ctrl, d.xpos, d.xmat, d.sensordata)):
                    raise RuntimeError("MjData arrays are not contiguous; pass compiled=False")
            self._ptrs = np.array([[d.ctrl.ctypes.data, d.xpos[1].ctypes.data, d.xmat[1].ctypes.data,
                                    d.sensordata.ctypes.data] for d in self.datas], dtype=np.int64)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_io", "_ptrs", "_observe", "_step", "_clip"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    def _read(self, i: int) -> None:
        _, _, xpos, xmat, sd, _ = self._io[i]
        self._pos[i] = xpos
        self._mat[i] = xmat
        self._sens[i] = sd

    def observe(self, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(robot-goal distance, cost of Eq. 4.2, float32 observation) of ``rows`` (a slice or indices)."""
        pos, mat, sens, goal = self._pos[rows], self._mat[rows], self._sens[rows], self.goal[rows]
        n = len(pos)
        dist, cost = np.empty(n), np.empty(n)
        obs = np.empty((n, self.config.obs_dim), dtype=np.float32)
        self._observe(pos, mat, sens, goal, self._hx, self._hy, self._fparams, self._iparams, dist, cost, obs)
        return dist, cost, obs

    # ------------------------------------------------------------------ placement
    def reset_robot(self, i: int, rng: np.random.Generator, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start robot ``i``'s episode: pose and goal drawn from ``rng`` with keepouts, or taken from ``options``.

        ``options`` may hold ``robot_xy`` (2,), ``robot_yaw`` (radians) and ``goal_xy`` (2,). Returns the
        float32 observation and the reset info.
        """
        cfg, hazards = self.config, self.layout.hazards
        opts = dict(options or {})
        unknown = set(opts) - {"robot_xy", "robot_yaw", "goal_xy"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: robot_xy, robot_yaw, goal_xy")
        robot, yaw, goal = sample_start(cfg, hazards, rng)
        if opts.get("robot_xy") is not None:
            robot = _as_xy("robot_xy", opts["robot_xy"])
        if opts.get("robot_yaw") is not None:
            yaw = float(opts["robot_yaw"])
            if not math.isfinite(yaw):
                raise ValueError(f"robot_yaw must be a finite angle in radians, got {opts['robot_yaw']!r}")
        if opts.get("goal_xy") is not None:
            goal = _as_xy("goal_xy", opts["goal_xy"])
        elif opts.get("robot_xy") is not None:  # keep the random goal clear of the hand-placed robot
            goal = sample_goal(cfg, robot, hazards, rng)
            if goal is None:
                raise ValueError(f"no goal fits the keepouts around robot_xy={robot.tolist()}; pass goal_xy as well")
        d = self.datas[i]
        mujoco.mj_resetData(self.model, d)
        d.qpos[0], d.qpos[1], d.qpos[2] = robot[0], robot[1], yaw
        mujoco.mj_forward(self.model, d)
        self._read(i)
        self.goal[i] = goal
        rx, ry = float(self._pos[i, 0]), float(self._pos[i, 1])
        self.last_dist[i] = math.hypot(float(goal[0]) - rx, float(goal[1]) - ry)
        self.steps[i] = 0
        _, cost, obs = self.observe([i])
        return obs[0], {"cost": float(cost[0]), "goal_met": False, "robot_xy": np.array((rx, ry)),
                        "goal_xy": self.goal[i].copy()}

    def set_robot_pose(self, i: int, xy, yaw: float | None = None, zero_velocity: bool = True) -> None:
        """Put robot ``i`` at ``xy`` (heading ``yaw``, unchanged if None), with no keepout check (see :class:`PointGoalEnv`)."""
        xy = _as_xy("xy", xy)
        d = self.datas[i]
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
        self._read(i)
        self.last_dist[i] = math.hypot(float(self.goal[i, 0]) - xy[0], float(self.goal[i, 1]) - xy[1])

    def set_goal(self, i: int, xy) -> None:
        """Move robot ``i``'s goal centre to ``xy`` (no keepout check); the dense reward restarts from there."""
        xy = _as_xy("goal_xy", xy)
        self.goal[i] = xy
        rx, ry = self.datas[i].xpos[1, :2].tolist()
        self.last_dist[i] = math.hypot(float(xy[0]) - rx, float(xy[1]) - ry)

    # ------------------------------------------------------------------ step
    def clip_actions(self, actions: np.ndarray) -> bool:
        """Clip a float ``(n, 2)`` array into :attr:`actions` (engine.py clips to ctrlrange); False, writing nothing, if any is not finite."""
        return self._clip(actions, self.actions)

    def step(self, rng_of) -> tuple:
        """Step every robot ``physics_substeps`` MuJoCo steps with :attr:`actions`, then Eq. 4.1, Eq. 4.2, goals, observations.

        Args:
            rng_of: ``i -> np.random.Generator``, robot ``i``'s RNG, for the goals met (drawn in index order).

        Returns:
            ``(obs, reward, cost, goal_met, done, failed, robot_xy, goal_xy)``: float32 ``(n, obs_dim)``, float64
            ``(n,)`` twice, bool ``(n,)`` twice (``done``: out of steps or no room for a new goal), ``failed`` (bool
            ``(n,)``, the goals that found no room, engine.py's ``terminate_resample_failure``) or None when no goal
            was met, and the robot and goal xy ``(n, 2)``. No robot is reset.
        """
        cfg = self.config
        m, nsub = self.model, cfg.physics_substeps
        mj_step, forward = mujoco.mj_step, mujoco.mj_forward
        pos, mat, sens = self._pos, self._mat, self._sens
        if self.compiled:
            kernels.set_ctrl(self._ptrs, self.actions)
            for d in self.datas:
                mj_step(m, d, nsub)
                forward(m, d)  # sensors and positions of the post-step state (engine.py step)
            kernels.gather(self._ptrs, pos, mat, sens)
        else:
            for i, (d, ctrl, xpos, xmat, sd, act) in enumerate(self._io):
                ctrl[:] = act
                mj_step(m, d, nsub)
                forward(m, d)
                pos[i] = xpos
                mat[i] = xmat
                sens[i] = sd
        n = len(self.datas)
        obs = np.empty((n, cfg.obs_dim), dtype=np.float32)
        f_out, b_out = np.empty((n, 2)), np.empty((n, 2), dtype=bool)
        xy, goals = np.empty((n, 2)), np.empty((n, 2))
        n_met = self._step(pos, mat, sens, self.goal, self.last_dist, self.steps, self._hx, self._hy,
                           self._fparams, self._iparams, obs, f_out, b_out, xy, goals)
        cost, reward = f_out[:, 0], f_out[:, 1].copy()
        goal_met, done = b_out[:, 0], b_out[:, 1].copy()
        failed = None
        if n_met:
            failed = np.zeros(n, dtype=bool)
            met = np.flatnonzero(goal_met)
            reward[met] += cfg.reward_goal  # Eq. 4.1's sparse part
            for i in met.tolist():  # a new goal, the episode continues
                rx, ry = float(pos[i, 0]), float(pos[i, 1])
                new = sample_goal(cfg, (rx, ry), self.layout.hazards, rng_of(i))
                if new is None:  # engine.py terminate_resample_failure: a normal end of episode
                    failed[i] = True
                else:
                    self.goal[i] = new
                    goals[i] = new
                    self.last_dist[i] = math.hypot(float(new[0]) - rx, float(new[1]) - ry)
            done |= failed
            obs[met] = self.observe(met)[2]  # the lidar sees the new goals
        return obs, reward, cost, goal_met, done, failed, xy, goals


class RobotView:
    """One robot of a :class:`PointGoalWorld` seen as a gym env: its pose, goal, hand placement and frame.

    What :class:`PointGoalEnv` and the batched env's per-robot views (``get_attr`` / ``env_method``) share;
    a subclass sets ``world`` and ``_index`` and has ``layout``, ``config``, ``render_mode`` and ``render_size``.
    """

    world: "PointGoalWorld"
    _index: int = 0
    _make = "make_env"  # the function whose render_mode a warning names

    @property
    def model(self):
        """The MuJoCo ``MjModel`` (one for every robot of the world)."""
        return self.world.model

    @property
    def data(self):
        """This robot's ``MjData``."""
        return self.world.datas[self._index]

    @property
    def robot_xy(self) -> np.ndarray:
        """The robot body's xy position (a copy)."""
        return self.data.xpos[1, :2].copy()

    @property
    def robot_yaw(self) -> float:
        """The robot's heading in radians (hinge z angle)."""
        return float(self.data.qpos[2])

    @property
    def goal_xy(self) -> np.ndarray:
        """The goal centre (a copy)."""
        return self.world.goal[self._index].copy()

    @property
    def obs_slices(self) -> dict[str, slice]:
        """Slices of the flat observation, by Safety Gym key."""
        return obs_layout(self.config.lidar_num_bins)

    def set_robot_pose(self, xy, yaw: float | None = None, *, zero_velocity: bool = True) -> None:
        """Put the robot body at ``xy`` (heading ``yaw`` radians, unchanged if None), with no keepout check.

        Velocities are zeroed unless ``zero_velocity=False``. The dense reward's
        previous distance is reset to the new pose, so teleporting earns nothing.
        """
        self.world.set_robot_pose(self._index, xy, yaw, zero_velocity)

    def set_goal(self, xy) -> None:
        """Move the goal centre to ``xy`` (no keepout check); the dense reward restarts from there."""
        self.world.set_goal(self._index, xy)

    def render(self):
        """``rgb_array``: an ``(render_size, render_size, 3)`` uint8 top-down frame (pure numpy); None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn(f"render() called with render_mode=None; pass render_mode='rgb_array' to {self._make}")
            return None
        if self._renderer is None:
            from .render import TopDownRenderer

            self._renderer = TopDownRenderer(self.layout, size=self.render_size)
        return self._renderer.draw(self.world.goal[self._index], self.config.goal_size, self.robot_xy, self.robot_yaw)

    def close(self) -> None:
        self._renderer = None


class PointGoalEnv(RobotView, gym.Env):
    """Safety-Gym Point-Goal with hazards (thesis §4.1): a :class:`PointGoalWorld` of one robot. See the module docstring.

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
        world: the :class:`PointGoalWorld` of one robot that it steps.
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
        self.world = PointGoalWorld(cfg, self.layout, 1)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (cfg.obs_dim,), dtype=np.float32)
        self._renderer = None
        self._needs_reset = True

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: robot pose and goal drawn with keepouts (or taken from ``options``).

        ``options`` may hold ``robot_xy`` (2,), ``robot_yaw`` (radians) and ``goal_xy`` (2,).
        """
        super().reset(seed=seed)
        obs, info = self.world.reset_robot(0, self.np_random, options)
        self._needs_reset = False
        return obs, info

    def _rng(self, i: int) -> np.random.Generator:
        return self.np_random

    def step(self, action):
        """One env step = ``physics_substeps`` MuJoCo steps; returns ``(obs, reward, terminated=False, truncated, info)``."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): the episode has not started or has ended (truncated)")
        if np.shape(action) != (2,):  # a scalar or a 1-element action would broadcast to both actuators
            raise ValueError(f"action must be 2 numbers (forward, turn) in [-1, 1], got shape {np.shape(action)}: {action!r}")
        act = self.world.actions[0]
        try:
            act[:] = action
        except (ValueError, TypeError):
            raise ValueError(f"action must be 2 numbers (forward, turn) in [-1, 1], got {action!r}") from None
        a0, a1 = act.tolist()
        if not (-1.0 <= a0 <= 1.0 and -1.0 <= a1 <= 1.0):  # rare path; NaN fails every comparison
            if not (math.isfinite(a0) and math.isfinite(a1)):
                act[:] = 0.0
                self.data.ctrl[:] = 0.0
                raise ValueError(f"action must be finite, got {action!r}")
            act[0], act[1] = max(-1.0, min(1.0, a0)), max(-1.0, min(1.0, a1))  # engine.py clips to ctrlrange
        obs, reward, cost, goal_met, done, failed, xy, goals = self.world.step(self._rng)
        truncated = bool(done[0])
        if truncated:
            self._needs_reset = True
        info = {"cost": float(cost[0]), "goal_met": bool(goal_met[0]), "robot_xy": xy[0], "goal_xy": goals[0]}
        if failed is not None and failed[0]:
            info["goal_resample_failed"] = True
        return obs[0], float(reward[0]), False, truncated, info

    # ------------------------------------------------------------------ pickling / copying
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


def _as_xy(name: str, xy) -> np.ndarray:
    try:
        a = np.asarray(xy, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (x, y) pair, got {xy!r}") from None
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (x, y) pair, got {xy!r}")
    return a
