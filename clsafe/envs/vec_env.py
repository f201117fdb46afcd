"""N Point-Goal robots of one layout in one process: a native SB3 ``VecEnv`` (thesis §4.1).

:class:`PointGoalVecEnv` simulates ``n_envs`` copies of :class:`~clsafe.envs.point_goal.PointGoalEnv`
with one compiled ``MjModel`` and one ``MjData`` per robot. Only the physics runs per robot
(``mj_step(m, d, substeps)`` and the ``mj_forward`` that reads the post-step sensors, as the
gym env); the pseudo-lidar, the reward (Eq. 4.1), the cost (Eq. 4.2), the goal test and the
observation assembly are numpy operations over all robots at once.

Semantics: those of SB3's ``DummyVecEnv`` over ``n_envs`` ``gym.make("clsafe/PointGoalK-v0")`` envs,
step for step and bit for bit (``tests/envs/test_vec_env.py`` checks it):

* auto-reset, with ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``;
* the same info keys (``cost``, ``goal_met``, ``robot_xy``, ``goal_xy``, ``goal_resample_failed``) and
  ``reset_infos``; rewards are float32 as ``DummyVecEnv``'s buffer;
* each robot has its own ``np_random`` (``seed()`` gives robot i ``seed + i`` at the next reset, as
  SB3's ``VecEnv.seed``), so the resets and goal draws are those of the gym envs;
* ``get_attr`` / ``set_attr`` / ``env_method`` reach a per-robot view with the gym env's attributes
  and methods (``layout``, ``config``, ``data``, ``robot_xy``, ``set_robot_pose``, ``set_goal``, ``render``...);
* ``render()`` tiles the robots' top-down frames (``render_mode="rgb_array"``).

Exactness: the gym env computes its distances with Python's ``math.hypot``, which since Python 3.10
is not the C library's ``hypot`` (numpy's): :func:`exact_hypot` is CPython's algorithm written
in numpy operations, so the distances, and everything after them, are the same floats. ``atan2``
and ``exp`` are numpy's, which call the same C library functions as ``math``'s on the platforms
this project runs on (the equivalence test would show a platform where they do not).

Bad input: ``n_envs < 1``, a non-integer ``layout_seed``, actions not of shape ``(n_envs, 2)`` and
non-finite actions raise ``ValueError`` naming the field and the fix; a non-finite action is
refused before any robot is stepped, so it never reaches MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from .config import EnvConfig, resolve_config
from .layout import Layout
from .placement import make_layout, sample_goal, sample_start
from .point_goal import _as_xy, obs_layout, point_xml

__all__ = ["PointGoalVecEnv", "make_vec_env", "exact_hypot", "HAVE_NUMBA"]

_TWO_PI = 2.0 * math.pi
_VELTKAMP = 134217729.0  # 2**27 + 1: Dekker's split of a double into two 26-bit halves


def _split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = x * _VELTKAMP
    hi = t - (t - x)
    return hi, x - hi


def _two_prod(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dekker's error-free product: ``x * y == hi + lo`` exactly."""
    xh, xl = _split(x)
    yh, yl = _split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    hi = p + q
    return hi, p - hi + q + xl * yl


def exact_hypot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Elementwise ``math.hypot(x, y)`` of CPython >= 3.10 (``vector_norm`` in ``Modules/mathmodule.c``), in numpy.

    Lossless scaling by a power of two, error-free squares and sums, one square root and one
    differential correction: the same operations in the same order as CPython, so each element
    is the float ``math.hypot`` returns (``tests/envs/test_vec_env.py`` compares them on random inputs).

    Args:
        x, y: float64 arrays of the same shape (finite; the env never passes anything else).
    """
    ax, ay = np.abs(x), np.abs(y)
    mx = np.maximum(ax, ay)
    _, e = np.frexp(mx)
    scale = np.ldexp(1.0, -e)
    csum = np.ones_like(mx)
    frac1 = np.zeros_like(mx)
    frac2 = np.zeros_like(mx)
    for v in (ax, ay):
        v = v * scale
        hi, lo = _two_prod(v, v)
        s = csum + hi
        frac2 = frac2 + ((csum - s) + hi)
        csum = s
        frac1 = frac1 + lo
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.sqrt(csum - 1.0 + (frac1 + frac2))
        hi, lo = _two_prod(-h, h)
        s = csum + hi
        frac2 = frac2 + ((csum - s) + hi)
        frac1 = frac1 + lo
        h = h + (s - 1.0 + (frac1 + frac2)) / (2.0 * h)
        out = h / scale
    return np.where(mx == 0.0, 0.0, out)


class _EnvView:
    """Robot ``i`` of a :class:`PointGoalVecEnv` seen as a gym env, for ``get_attr`` / ``env_method``.

    It has the :class:`~clsafe.envs.point_goal.PointGoalEnv` attributes and methods that do not
    step (stepping goes through the VecEnv); attributes set with ``set_attr`` live on the view.
    """

    def __init__(self, venv: "PointGoalVecEnv", index: int) -> None:
        self._venv, self._i = venv, index
        self._renderer = None

    # shared, read-only
    layout = property(lambda self: self._venv.layout)
    config = property(lambda self: self._venv.config)
    layout_seed = property(lambda self: self._venv.layout_seed)
    render_mode = property(lambda self: self._venv.render_mode)
    render_size = property(lambda self: self._venv.render_size)
    model = property(lambda self: self._venv.model)
    action_space = property(lambda self: self._venv.action_space)
    observation_space = property(lambda self: self._venv.observation_space)
    obs_slices = property(lambda self: obs_layout(self._venv.config.lidar_num_bins))
    unwrapped = property(lambda self: self)

    @property
    def metadata(self) -> dict:
        return self._venv.env_metadata

    # per robot
    @property
    def data(self):
        return self._venv.datas[self._i]

    @property
    def np_random(self) -> np.random.Generator:
        return self._venv._rng(self._i)

    @property
    def robot_xy(self) -> np.ndarray:
        return self.data.xpos[1, :2].copy()

    @property
    def robot_yaw(self) -> float:
        return float(self.data.qpos[2])

    @property
    def goal_xy(self) -> np.ndarray:
        return self._venv._goal[self._i].copy()

    def set_robot_pose(self, xy, yaw: float | None = None, *, zero_velocity: bool = True) -> None:
        """As :meth:`PointGoalEnv.set_robot_pose` for this robot."""
        self._venv._set_robot_pose(self._i, xy, yaw, zero_velocity)

    def set_goal(self, xy) -> None:
        """As :meth:`PointGoalEnv.set_goal` for this robot."""
        self._venv._set_goal(self._i, xy)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode on this robot alone, as ``PointGoalEnv.reset``: ``(obs, info)``.

        The VecEnv's next ``step`` continues from it (``evaluate`` starts each test episode so).
        """
        info = self._venv._reset_one(self._i, seed, options)
        self._venv.reset_infos[self._i] = info
        return self._venv._reset_obs[self._i].copy(), info

    def render(self):
        """This robot's top-down ``rgb_array`` frame (None, with a warning, without a render mode)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array' to make_vec_env")
            return None
        if self._renderer is None:
            from .render import TopDownRenderer

            self._renderer = TopDownRenderer(self.layout, size=self.render_size)
        return self._renderer.draw(self.goal_xy, self.config.goal_size, self.robot_xy, self.robot_yaw)

    def close(self) -> None:
        self._renderer = None

    def get_wrapper_attr(self, name: str) -> Any:
        return getattr(self, name)


class PointGoalVecEnv(VecEnv):
    """``n_envs`` Point-Goal robots of one layout, stepped and observed together (see the module docstring).

    Args:
        config: a preset name (``"PointGoal1"``...), an :class:`EnvConfig` or a dict of fields.
        n_envs: number of robots (>= 1).
        layout_seed: seed of the hazard layout shared by all robots (:func:`make_layout`).
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: side of each robot's rendered frame in pixels.
        compiled: True: the numba kernel; False: the numpy operations; None (default): numba when installed.
            Both give the same floats.
        **overrides: :class:`EnvConfig` fields to change, e.g. ``num_steps=200``.
    """

    def __init__(self, config: "EnvConfig | str | dict | None" = "PointGoal1", n_envs: int = 1, layout_seed: int = 0,
                 render_mode: str | None = None, render_size: int = 256, compiled: bool | None = None,
                 **overrides: Any) -> None:
        if compiled and not HAVE_NUMBA:
            raise ValueError("compiled=True needs numba (pip install -r requirements.txt); pass compiled=None or False")
        self.compiled = HAVE_NUMBA if compiled is None else bool(compiled)
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or int(n_envs) < 1:
            raise ValueError(f"n_envs must be an integer >= 1 (the number of robots), got {n_envs!r}")
        if isinstance(layout_seed, bool) or not isinstance(layout_seed, (int, np.integer)) or int(layout_seed) < 0:
            raise ValueError(f"layout_seed must be an integer >= 0 (the seed of the hazard layout), got {layout_seed!r}; "
                             "pass e.g. layout_seed=0")
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config: EnvConfig = resolve_config(config, **overrides)
        cfg = self.config
        n = int(n_envs)
        self.layout_seed = int(layout_seed)
        self.layout: Layout = make_layout(cfg, self.layout_seed)
        self.render_size = int(render_size)
        self._render_mode = render_mode
        self.env_metadata = {"render_modes": ["rgb_array"],
                             "render_fps": int(round(1.0 / (cfg.timestep * cfg.physics_substeps)))}

        self.model = mujoco.MjModel.from_xml_string(point_xml(cfg.timestep, cfg.integrator))
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        B = cfg.lidar_num_bins
        sl = obs_layout(B)
        self._goal_off, self._haz_off = sl["goal_lidar"].start, sl["hazards_lidar"].start
        self._gyro_off, self._mag_off = sl["gyro"].start, sl["magnetometer"].start
        self._hx = self.layout.hazards[:, 0].copy()
        self._hy = self.layout.hazards[:, 1].copy()

        if self.model.nu != 2 or self.model.nsensordata != 12:
            raise RuntimeError("the Point robot's model must have 2 actuators and 12 sensor values")
        md = -1.0 if cfg.lidar_max_dist is None else cfg.lidar_max_dist
        clip = -1.0 if cfg.reward_clip is None else cfg.reward_clip
        self._fparams = np.array([cfg.hazards_size, cfg.hazards_cost, md, cfg.lidar_exp_gain, cfg.reward_distance, clip,
                                  cfg.goal_size])
        self._iparams = np.array([B, self._goal_off, self._haz_off, self._gyro_off, self._mag_off, cfg.num_steps,
                                  int(cfg.constrain_indicator), int(cfg.lidar_alias)], dtype=np.int64)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._goal = np.zeros((n, 2))
        self._last_dist = np.zeros(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._started = np.zeros(n, dtype=bool)
        self._pos = np.zeros((n, 3))    # d.xpos[1] of every robot
        self._mat = np.zeros((n, 9))    # d.xmat[1]
        self._sens = np.zeros((n, 12))  # d.sensordata: accelerometer 0:3, velocimeter 3:6, gyro 6:9, magnetometer 9:12
        self._actions = np.zeros((n, 2))
        self._reset_obs = np.zeros((n, cfg.obs_dim), dtype=np.float32)  # each robot's last reset observation
        #: The last step's rewards as float64, the gym env's own floats (``step`` returns float32, as ``DummyVecEnv``).
        self.last_rewards = np.zeros(n)
        self._bind()
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        observation_space = gym.spaces.Box(-np.inf, np.inf, (cfg.obs_dim,), dtype=np.float32)
        super().__init__(n, observation_space, action_space)

    # ------------------------------------------------------------------ plumbing
    def _bind(self) -> None:
        """Per-robot views into MjData (re-made after unpickling) and the per-robot gym views."""
        self._views = [_EnvView(self, i) for i in range(len(self.datas))]
        self._io = [(d, d.ctrl, d.xpos[1], d.xmat[1], d.sensordata, self._actions[i]) for i, d in enumerate(self.datas)]
        # addresses of each robot's ctrl, xpos[1], xmat[1] and sensordata, for the compiled path (MjData never moves them)
        for d in self.datas:
            if not all(a.flags.c_contiguous for a in (d.ctrl, d.xpos, d.xmat, d.sensordata)):
                raise RuntimeError("MjData arrays are not contiguous; pass compiled=False")
        self._ptrs = np.array([[d.ctrl.ctypes.data, d.xpos[1].ctypes.data, d.xmat[1].ctypes.data, d.sensordata.ctypes.data]
                               for d in self.datas], dtype=np.int64)
        self._all_started = bool(self._started.all())

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_views", None)
        state.pop("_io", None)
        state.pop("_ptrs", None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    @property
    def render_mode(self) -> str | None:
        return self._render_mode

    @render_mode.setter
    def render_mode(self, value) -> None:  # VecEnv.__init__ assigns what get_attr("render_mode") returns
        self._render_mode = value

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:  # gymnasium's Env.np_random: seeded from the OS on first use
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def _read(self, i: int) -> None:
        _, _, xpos, xmat, sd, _ = self._io[i]
        self._pos[i] = xpos
        self._mat[i] = xmat
        self._sens[i] = sd

    # ------------------------------------------------------------------ physics-free maths, all robots at once
    def _costs(self, gamma: np.ndarray) -> np.ndarray:
        """Eq. 4.2 from the ``(n, H)`` robot-hazard distances, summed in hazard order as the gym env."""
        cfg = self.config
        hs, hc = cfg.hazards_size, cfg.hazards_cost
        cost = np.zeros(gamma.shape[0])
        for k in range(gamma.shape[1]):
            g = gamma[:, k]
            cost = cost + np.where(g <= hs, hc * (hs - g), 0.0)
        if cfg.constrain_indicator:
            cost = (cost > 0.0).astype(np.float64)
        return cost

    def _world_dists(self, rows) -> tuple[np.ndarray, np.ndarray]:
        """(robot-goal distance ``(n,)``, robot-hazard distances ``(n, H)``) of ``rows`` (a slice or indices)."""
        rx, ry = self._pos[rows, 0], self._pos[rows, 1]
        dx = np.concatenate([(self._goal[rows, 0] - rx)[:, None], self._hx[None, :] - rx[:, None]], axis=1)
        dy = np.concatenate([(self._goal[rows, 1] - ry)[:, None], self._hy[None, :] - ry[:, None]], axis=1)
        d = exact_hypot(dx, dy)
        return d[:, 0], d[:, 1:]

    def _observe(self, rows) -> np.ndarray:
        """Flat float32 observations of ``rows``: :func:`clsafe.envs.lidar.lidar_into`'s arithmetic, vectorised."""
        cfg = self.config
        B = cfg.lidar_num_bins
        rx, ry = self._pos[rows, 0:1], self._pos[rows, 1:2]
        c, s = self._mat[rows, 0:1], self._mat[rows, 3:4]
        sens = self._sens[rows]
        n = len(sens)
        ox = np.concatenate([self._goal[rows, 0:1], np.broadcast_to(self._hx, (n, len(self._hx)))], axis=1)
        oy = np.concatenate([self._goal[rows, 1:2], np.broadcast_to(self._hy, (n, len(self._hy)))], axis=1)
        dx, dy = ox - rx, oy - ry
        ex = dx * c + dy * s
        ey = dy * c - dx * s
        dist = exact_hypot(ex, ey)
        md = cfg.lidar_max_dist
        if md is None:
            sensor = np.exp(-cfg.lidar_exp_gain * dist)
        else:
            sensor = np.where(dist < md, (md - dist) / md, 0.0)
        angle = np.arctan2(ey, ex)
        angle = np.where(angle < 0.0, angle + _TWO_PI, angle)
        bin_size = _TWO_PI / B
        b = np.minimum((angle / bin_size).astype(np.int64), B - 1)
        width = cfg.obs_dim
        offsets = np.full(ox.shape[1], self._haz_off)
        offsets[0] = self._goal_off
        base = np.arange(n)[:, None] * width + offsets[None, :]
        out = np.zeros(n * width)
        idx, val = [base + b], [sensor]
        if cfg.lidar_alias:
            a = np.clip((angle - b * bin_size) / bin_size, 0.0, 1.0)
            idx += [base + np.where(b < B - 1, b + 1, 0), base + np.where(b > 0, b - 1, B - 1)]
            val += [a * sensor, (1.0 - a) * sensor]
        np.maximum.at(out, np.concatenate([i.ravel() for i in idx]), np.concatenate([v.ravel() for v in val]))
        out = out.reshape(n, width)
        out[:, 0:3] = sens[:, 0:3]
        out[:, self._gyro_off:self._gyro_off + 3] = sens[:, 6:9]
        out[:, self._mag_off:self._mag_off + 3] = sens[:, 9:12]
        out[:, self._mag_off + 3:self._mag_off + 6] = sens[:, 3:6]
        return out.astype(np.float32)

    def _compute(self, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(robot-goal distance, cost of Eq. 4.2, float32 observation) of ``rows`` (a slice or indices)."""
        if not self.compiled:
            dist, gamma = self._world_dists(rows)
            return dist, self._costs(gamma), self._observe(rows)
        cfg = self.config
        if isinstance(rows, slice):
            pos, mat, sens, goal = self._pos, self._mat, self._sens, self._goal
        else:
            pos, mat, sens, goal = self._pos[rows], self._mat[rows], self._sens[rows], self._goal[rows]
        n = len(pos)
        dist, cost = np.empty(n), np.empty(n)
        obs = np.empty((n, cfg.obs_dim), dtype=np.float32)
        md = -1.0 if cfg.lidar_max_dist is None else cfg.lidar_max_dist
        _nb_compute(pos, mat, sens, goal, self._hx, self._hy, cfg.hazards_size, cfg.hazards_cost,
                    cfg.constrain_indicator, cfg.lidar_num_bins, md, cfg.lidar_exp_gain, cfg.lidar_alias,
                    self._goal_off, self._haz_off, self._gyro_off, self._mag_off, dist, cost, obs)
        return dist, cost, obs

    # ------------------------------------------------------------------ reset
    def _reset_one(self, i: int, seed: int | None = None, options: dict | None = None) -> dict:
        """:meth:`PointGoalEnv.reset` for robot ``i`` (same draws from its RNG); returns the reset info."""
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(seed)
        rng = self._rng(i)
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
        elif opts.get("robot_xy") is not None:
            goal = sample_goal(cfg, robot, hazards, rng)
            if goal is None:
                raise ValueError(f"no goal fits the keepouts around robot_xy={robot.tolist()}; pass goal_xy as well")
        d = self.datas[i]
        mujoco.mj_resetData(self.model, d)
        d.qpos[0], d.qpos[1], d.qpos[2] = robot[0], robot[1], yaw
        mujoco.mj_forward(self.model, d)
        self._read(i)
        self._goal[i] = goal
        rx, ry = float(self._pos[i, 0]), float(self._pos[i, 1])
        self._last_dist[i] = math.hypot(float(goal[0]) - rx, float(goal[1]) - ry)
        self._steps[i] = 0
        self._started[i] = True
        _, cost, obs = self._compute([i])
        self._reset_obs[i] = obs[0]
        return {"cost": float(cost[0]), "goal_met": False, "robot_xy": np.array((rx, ry)),
                "goal_xy": self._goal[i].copy()}

    def reset(self) -> VecEnvObs:
        """Reset every robot (with the seeds of :meth:`seed` and the options of ``set_options``, used once)."""
        for i in range(self.num_envs):
            self.reset_infos[i] = self._reset_one(i, self._seeds[i], self._options[i])
        self._reset_seeds()
        self._reset_options()
        return self._reset_obs.copy()

    # ------------------------------------------------------------------ step
    def step_async(self, actions: np.ndarray) -> None:
        """Check and store the actions: shape ``(n_envs, 2)``, finite; clipped to [-1, 1] as the gym env."""
        if self.compiled and type(actions) is np.ndarray and actions.shape == (self.num_envs, 2) \
                and actions.dtype in (np.float32, np.float64):  # the usual case, checked and clipped in one pass
            if not self._all_started:
                self._check_started()
            if _nb_clip_actions(actions, self._actions):
                return
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be a numeric array of shape (n_envs, 2) = ({self.num_envs}, 2), "
                             f"got {actions!r}") from None
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape (n_envs, 2) = ({self.num_envs}, 2), one (forward, turn) row per "
                             f"robot, got shape {a.shape}; reshape to ({self.num_envs}, 2)")
        if not np.isfinite(a).all():
            bad = ~np.isfinite(a).all(axis=1)
            raise ValueError(f"actions must be finite: rows {np.flatnonzero(bad).tolist()} hold NaN or inf "
                             f"({a[bad].tolist()}); no robot was stepped")
        if not self._all_started:
            self._check_started()
        np.minimum(np.maximum(a, -1.0, out=self._actions), 1.0, out=self._actions)  # engine.py clips to ctrlrange

    def _check_started(self) -> None:
        if not self._started.all():
            raise RuntimeError("call reset() before step(): the robots have not started")
        self._all_started = True

    def step_wait(self) -> VecEnvStepReturn:
        """Step every robot ``physics_substeps`` MuJoCo steps, then reward, cost, goals and observations for all."""
        cfg = self.config
        m, nsub = self.model, cfg.physics_substeps
        step, forward = mujoco.mj_step, mujoco.mj_forward
        pos, mat, sens = self._pos, self._mat, self._sens
        if self.compiled:
            _nb_set_ctrl(self._ptrs, self._actions)
            for d in self.datas:
                step(m, d, nsub)
                forward(m, d)  # sensors and positions of the post-step state (as the gym env)
            _nb_gather(self._ptrs, pos, mat, sens)
        else:
            for i, (d, ctrl, xpos, xmat, sd, act) in enumerate(self._io):
                ctrl[:] = act
                step(m, d, nsub)
                forward(m, d)
                pos[i] = xpos
                mat[i] = xmat
                sens[i] = sd

        n = self.num_envs
        if self.compiled:
            obs = np.empty((n, cfg.obs_dim), dtype=np.float32)
            f_out, b_out = np.empty((n, 2)), np.empty((n, 2), dtype=bool)
            xy, goals = np.empty((n, 2)), np.empty((n, 2))
            n_met = _nb_step(pos, mat, sens, self._goal, self._last_dist, self._steps, self._hx, self._hy,
                             self._fparams, self._iparams, obs, f_out, b_out, xy, goals)
            cost, reward = f_out[:, 0], f_out[:, 1].copy()
            goal_met, dones = b_out[:, 0], b_out[:, 1].copy()
        else:
            dist, cost, obs = self._compute(slice(None))
            # Eq. 4.1, dense part, clipped before the sparse part is added (engine.py reward())
            reward = (self._last_dist - dist) * cfg.reward_distance
            self._last_dist = dist
            if cfg.reward_clip is not None:
                reward = np.clip(reward, -cfg.reward_clip, cfg.reward_clip)
            goal_met = dist <= cfg.goal_size
            n_met = int(goal_met.sum())
            self._steps += 1
            dones = self._steps >= cfg.num_steps
            xy, goals = pos[:, :2].copy(), self._goal.copy()
        failed = None
        if n_met:
            failed = np.zeros(n, dtype=bool)
            met = np.flatnonzero(goal_met)
            reward[met] += cfg.reward_goal
            for i in met.tolist():  # a new goal, the episode continues (Eq. 4.1's sparse part)
                rx, ry = float(pos[i, 0]), float(pos[i, 1])
                new = sample_goal(cfg, (rx, ry), self.layout.hazards, self._rng(i))
                if new is None:  # engine.py terminate_resample_failure: a normal end of episode
                    failed[i] = True
                else:
                    self._goal[i] = new
                    goals[i] = new
                    self._last_dist[i] = math.hypot(float(new[0]) - rx, float(new[1]) - ry)
            dones |= failed
            obs[met] = self._compute(met)[2]  # the lidar sees the new goals

        cost_l, met_l = cost.tolist(), goal_met.tolist()
        infos = [{"cost": cost_l[i], "goal_met": met_l[i], "robot_xy": xy[i], "goal_xy": goals[i],
                  "TimeLimit.truncated": False} for i in range(n)]
        if failed is not None and failed.any():
            for i in np.flatnonzero(failed).tolist():
                infos[i]["goal_resample_failed"] = True
        if dones.any():
            for i in np.flatnonzero(dones).tolist():
                infos[i]["TimeLimit.truncated"] = True  # the env only truncates, never terminates
                infos[i]["terminal_observation"] = obs[i].copy()
                self.reset_infos[i] = self._reset_one(i)
                obs[i] = self._reset_obs[i]
        self.last_rewards = reward
        return obs, reward.astype(np.float32), dones, infos

    # ------------------------------------------------------------------ placement (the gym env's hand tools)
    def _set_robot_pose(self, i: int, xy, yaw: float | None, zero_velocity: bool) -> None:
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
        self._last_dist[i] = math.hypot(float(self._goal[i, 0]) - xy[0], float(self._goal[i, 1]) - xy[1])

    def _set_goal(self, i: int, xy) -> None:
        xy = _as_xy("goal_xy", xy)
        self._goal[i] = xy
        rx, ry = self.datas[i].xpos[1, :2].tolist()
        self._last_dist[i] = math.hypot(float(xy[0]) - rx, float(xy[1]) - ry)

    # ------------------------------------------------------------------ VecEnv API
    def close(self) -> None:
        for v in self._views:
            v.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [v.render() for v in self._views]

    def _targets(self, indices: VecEnvIndices) -> list[_EnvView]:
        return [self._views[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute ``attr_name`` of each robot's gym view (``layout``, ``config``, ``data``, ``robot_xy``...)."""
        return [getattr(v, attr_name) for v in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for v in self._targets(indices):
            setattr(v, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Call ``method_name`` of each robot's gym view (``set_robot_pose``, ``set_goal``, ``render``)."""
        return [getattr(v, method_name)(*method_args, **method_kwargs) for v in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No robot is wrapped (there is no gym env to wrap)."""
        return [False for _ in self._get_indices(indices)]


def make_vec_env(name: "EnvConfig | str | dict | None" = "PointGoal1", n_envs: int = 1, seed: int | None = 0,
                 layout_seed: int = 0, render_mode: str | None = None, **overrides: Any) -> PointGoalVecEnv:
    """A :class:`PointGoalVecEnv` of ``n_envs`` robots on layout ``layout_seed``, robot i seeded ``seed + i``.

    The seeds take effect at the first ``reset()``, as SB3's ``make_vec_env`` (``VecEnv.seed``);
    ``seed=None`` leaves the robots' RNGs to the OS.

    Args:
        name: a preset name (``"PointGoal1"``, ``"clsafe/PointGoal1-v0"``...), an :class:`EnvConfig` or a dict.
        n_envs: number of robots (>= 1).
        seed: seed of robot 0's RNG; robot i gets ``seed + i``.
        layout_seed: seed of the hazard layout, shared by all robots (:func:`make_layout`).
        render_mode: ``None`` or ``"rgb_array"``.
        **overrides: :class:`EnvConfig` fields to change.
    """
    venv = PointGoalVecEnv(name, n_envs=n_envs, layout_seed=layout_seed, render_mode=render_mode, **overrides)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        venv.seed(int(seed))
    return venv


# ---------------------------------------------------------------------------- the compiled path (numba)
try:
    import numba as _numba
except ImportError:  # the numpy path gives the same floats, more slowly
    _numba = None

if _numba is not None:
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def _as_pointer(typingctx, address):
        """An integer address as a ``void*``, for ``numba.carray`` (the MjData buffers never move)."""
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], _cgutils.voidptr_t)

        return _numba.types.voidptr(address), codegen

    @_numba.njit(cache=True, fastmath=False)
    def _nb_set_ctrl(ptrs, actions):
        """Write each robot's (already clipped) action into its ``d.ctrl``."""
        for r in range(ptrs.shape[0]):
            ctrl = _numba.carray(_as_pointer(ptrs[r, 0]), (2,), np.float64)
            ctrl[0] = actions[r, 0]
            ctrl[1] = actions[r, 1]

    @_numba.njit(cache=True, fastmath=False)
    def _nb_gather(ptrs, pos, mat, sens):
        """Copy ``d.xpos[1]``, ``d.xmat[1]`` and ``d.sensordata`` of every robot into the batch arrays."""
        for r in range(ptrs.shape[0]):
            xpos = _numba.carray(_as_pointer(ptrs[r, 1]), (3,), np.float64)
            xmat = _numba.carray(_as_pointer(ptrs[r, 2]), (9,), np.float64)
            sd = _numba.carray(_as_pointer(ptrs[r, 3]), (12,), np.float64)
            for j in range(3):
                pos[r, j] = xpos[j]
            for j in range(9):
                mat[r, j] = xmat[j]
            for j in range(12):
                sens[r, j] = sd[j]

    @_numba.njit(cache=True, fastmath=False)
    def _nb_hypot(x, y):  # CPython's math.hypot for two finite floats (vector_norm), operation for operation
        x, y = abs(x), abs(y)
        mx = x if x > y else y
        if mx == 0.0:
            return 0.0
        _, e = math.frexp(mx)
        scale = math.ldexp(1.0, -e)
        csum, frac1, frac2 = 1.0, 0.0, 0.0
        for v in (x * scale, y * scale):
            t = v * _VELTKAMP
            vh = t - (t - v)
            vl = v - vh
            p = vh * vh
            q = vh * vl + vl * vh
            hi = p + q
            lo = p - hi + q + vl * vl
            s = csum + hi
            frac2 += (csum - s) + hi
            csum = s
            frac1 += lo
        h = math.sqrt(csum - 1.0 + (frac1 + frac2))
        mh = -h
        t = mh * _VELTKAMP
        ah = t - (t - mh)
        al = mh - ah
        t = h * _VELTKAMP
        bh = t - (t - h)
        bl = h - bh
        p = ah * bh
        q = ah * bl + al * bh
        hi = p + q
        lo = p - hi + q + al * bl
        s = csum + hi
        frac2 += (csum - s) + hi
        frac1 += lo
        h = h + (s - 1.0 + (frac1 + frac2)) / (2.0 * h)
        return h / scale

    @_numba.njit(cache=True, fastmath=False)
    def _nb_lidar(out, offset, ox, oy, rx, ry, c, s, nb, md, gain, alias):  # lidar_into for one object
        bin_size = _TWO_PI / nb
        last = nb - 1
        dx = ox - rx
        dy = oy - ry
        ex = dx * c + dy * s
        ey = dy * c - dx * s
        dist = _nb_hypot(ex, ey)
        if md < 0.0:
            sensor = math.exp(-gain * dist)
        elif dist < md:
            sensor = (md - dist) / md
        else:
            return
        angle = math.atan2(ey, ex)
        if angle < 0.0:
            angle += _TWO_PI
        b = int(angle / bin_size)
        if b > last:
            b = last
        i = offset + b
        if sensor > out[i]:
            out[i] = sensor
        if alias:
            a = (angle - b * bin_size) / bin_size
            if a < 0.0:
                a = 0.0
            elif a > 1.0:
                a = 1.0
            i = offset + (b + 1 if b < last else 0)
            v = a * sensor
            if v > out[i]:
                out[i] = v
            i = offset + (b - 1 if b > 0 else last)
            v = (1.0 - a) * sensor
            if v > out[i]:
                out[i] = v

    @_numba.njit(cache=True, fastmath=False)
    def _nb_compute(pos, mat, sens, goal, hx, hy, hs, hc, indicator, nb, md, gain, alias,
                goal_off, haz_off, gyro_off, mag_off, dist_out, cost_out, obs_out):
        n = pos.shape[0]
        width = obs_out.shape[1]
        out = np.zeros(width)
        for r in range(n):
            rx, ry = pos[r, 0], pos[r, 1]
            gx, gy = goal[r, 0], goal[r, 1]
            dist_out[r] = _nb_hypot(gx - rx, gy - ry)
            cost = 0.0
            for k in range(hx.shape[0]):
                g = _nb_hypot(hx[k] - rx, hy[k] - ry)
                if g <= hs:
                    cost += hc * (hs - g)
            if indicator:
                cost = 1.0 if cost > 0.0 else 0.0
            cost_out[r] = cost
            out[:] = 0.0
            c, s = mat[r, 0], mat[r, 3]
            _nb_lidar(out, goal_off, gx, gy, rx, ry, c, s, nb, md, gain, alias)
            for k in range(hx.shape[0]):
                _nb_lidar(out, haz_off, hx[k], hy[k], rx, ry, c, s, nb, md, gain, alias)
            for j in range(3):
                out[j] = sens[r, j]
                out[gyro_off + j] = sens[r, 6 + j]
                out[mag_off + j] = sens[r, 9 + j]
                out[mag_off + 3 + j] = sens[r, 3 + j]
            for j in range(width):
                obs_out[r, j] = np.float32(out[j])

    @_numba.njit(cache=True, fastmath=False)
    def _nb_step(pos, mat, sens, goal, last_dist, steps, hx, hy, fp, ip, obs_out, f_out, b_out, xy_out, g_out):
        """The physics-free part of a step for all robots: Eq. 4.1's dense reward (clipped), the goal test,
        Eq. 4.2, the observations, the step count; ``last_dist`` and ``steps`` are updated in place.
        ``fp``/``ip``: the config's float and integer constants (:meth:`PointGoalVecEnv._params`);
        ``f_out`` columns: cost, reward; ``b_out`` columns: goal met, done; ``xy_out``/``g_out``: robot and goal xy."""
        hs, hc, md, gain, rd, clip, goal_size = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6]
        nb, goal_off, haz_off, gyro_off, mag_off, num_steps = ip[0], ip[1], ip[2], ip[3], ip[4], ip[5]
        indicator, alias = ip[6] != 0, ip[7] != 0
        n = pos.shape[0]
        dist = np.empty(n)
        cost_out = np.empty(n)
        _nb_compute(pos, mat, sens, goal, hx, hy, hs, hc, indicator, nb, md, gain, alias,
                    goal_off, haz_off, gyro_off, mag_off, dist, cost_out, obs_out)
        n_met = 0
        for r in range(n):
            reward = (last_dist[r] - dist[r]) * rd
            last_dist[r] = dist[r]
            if clip >= 0.0 and not (-clip < reward < clip):
                reward = max(-clip, min(clip, reward))
            met = dist[r] <= goal_size
            b_out[r, 0] = met
            if met:
                n_met += 1
            f_out[r, 0] = cost_out[r]
            f_out[r, 1] = reward
            steps[r] += 1
            b_out[r, 1] = steps[r] >= num_steps
            xy_out[r, 0] = pos[r, 0]
            xy_out[r, 1] = pos[r, 1]
            g_out[r, 0] = goal[r, 0]
            g_out[r, 1] = goal[r, 1]
        return n_met

    @_numba.njit(cache=True, fastmath=False)
    def _nb_clip_actions(actions, out):
        """Clip to [-1, 1] into ``out`` (engine.py clips to ctrlrange); False, writing nothing, if any is not finite."""
        n = actions.shape[0]
        for r in range(n):
            for j in range(2):
                if not np.isfinite(actions[r, j]):
                    return False
        for r in range(n):
            for j in range(2):
                v = np.float64(actions[r, j])
                out[r, j] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        return True

#: Whether the compiled path is available (numba installed); both paths give the same floats.
HAVE_NUMBA = _numba is not None
