"""N Point-Goal robots of one layout in one process: a native SB3 ``VecEnv`` (thesis §4.1).

:class:`PointGoalVecEnv` is the SB3 face of a :class:`~clsafe.envs.point_goal.PointGoalWorld` of
``n_envs`` robots, the world :class:`~clsafe.envs.point_goal.PointGoalEnv` is the gym face of with one
robot: the same physics, reward (Eq. 4.1), cost (Eq. 4.2), lidar and observation (the kernels of
:mod:`clsafe.envs.kernels`, over all robots at once). What this module adds is the VecEnv's side.

Semantics: those of SB3's ``DummyVecEnv`` over ``n_envs`` ``gym.make("clsafe/PointGoalK-v0")`` envs,
step for step and bit for bit (``tests/envs/test_vec_env.py`` checks it):

* auto-reset, with ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``;
* the same info keys (``cost``, ``goal_met``, ``robot_xy``, ``goal_xy``, ``goal_resample_failed``) and
  ``reset_infos``; rewards are float32 as ``DummyVecEnv``'s buffer (:attr:`PointGoalVecEnv.last_rewards`
  keeps the float64 ones);
* each robot has its own ``np_random`` (``seed()`` gives robot i ``seed + i`` at the next reset, as
  SB3's ``VecEnv.seed``), so the resets and goal draws are those of the gym envs;
* ``get_attr`` / ``set_attr`` / ``env_method`` reach a per-robot view with the gym env's attributes
  and methods (``layout``, ``config``, ``data``, ``robot_xy``, ``set_robot_pose``, ``set_goal``, ``render``...);
* ``render()`` tiles the robots' top-down frames (``render_mode="rgb_array"``).

Bad input: ``n_envs < 1``, a non-integer ``layout_seed``, actions not of shape ``(n_envs, 2)`` and
non-finite actions raise ``ValueError`` naming the field and the fix; a non-finite action is
refused before any robot is stepped, so it never reaches MuJoCo.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from .config import EnvConfig, resolve_config
from .kernels import HAVE_NUMBA
from .layout import Layout
from .placement import make_layout
from .point_goal import PointGoalWorld, RobotView

__all__ = ["PointGoalVecEnv", "make_vec_env", "HAVE_NUMBA"]


class _EnvView(RobotView):
    """Robot ``i`` of a :class:`PointGoalVecEnv` seen as a gym env, for ``get_attr`` / ``env_method``.

    It has the :class:`~clsafe.envs.point_goal.PointGoalEnv` attributes and methods that do not
    step (stepping goes through the VecEnv); attributes set with ``set_attr`` live on the view.
    """

    _make = "make_vec_env"

    def __init__(self, venv: "PointGoalVecEnv", index: int) -> None:
        self._venv, self._index = venv, index
        self._renderer = None

    # shared, read-only
    world = property(lambda self: self._venv.world)
    layout = property(lambda self: self._venv.layout)
    config = property(lambda self: self._venv.config)
    layout_seed = property(lambda self: self._venv.layout_seed)
    render_mode = property(lambda self: self._venv.render_mode)
    render_size = property(lambda self: self._venv.render_size)
    action_space = property(lambda self: self._venv.action_space)
    observation_space = property(lambda self: self._venv.observation_space)
    unwrapped = property(lambda self: self)

    @property
    def metadata(self) -> dict:
        return self._venv.env_metadata

    @property
    def np_random(self) -> np.random.Generator:
        return self._venv._rng(self._index)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode on this robot alone, as ``PointGoalEnv.reset``: ``(obs, info)``.

        The VecEnv's next ``step`` continues from it (``evaluate`` starts each test episode so).
        """
        info = self._venv._reset_one(self._index, seed, options)
        self._venv.reset_infos[self._index] = info
        return self._venv._reset_obs[self._index].copy(), info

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
        compiled: True: the numba kernels; False: their Python source; None (default): numba when installed.
            Both give the same floats.
        **overrides: :class:`EnvConfig` fields to change, e.g. ``num_steps=200``.
    """

    def __init__(self, config: "EnvConfig | str | dict | None" = "PointGoal1", n_envs: int = 1, layout_seed: int = 0,
                 render_mode: str | None = None, render_size: int = 256, compiled: bool | None = None,
                 **overrides: Any) -> None:
        if compiled and not HAVE_NUMBA:
            raise ValueError("compiled=True needs numba (pip install -r requirements.txt); pass compiled=None or False")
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
        #: The :class:`PointGoalWorld` of ``n_envs`` robots that this VecEnv steps.
        self.world = PointGoalWorld(cfg, self.layout, n, compiled=compiled)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._started = np.zeros(n, dtype=bool)
        self._reset_obs = np.zeros((n, cfg.obs_dim), dtype=np.float32)  # each robot's last reset observation
        #: The last step's rewards as float64, the gym env's own floats (``step`` returns float32, as ``DummyVecEnv``).
        self.last_rewards = np.zeros(n)
        self._bind()
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        observation_space = gym.spaces.Box(-np.inf, np.inf, (cfg.obs_dim,), dtype=np.float32)
        super().__init__(n, observation_space, action_space)

    compiled = property(lambda self: self.world.compiled)
    model = property(lambda self: self.world.model)
    datas = property(lambda self: self.world.datas)

    # ------------------------------------------------------------------ plumbing
    def _bind(self) -> None:
        """The per-robot gym views (re-made after unpickling)."""
        self._views = [_EnvView(self, i) for i in range(self.world.n)]
        self._all_started = bool(self._started.all())

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_views", None)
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

    # ------------------------------------------------------------------ reset
    def _reset_one(self, i: int, seed: int | None = None, options: dict | None = None) -> dict:
        """:meth:`PointGoalEnv.reset` for robot ``i`` (same draws from its RNG); returns the reset info."""
        if seed is not None:
            self._rngs[i], _ = seeding.np_random(seed)
        self._reset_obs[i], info = self.world.reset_robot(i, self._rng(i), options)
        self._started[i] = True
        return info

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
        world = self.world
        if type(actions) is np.ndarray and actions.shape == (self.num_envs, 2) \
                and actions.dtype in (np.float32, np.float64):  # the usual case, checked and clipped in one pass
            if not self._all_started:
                self._check_started()
            if world.clip_actions(actions):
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
        world.clip_actions(a)

    def _check_started(self) -> None:
        if not self._started.all():
            raise RuntimeError("call reset() before step(): the robots have not started")
        self._all_started = True

    def step_wait(self) -> VecEnvStepReturn:
        """Step every robot (:meth:`PointGoalWorld.step`), then auto-reset the robots whose episode ended."""
        obs, reward, cost, goal_met, dones, failed, xy, goals = self.world.step(self._rng)
        n = self.num_envs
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
