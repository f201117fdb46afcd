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

Two modes (``mode=``):

* ``"absolute"`` (default, the thesis's Eq. 4.10): ``r_p(i) = r(i) - p(i)``; the
  penalty of a step depends only on that step's ``info``;
* ``"shaping"`` (beyond the thesis): ``-p`` is used as a potential, Phi(s) = -p(s),
  and the reward gets the potential-based shaping term ``gamma Phi(s') - Phi(s)``
  (Ng, Harada & Russell 1999): ``r_p(i) = r(i) - (gamma p(i) - p(i-1))``, with
  ``p(-1) = 0`` at the start of every episode. Entering the area the formula calls
  unsafe is penalised and leaving it is paid back, so a detour near it costs the
  agent nothing in the long run; Ng et al. prove such a term leaves the optimal
  policies unchanged, so it can only guide learning, never trade return for
  safety. ``info["penalty"]`` is then the shaping amount (it can be negative).
  ``gamma`` should be the agent's discount (0.99, SB3's and safety-starter-agents'
  default).

* ``"cost"`` (beyond the thesis): the reward is left alone and ``p(i)`` is reported as
  ``info["cost_shaping"]``; a constrained agent of :mod:`clsafe.agents` adds it to the cost
  its *cost critic* learns (so the cost advantage, scaled to unit std by default, steers away
  from the area the formula calls unsafe), while the Lagrange multiplier and every safety
  metric still use the true ``info["cost"]``. In Eq. 4.10 the penalty enters the reward
  advantage, which PPO scales to unit std as a whole: a P above what a step can earn then
  drowns the goal's signal (measured: the second agent stops reaching goals). In the cost
  channel it competes with the true cost instead, which the first agent's trajectories --
  and so the formula's unsafe area -- were shaped by. ``info["penalty"]`` is 0 (nothing is
  subtracted from the reward). P is then a weight in the env's cost units (Eq. 4.2: a step
  ``delta`` inside a hazard costs ``H_c delta``, 1 per centimetre with the thesis's ``H_c = 100``),
  so the rule ``P < R_s and P < R_d`` is not checked.

* ``"channel"`` (beyond the thesis): the reward is left alone and ``p(i)`` is reported as
  ``info["penalty_channel"]``; a constrained agent of :mod:`clsafe.agents` built with
  ``penalty_advantage_weight = w > 0`` turns it into its own advantage ``A_p`` (the
  ``gamma * gae_lambda``-discounted penalty-to-go, centred and scaled to unit std over the
  rollout) and follows ``(A_r - w A_p - lambda A_c) / (1 + lambda)``. The penalty's weight in the
  policy gradient is then ``w`` against the reward's unit std (with SB3's default
  ``normalize_advantage=True``), whatever P is and however little reward the young agent earns; in
  Eq. 4.10 the untrained agent's normalised advantage is mostly the penalty, and it never learns to
  reach a goal (measured in Chapter 05). P only sets the scale that the normalisation removes, so the
  rule is not checked; ``info["penalty"]`` is 0 (nothing is subtracted from the reward).

``reset`` restarts the episode-cost sum that an
:class:`~clsafe.penalty.coefficient.AdaptivePenalty` is fed with (and the previous
penalty of the shaping mode).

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
from clsafe.penalty.neighbourhood import NEIGHBOURHOOD_SIZE, NeighbourhoodScorer

__all__ = ["NeighbourhoodPenalty", "read_position", "read_cost", "MODES", "UNCHECKED_MODES", "check_mode"]

MODES = ("absolute", "shaping", "cost", "channel")
"""``"absolute"``: Eq. 4.10 as printed (thesis); ``"shaping"``: its potential-based form; ``"cost"``: the
penalty as a cost for the cost critic, the reward untouched; ``"channel"``: the penalty as its own
advantage term of fixed weight, the reward untouched (module docstring)."""

#: Modes in which P never enters the reward, so the rule ``P < R_s and P < R_d`` is not checked.
UNCHECKED_MODES = ("cost", "channel")


def check_mode(mode: Any, gamma: Any) -> tuple[str, float]:
    """``(mode, gamma)`` checked: mode one of :data:`MODES`, gamma a number in (0, 1]."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES} ('absolute' is the thesis's Eq. 4.10), got {mode!r}")
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 < float(gamma) <= 1.0:
        raise ValueError(f"gamma must be a number in (0, 1] (the agent's discount, e.g. 0.99), got {gamma!r}")
    return mode, float(gamma)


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
            compilation (:mod:`clsafe.penalty.compiled`; same answers, ~10x faster per step).
        mode: ``"absolute"`` (Eq. 4.10, default), ``"shaping"`` or ``"cost"`` (module docstring).
        gamma: the discount of the shaping term (only with ``mode="shaping"``).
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
        gamma: float = 0.99,
    ) -> None:
        super().__init__(env)
        self.mode, self.gamma = check_mode(mode, gamma)
        self._previous = 0.0
        self.scorer = NeighbourhoodScorer(formula, d_s, compile=compile)
        self.reward_goal, self.reward_distance = resolve_rewards(getattr(env.unwrapped, "config", None), reward_goal, reward_distance)
        self.coefficient = make_coefficient(P, self.reward_goal, self.reward_distance, check_rule=self.mode not in UNCHECKED_MODES)
        self.position_key = position_key
        self._episode_cost = 0.0
        self._episode_return = 0.0  # before the penalty

    @property
    def formula(self) -> Any:
        return self.scorer.formula

    @property
    def d_s(self) -> float:
        return self.scorer.d_s

    def reset(self, **kwargs):
        self._episode_cost = 0.0
        self._episode_return = 0.0
        self._previous = 0.0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        unsafe = self.scorer.unsafe_count_list([read_position(info, self.position_key)])[0]
        coef = self.coefficient.value
        penalty = coef * unsafe / NEIGHBOURHOOD_SIZE  # Eq. 4.9
        if self.mode == "shaping":
            penalty, self._previous = self.gamma * penalty - self._previous, penalty
            if terminated or truncated:
                self._previous = 0.0
        if self.mode == "cost":
            info["cost_shaping"], penalty = penalty, 0.0
        elif self.mode == "channel":
            info["penalty_channel"], penalty = penalty, 0.0
        info["penalty"] = penalty
        info["penalty_coef"] = coef
        info["unsafe_neighbours"] = unsafe
        if self.coefficient.adaptive:
            self._episode_cost += read_cost(info)
            self._episode_return += float(reward)
            if terminated or truncated:
                self.coefficient.episode_end(self._episode_cost, self._episode_return)
                self._episode_cost = self._episode_return = 0.0
        return obs, float(reward) - penalty, terminated, truncated, info  # Eq. 4.10
