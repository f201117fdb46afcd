"""The neighbourhood penalty as a stable-baselines3 VecEnv wrapper (thesis §4.3, Eq. 4.9-4.10, §5.3).

Same penalty and info keys as :class:`clsafe.penalty.NeighbourhoodPenalty`, but
the neighbourhoods of all ``num_envs`` robots are scored in ONE formula call per
step (``num_envs * 32`` points), the batched evaluation the thesis credits for its
10-15% overhead (§5.3).

Wrap the raw VecEnv, *before* any ``VecNormalize``: the penalty is in the
reward's own units, as Eq. 4.10 and the rule ``P < R_s and P < R_d`` assume. With
``DummyVecEnv([lambda: Monitor(env)])`` underneath, Monitor logs the true returns.

With ``P="adaptive"`` one coefficient is shared by all envs; the episodes that end
at the same step update it in env-index order, after the step's penalties have
been computed with the P the step started with (deterministic).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from clsafe.penalty.coefficient import (
    DEFAULT_P,
    make_coefficient,
    resolve_rewards,
)
from clsafe.penalty.neighbourhood import NEIGHBOURHOOD_SIZE, NeighbourhoodScorer
from clsafe.penalty.wrapper import read_cost, read_position

__all__ = ["VecNeighbourhoodPenalty"]


def _venv_config(venv: VecEnv) -> Any:
    try:
        return venv.get_attr("config", indices=[0])[0]
    except (AttributeError, IndexError):
        return None


class VecNeighbourhoodPenalty(VecEnvWrapper):
    """SB3 VecEnv wrapper: ``r_p = r - p`` for every env, with one batched formula evaluation per step.

    Args:
        venv: the vectorised env; every step's info must hold the robot position.
        formula, d_s, P, reward_goal, reward_distance, position_key, compile: as
            :class:`clsafe.penalty.NeighbourhoodPenalty`; R_s / R_d default to the
            first env's ``config`` (via ``venv.get_attr("config")``), else 1.0.
    """

    def __init__(
        self,
        venv: VecEnv,
        formula: Any,
        d_s: float,
        P: Any = DEFAULT_P,
        *,
        reward_goal: float | None = None,
        reward_distance: float | None = None,
        position_key: str = "robot_xy",
        compile: bool = True,
    ) -> None:
        super().__init__(venv)
        self.scorer = NeighbourhoodScorer(formula, d_s, compile=compile)
        self.reward_goal, self.reward_distance = resolve_rewards(_venv_config(venv), reward_goal, reward_distance)
        self.coefficient = make_coefficient(P, self.reward_goal, self.reward_distance)
        self.position_key = position_key
        self._xy = np.empty((self.num_envs, 2), dtype=np.float64)
        self._episode_cost = np.zeros(self.num_envs, dtype=np.float64)

    @property
    def formula(self) -> Any:
        return self.scorer.formula

    @property
    def d_s(self) -> float:
        return self.scorer.d_s

    def reset(self):
        self._episode_cost[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        key, xy = self.position_key, self._xy
        for i, info in enumerate(infos):
            xy[i, 0], xy[i, 1] = read_position(info, key)
        unsafe = self.scorer.unsafe_counts(xy)  # one formula call for all envs
        coef = self.coefficient.value
        penalties = unsafe * (coef / NEIGHBOURHOOD_SIZE)  # Eq. 4.9 (the same float as P * n / 32: 32 = 2**5)
        for info, p, n in zip(infos, penalties.tolist(), unsafe.tolist()):
            info["penalty"] = p
            info["penalty_coef"] = coef
            info["unsafe_neighbours"] = n
        if self.coefficient.adaptive:
            for i, info in enumerate(infos):
                self._episode_cost[i] += read_cost(info)
                if dones[i]:
                    self.coefficient.episode_end(float(self._episode_cost[i]))
                    self._episode_cost[i] = 0.0
        rewards = (rewards - penalties).astype(rewards.dtype, copy=False)  # Eq. 4.10
        return obs, rewards, dones, infos
