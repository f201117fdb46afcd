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

from typing import Any

import gymnasium as gym

from clsafe.penalty.step import MODES, UNCHECKED_MODES, PenaltyBase, check_mode, read_cost, read_position

__all__ = ["NeighbourhoodPenalty", "read_position", "read_cost", "MODES", "UNCHECKED_MODES", "check_mode"]


class NeighbourhoodPenalty(PenaltyBase, gym.Wrapper):
    """Gymnasium wrapper: ``r_p(i) = r(i) - p(i)`` with the neighbourhood penalty of Eq. 4.9-4.10.

    The penalty is :class:`~clsafe.penalty.step.PenaltyBase`'s, the VecEnv wrapper's, on a batch of one step.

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

    def _n_envs(self) -> int:
        return 1

    def _env_config(self) -> Any:
        return getattr(self.env.unwrapped, "config", None)

    def reset(self, **kwargs):
        self._reset_episode_costs()
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        (reward_p,) = self.penalise((reward,), [info], (terminated or truncated,))
        return obs, reward_p, terminated, truncated, info
