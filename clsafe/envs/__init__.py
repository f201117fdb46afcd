"""The Point-Goal world with hazards (thesis §4.1): configs, layouts, the environment.

Importing this package pulls in numpy and gymnasium only; ``mujoco`` and numba (the
kernels of :mod:`clsafe.envs.kernels`) are imported when an environment is built
(:func:`make_env`, ``gym.make``), so
:mod:`clsafe.support` and the notebooks can use :func:`make_layout` and
:class:`Layout` without the simulator.

Public API::

    from clsafe.envs import EnvConfig, PRESETS, make_layout, make_env

    layout = make_layout("PointGoal1", layout_seed=0)       # pure numpy
    env = make_env("PointGoal1", layout_seed=0)              # == env.unwrapped.layout above
    env = gymnasium.make("clsafe/PointGoal1-v0", layout_seed=0, hazards_cost=1.0)
    venv = make_vec_env("PointGoal1", n_envs=16, seed=0, layout_seed=0)   # SB3 VecEnv, one process

Gym ids ``clsafe/PointGoal{1,2,3}-v0`` are registered on import (thesis
Environment-1/2/3, Table 5.1 and Fig. 4.1). See :mod:`clsafe.envs.point_goal`
for the physics, reward, cost and observation semantics: they are written once, in
``PointGoalWorld``, of which the gym env is a view of one robot and the VecEnv of N.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from .config import INTEGRATORS, PRESETS, EnvConfig, resolve_config
from .layout import Layout
from .lidar import pseudo_lidar
from .placement import LayoutError, make_layout

__all__ = [
    "EnvConfig", "PRESETS", "INTEGRATORS", "resolve_config", "Layout", "LayoutError", "make_layout", "make_env",
    "pseudo_lidar", "draw_layout", "PointGoalEnv", "ENV_IDS", "PointGoalVecEnv", "make_vec_env",
]

#: Gymnasium ids registered by this package, by preset name.
ENV_IDS = {name: f"clsafe/{name}-v0" for name in PRESETS}


def make_env(config: "EnvConfig | str | dict | None" = "PointGoal1", layout_seed: int = 0,
             render_mode: str | None = None, **overrides: Any):
    """Build the bare :class:`~clsafe.envs.point_goal.PointGoalEnv` (no gymnasium wrappers, so nothing slows the hot path).

    The env truncates itself after ``num_steps`` steps. ``gymnasium.make`` of the
    registered ids gives the same env inside gymnasium's usual
    ``OrderEnforcing``/``PassiveEnvChecker`` wrappers.
    """
    from .point_goal import PointGoalEnv

    return PointGoalEnv(config, layout_seed=layout_seed, render_mode=render_mode, **overrides)


def make_vec_env(name: "EnvConfig | str | dict | None" = "PointGoal1", n_envs: int = 1, seed: int | None = 0,
                 layout_seed: int = 0, render_mode: str | None = None, **overrides: Any):
    """``n_envs`` robots of one layout as one SB3 VecEnv, robot i seeded ``seed + i``
    (:func:`clsafe.envs.vec_env.make_vec_env`; same steps as a ``DummyVecEnv`` of :func:`make_env` envs)."""
    from .vec_env import make_vec_env as _make

    return _make(name, n_envs=n_envs, seed=seed, layout_seed=layout_seed, render_mode=render_mode, **overrides)


def draw_layout(layout: Layout, **kwargs):
    """Top-down uint8 RGB image of a layout (see :func:`clsafe.envs.render.draw_layout`)."""
    from .render import draw_layout as _draw

    return _draw(layout, **kwargs)


def __getattr__(name: str):
    if name == "PointGoalEnv":  # lazy: importing it imports mujoco
        from .point_goal import PointGoalEnv

        return PointGoalEnv
    if name == "PointGoalVecEnv":  # lazy: imports mujoco and stable_baselines3
        from .vec_env import PointGoalVecEnv

        return PointGoalVecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register() -> None:
    for name, env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="clsafe.envs.point_goal:PointGoalEnv",
                kwargs={"config": name},
                max_episode_steps=None,  # the env truncates itself at num_steps (Safety Gym semantics)
                disable_env_checker=False,
            )


_register()
