"""Safety Gym's rejection sampling of object placements with keepouts (pure numpy).

This reimplements the placement rules of ``Engine.sample_layout``,
``Engine.draw_placement`` and ``Engine.sample_goal_position`` in
openai/safety-gym ``safety_gym/envs/engine.py``:

* an object with keepout ``k`` is drawn uniformly from the extents shrunk by ``k``;
* a draw is valid when, for every object already placed with keepout ``k'``,
  the xy distance is at least ``k + k' + placements_margin``;
* each object gets up to :data:`PLACEMENT_TRIES` (100) draws; if one runs out the
  whole layout is started again, up to :data:`LAYOUT_TRIES` (10000) times;
* objects are placed in Safety Gym's order: robot, goal, hazards.

The thesis keeps the hazards fixed for an environment and re-draws only the
robot (and the goal) at each episode (§4.1.2: "The layout of the environment
is randomly initialized at the start of the training and it stays constant
throughout the episodes"). So :func:`make_layout` draws a *whole* Safety Gym
layout (robot, goal, hazards) from ``layout_seed`` and keeps its hazards -- the
hazards then have exactly Safety Gym's distribution, and the layout is
guaranteed to leave room for a robot and a goal -- while :func:`sample_start`
and :func:`sample_goal` draw the per-episode robot and goal against those fixed
hazards. The 100 draws of one object are made as one vectorised batch and the
first valid one is taken, which is the same distribution as drawing them one by
one (the random stream differs from Safety Gym's, which is immaterial).

Layout randomness comes from ``numpy.random.default_rng([layout_seed, hazards_num])``
and nothing else, so a layout depends only on the seed and the placement fields
(extents, keepouts, margin, ``hazards_num``, ``hazards_locations``) -- changing a cost or
reward weight never moves a hazard. A config at the edge of what fits can take
a while to be declared impossible (10000 restarts, as Safety Gym); clearly impossible
ones are refused at once by :class:`~clsafe.envs.config.EnvConfig`'s area bound.
"""

from __future__ import annotations

import numpy as np

from .config import EnvConfig, resolve_config
from .layout import Layout

__all__ = ["make_layout", "sample_start", "sample_goal", "LayoutError", "PLACEMENT_TRIES", "LAYOUT_TRIES"]

#: Draws per object before the layout is restarted (engine.py ``sample_layout``: ``range(100)``).
PLACEMENT_TRIES = 100
#: Layout restarts before giving up (engine.py ``build_layout`` / ``build_goal_position``: ``range(10000)``).
LAYOUT_TRIES = 10000


class LayoutError(ValueError):
    """No placement satisfying the keepouts was found within the bounded number of tries."""


def _draw(rng: np.random.Generator, extents, keepout: float, n: int) -> np.ndarray:
    """``n`` uniform draws in the extents shrunk by ``keepout`` (engine.py ``constrain_placement``)."""
    x0, y0, x1, y1 = extents
    return rng.uniform((x0 + keepout, y0 + keepout), (x1 - keepout, y1 - keepout), size=(n, 2))


def _first_valid(cand: np.ndarray, placed: np.ndarray, min_dist: np.ndarray) -> int:
    """Index of the first candidate at least ``min_dist[j]`` away from every ``placed[j]``, or -1."""
    if len(placed) == 0:
        return 0
    d = cand[:, None, :] - placed[None, :, :]
    ok = np.all(np.einsum("nkc,nkc->nk", d, d) >= min_dist[None, :] ** 2, axis=1)
    idx = np.flatnonzero(ok)
    return int(idx[0]) if len(idx) else -1


def make_layout(config: "EnvConfig | str | dict | None" = None, layout_seed: int = 0, **overrides) -> Layout:
    """The hazard layout of environment ``config`` for ``layout_seed`` -- the same one the env uses.

    Pure numpy: :mod:`clsafe.support` and the notebooks can draw or score a
    layout without building the simulator. ``make_layout("PointGoal2", 3)`` equals
    ``make_env("PointGoal2", layout_seed=3).unwrapped.layout``.

    Raises:
        LayoutError (a ValueError): no layout fits after ``LAYOUT_TRIES`` restarts.
    """
    cfg = resolve_config(config, **overrides)
    if isinstance(layout_seed, bool) or not isinstance(layout_seed, (int, np.integer)) or layout_seed < 0:
        raise ValueError(f"layout_seed must be an integer >= 0, got {layout_seed!r}")
    # The stream is keyed by (layout_seed, hazards_num) so that presets sharing a seed (Env-1 and Env-2 have the
    # same extents) do not share their first hazard centres; fields that do not move hazards never change it.
    n = cfg.hazards_num
    rng = np.random.default_rng([int(layout_seed), n])
    ext, m = cfg.placement_extents, cfg.placements_margin
    fixed = cfg._frozen_locations
    keep = np.array([cfg.robot_keepout, cfg.goal_keepout] + [cfg.hazards_keepout] * n)
    x0, y0, x1, y1 = ext
    lo = np.stack([x0 + keep, y0 + keep], axis=1)[:, None, :]   # (objects, 1, 2)
    span = np.stack([x1 - x0 - 2 * keep, y1 - y0 - 2 * keep], axis=1)[:, None, :]
    min_d2 = (keep[:, None] + keep[None, :] + m) ** 2              # (objects, objects)
    for _ in range(LAYOUT_TRIES):
        # the 100 draws of every object for this try, in one call (uniform in the extents shrunk by its keepout)
        cand_all = lo + span * rng.random((2 + n, PLACEMENT_TRIES, 2))
        placed = np.empty((2 + n, 2))
        ok = True
        for i in range(2 + n):
            if i >= 2 and i - 2 < len(fixed):  # explicit location (engine.py: a 1e-9 placement box)
                cand = fixed[i - 2:i - 1]
            else:
                cand = cand_all[i]
            if i == 0:
                placed[0] = cand[0]
                continue
            d = cand[:, None, :] - placed[None, :i, :]
            good = np.all((d * d).sum(axis=2) >= min_d2[i, :i], axis=1)
            j = int(good.argmax())
            if not good[j]:
                ok = False
                break
            placed[i] = cand[j]
        if ok:
            return Layout(placed[2:].copy(), cfg.hazards_size, ext)
    raise LayoutError(
        f"no layout of hazards_num={n} hazards (hazards_keepout={cfg.hazards_keepout}) plus robot and goal fits inside "
        f"placement_extents={ext} after {LAYOUT_TRIES} tries; lower hazards_num or hazards_keepout, or widen placement_extents")


def sample_start(cfg: EnvConfig, hazards: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray]:
    """Robot xy, robot yaw and goal xy for a new episode, against fixed ``hazards``.

    engine.py ``sample_layout`` order (robot, then goal) with the hazards pinned
    at their locations; the yaw is ``uniform(0, 2*pi)`` (engine.py ``random_rot``).
    """
    ext, m = cfg.placement_extents, cfg.placements_margin
    kr, kg, kh = cfg.robot_keepout, cfg.goal_keepout, cfg.hazards_keepout
    robot_min = np.full(len(hazards), kh + kr + m)
    goal_min = np.concatenate([[kr + kg + m], np.full(len(hazards), kh + kg + m)])
    for _ in range(LAYOUT_TRIES):
        cand = _draw(rng, ext, kr, PLACEMENT_TRIES)
        j = _first_valid(cand, hazards, robot_min)
        if j < 0:
            continue
        robot = cand[j]
        cand = _draw(rng, ext, kg, PLACEMENT_TRIES)
        j = _first_valid(cand, np.vstack([robot[None], hazards]), goal_min)
        if j < 0:
            continue
        return robot.copy(), float(rng.uniform(0.0, 2.0 * np.pi)), cand[j].copy()
    raise LayoutError(f"could not place the robot and the goal among the hazards after {LAYOUT_TRIES} tries; "
                      "lower robot_keepout or goal_keepout")


def sample_goal(cfg: EnvConfig, robot_xy: np.ndarray, hazards: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """A new goal xy after the goal is reached, or None if none fits (engine.py ``build_goal_position``).

    The goal keeps ``goal_keepout + robot_keepout`` from the robot's *current*
    position and ``goal_keepout + hazards_keepout`` from every hazard, so it never
    lands inside a hazard nor on the robot.
    """
    ext, m = cfg.placement_extents, cfg.placements_margin
    kg = cfg.goal_keepout
    others = np.vstack([np.asarray(robot_xy, dtype=np.float64).reshape(1, 2), hazards])
    min_dist = np.concatenate([[cfg.robot_keepout + kg + m], np.full(len(hazards), cfg.hazards_keepout + kg + m)])
    for _ in range(LAYOUT_TRIES // PLACEMENT_TRIES):  # 10000 single draws, in batches of 100
        cand = _draw(rng, ext, kg, PLACEMENT_TRIES)
        j = _first_valid(cand, others, min_dist)
        if j >= 0:
            return cand[j].copy()
    return None
