"""The neighbourhood penalty as a gymnasium wrapper (thesis §4.3, Eq. 4.9-4.10).

At every step ``i`` the wrapper reads the robot position from ``info["robot_xy"]``
(the position reached by the step), scores its 32 neighbours with the learned
formula and returns ``r_p(i) = r(i) - p(i)`` with
``p(i) = P / 32 * #{unsafe neighbours}``. ``info["cost"]`` -- the true cost that
drives the Lagrangian and every safety metric -- is never changed.

Keys added to ``info`` at every step:

* ``"penalty"``: p(i), the amount subtracted from the reward (float);
* ``"penalty_coef"``: the P used at this step (constant, or the adaptive value);
* ``"unsafe_neighbours"``: how many of the 32 neighbours the formula calls unsafe.

Two modes (``mode=``, :mod:`clsafe.penalty.step`): ``"absolute"`` (default, the thesis's Eq. 4.10)
and ``"channel"`` (beyond the thesis: the reward is left alone and p(i) is reported as
``info["penalty_channel"]`` for the agent's own advantage term).

``reset`` restarts the episode-cost sum that an
:class:`~clsafe.penalty.coefficient.AdaptivePenalty` is fed with.

Put SB3's ``Monitor`` *inside* this wrapper (``NeighbourhoodPenalty(Monitor(env))``)
to log the true, unpenalised returns, comparable with the first agent's AvgEpRet;
outside it, Monitor logs the penalised returns.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from clsafe.penalty.coefficient import (
    DEFAULT_P,
    make_coefficient,
    resolve_rewards,
)
from clsafe.penalty.neighbourhood import NeighbourhoodScorer
from clsafe.penalty.step import MODES, UNCHECKED_MODES, check_mode, penalty_step

__all__ = ["NeighbourhoodPenalty", "read_position", "read_cost", "MODES", "UNCHECKED_MODES", "check_mode"]

def read_position(info: dict, key: str = "robot_xy") -> tuple[float, float]:
    """The robot position ``(x, y)`` from a step's info, or a clear ``KeyError``/``ValueError``.

    Plain Python on the two numbers: a step's penalty should cost as few numpy calls as possible.
    """
    try:
        xy = info[key]
    except (KeyError, TypeError):
        raise KeyError(
            f"step info has no {key!r}: the neighbourhood penalty needs the robot position (x, y) in every "
            f"step's info (clsafe.envs provides info['robot_xy']); pass position_key= if your env names it otherwise"
        ) from None
    try:
        n = len(xy)
        x, y = float(xy[0]), float(xy[1])
    except (TypeError, IndexError, ValueError):
        n, x, y = 0, math.nan, math.nan
    if n != 2 or not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"info[{key!r}] must be a finite (x, y) position of shape (2,), got {xy!r}")
    return x, y


def read_cost(info: dict) -> float:
    """The true step cost ``info["cost"]`` (needed by an adaptive P), or a clear ``KeyError``."""
    try:
        return float(info["cost"])
    except (KeyError, TypeError):
        raise KeyError(
            "step info has no 'cost': P='adaptive' follows the episode cost, so the env must report "
            "info['cost'] at every step (clsafe.envs does); use a constant P otherwise"
        ) from None


class NeighbourhoodPenalty(gym.Wrapper):
    """Gymnasium wrapper: ``r_p(i) = r(i) - p(i)`` with the neighbourhood penalty of Eq. 4.9-4.10.

    Args:
        env: the environment; every step's info must hold the robot position.
        formula: the learned chi-hat, a callable ``(N, 2) -> (N,) bool``, True = safe
            (e.g. :class:`clsafe.support.Formula`).
        d_s: the mean step distance of the first agent (thesis §4.3.1).
        P: the penalty coefficient: a number (default 0.1, thesis §5.3), ``"adaptive"``
            or a coefficient object (see :func:`clsafe.penalty.make_coefficient`).
        reward_goal, reward_distance: R_s and R_d for the rule ``P < R_s and P < R_d``
            (§4.3.2). Default: read from ``env.unwrapped.config`` when it exists,
            else the thesis's 1.0 (§5.1).
        position_key: the info key of the robot's (x, y) position.
        compile: evaluate a :class:`clsafe.support.Formula` through its checked, stacked
            compilation (:mod:`clsafe.penalty._compiled`; the same answers, faster per step).
        mode: ``"absolute"`` (Eq. 4.10, default) or ``"channel"`` (:mod:`clsafe.penalty.step`).
    """

    def __init__(
        self,
        env: gym.Env,
        formula: Any,
        d_s: float,
        P: Any = DEFAULT_P,
        *,
        reward_goal: float | None = None,
        reward_distance: float | None = None,
        position_key: str = "robot_xy",
        compile: bool = True,
        mode: str = "absolute",
    ) -> None:
        super().__init__(env)
        self.mode = check_mode(mode)
        self.scorer = NeighbourhoodScorer(formula, d_s, compile=compile)
        self.reward_goal, self.reward_distance = resolve_rewards(getattr(env.unwrapped, "config", None), reward_goal, reward_distance)
        self.coefficient = make_coefficient(P, self.reward_goal, self.reward_distance, check_rule=self.mode not in UNCHECKED_MODES)
        self.position_key = position_key
        self._episode_cost = 0.0

    @property
    def formula(self) -> Any:
        return self.scorer.formula

    @property
    def d_s(self) -> float:
        return self.scorer.d_s

    def reset(self, **kwargs):
        self._episode_cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        unsafe = self.scorer.unsafe_count_list([read_position(info, self.position_key)])[0]
        coef = self.coefficient.value
        reward_p, keys = penalty_step(reward, unsafe, coef, self.mode)  # Eq. 4.9-4.10
        info.update(keys)
        if self.coefficient.adaptive:
            self._episode_cost += read_cost(info)
            if terminated or truncated:
                self.coefficient.episode_end(self._episode_cost)
                self._episode_cost = 0.0
        return obs, reward_p, terminated, truncated, info
