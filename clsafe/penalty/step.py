"""One step of the neighbourhood penalty (thesis Eq. 4.9-4.10), and what both wrappers share.

:func:`penalty_step` is a pure function of one step's reward, unsafe-neighbour count, coefficient
and mode. :class:`PenaltyBase` holds the rest of the penalty, once: its arguments (the scorer, the
coefficient P and the rule ``P < R_s and P < R_d``, the mode) and :meth:`PenaltyBase.penalise`, the
penalty of a batch of steps, the neighbourhoods scored in one formula call. The gymnasium wrapper
(:class:`clsafe.penalty.NeighbourhoodPenalty`) calls it with the one step of its env, the VecEnv
wrapper (:class:`clsafe.penalty.VecNeighbourhoodPenalty`) with the ``num_envs`` steps of its VecEnv,
so the two cannot disagree.

Modes:

* ``"absolute"`` -- the thesis's Eq. 4.10: ``r_p(i) = r(i) - p(i)``.
* ``"channel"`` (beyond the thesis, Chapter 06): the reward is left alone and ``p(i)`` is reported
  as ``info["penalty_channel"]``, which the channel agents (:mod:`clsafe.agents.channel`, e.g.
  :class:`clsafe.agents.PPOLagrangianChannel`) turn into their own advantage term,
  ``(A_r - lambda A_c - w A_p) / (1 + lambda)``. P then never enters the reward, so the rule
  ``P < R_s and P < R_d`` (§4.3.2) is not checked.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from clsafe.penalty.coefficient import DEFAULT_P, make_coefficient, resolve_rewards
from clsafe.penalty.neighbourhood import NEIGHBOURHOOD_SIZE, NeighbourhoodScorer

__all__ = ["MODES", "UNCHECKED_MODES", "check_mode", "penalty_step", "read_position", "read_cost", "PenaltyBase"]

#: ``"absolute"``: Eq. 4.10 as printed (thesis); ``"channel"``: the penalty as its own advantage term.
MODES = ("absolute", "channel")

#: Modes in which P never enters the reward, so the rule ``P < R_s and P < R_d`` is not checked.
UNCHECKED_MODES = ("channel",)


def check_mode(mode: Any) -> str:
    """``mode`` checked against :data:`MODES`, or a ``ValueError`` naming the choices."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES} ('absolute' is the thesis's Eq. 4.10), got {mode!r}")
    return mode


def penalty_step(reward: float, unsafe: int, coef: float, mode: str) -> tuple[float, dict]:
    """The reward the agent sees and the info keys of one step (Eq. 4.9, Eq. 4.10).

    Args:
        reward: the environment's reward r(i) of the step.
        unsafe: how many of the 32 neighbours of N(i) the formula calls unsafe.
        coef: the coefficient P in force at this step.
        mode: one of :data:`MODES`.

    Returns:
        ``(r_p, keys)``: ``r_p = r - p`` in ``"absolute"`` mode and ``r`` in ``"channel"`` mode, and the
        keys to add to the step's info: ``penalty`` (what was subtracted), ``penalty_coef`` (P),
        ``unsafe_neighbours`` and, in ``"channel"`` mode, ``penalty_channel`` (p).
    """
    p = coef * unsafe / NEIGHBOURHOOD_SIZE  # Eq. 4.9: p(i) = P / 32 * #{unsafe neighbours}
    keys = {"penalty_coef": coef, "unsafe_neighbours": unsafe}
    if mode == "channel":
        keys["penalty_channel"], p = p, 0.0
    keys["penalty"] = p
    return float(reward) - p, keys  # Eq. 4.10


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


class PenaltyBase:
    """The neighbourhood penalty of both wrappers: their arguments and the penalty of a batch of steps.

    A mixin before the wrapper class (``class NeighbourhoodPenalty(PenaltyBase, gym.Wrapper)``): its
    ``__init__`` passes ``env`` on to the wrapper's, then checks the penalty's arguments (see
    :class:`clsafe.penalty.NeighbourhoodPenalty`); a subclass says how many envs it steps
    (:meth:`_n_envs`) and where their config is (:meth:`_env_config`, for R_s / R_d, else 1.0).

    Attributes: ``mode``, ``scorer`` (a :class:`~clsafe.penalty.NeighbourhoodScorer`), ``reward_goal`` /
    ``reward_distance`` (R_s, R_d), ``coefficient`` and ``position_key``; ``_episode_cost`` holds each env's
    running episode cost, which an adaptive P is fed with at the episode's end.
    """

    def __init__(
        self,
        env: Any,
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
        self.reward_goal, self.reward_distance = resolve_rewards(self._env_config(), reward_goal, reward_distance)
        self.coefficient = make_coefficient(P, self.reward_goal, self.reward_distance,
                                            check_rule=self.mode not in UNCHECKED_MODES)
        self.position_key = position_key
        self._episode_cost = np.zeros(self._n_envs(), dtype=np.float64)

    def _n_envs(self) -> int:
        raise NotImplementedError

    def _env_config(self) -> Any:
        raise NotImplementedError

    @property
    def formula(self) -> Any:
        return self.scorer.formula

    @property
    def d_s(self) -> float:
        return self.scorer.d_s

    def penalise(self, rewards, infos: list[dict], dones) -> list[float]:
        """The penalised rewards of one step of every env (Eq. 4.9-4.10), the info keys added to ``infos``.

        The neighbourhoods of all envs are scored in one formula call (§5.3), with the P the step started
        with; an adaptive P then gets the episodes that ended at this step, in env-index order.
        """
        key = self.position_key
        unsafe = self.scorer.unsafe_count_list([read_position(info, key) for info in infos])
        coef = self.coefficient.value
        mode = self.mode
        out = []
        for reward, info, n in zip(rewards, infos, unsafe):
            r_p, keys = penalty_step(reward, n, coef, mode)
            info.update(keys)
            out.append(r_p)
        if self.coefficient.adaptive:
            for i, info in enumerate(infos):
                self._episode_cost[i] += read_cost(info)
                if dones[i]:
                    self.coefficient.episode_end(float(self._episode_cost[i]))
                    self._episode_cost[i] = 0.0
        return out

    def _reset_episode_costs(self) -> None:
        self._episode_cost[:] = 0.0
