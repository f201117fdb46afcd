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

from clsafe.penalty.step import PenaltyBase

__all__ = ["VecNeighbourhoodPenalty", "from_config"]


class VecNeighbourhoodPenalty(PenaltyBase, VecEnvWrapper):
    """SB3 VecEnv wrapper: ``r_p = r - p`` for every env, with one batched formula evaluation per step.

    Args:
        venv: the vectorised env; every step's info must hold the robot position.
        formula, d_s, P, reward_goal, reward_distance, position_key, compile, mode:
            as :class:`clsafe.penalty.NeighbourhoodPenalty`; R_s / R_d default to the
            first env's ``config`` (via ``venv.get_attr("config")``), else 1.0.
    """

    def _n_envs(self) -> int:
        return self.num_envs

    def _env_config(self) -> Any:
        try:
            return self.venv.get_attr("config", indices=[0])[0]
        except (AttributeError, IndexError):
            return None

    def reset(self):
        self._reset_episode_costs()
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        out = np.array(rewards, copy=True)
        out[:] = self.penalise(rewards, infos, dones)  # Eq. 4.9-4.10 in float64, then the rewards' dtype
        return obs, out, dones, infos


def from_config(venv: VecEnv, formula: Any, d_s: float, penalty: dict) -> VecNeighbourhoodPenalty:
    """The wrapper a second agent's ``penalty`` config asks for (the keys of :func:`clsafe.pipeline.second_agent`).

    * ``P``: the constant P, or the adaptive controller's ``P_init``;
    * ``adaptive`` (bool): an :class:`~clsafe.penalty.AdaptivePenalty` with its defaults;
    * ``coefficient`` (dict, optional): :class:`~clsafe.penalty.AdaptivePenalty` arguments
      (``P_min``, ``P_max``, ``target_cost``, ``kp``, ``ki``, ``window``), implies adaptive;
    * ``mode`` (optional): ``"absolute"`` (Eq. 4.10, default) or ``"channel"`` (for a channel agent,
      :mod:`clsafe.agents.channel`).

    Other keys (``formula``, ``d_s``, ``outside_extents``) only key the artifact.
    """
    from clsafe.penalty.coefficient import AdaptivePenalty

    if "P" not in penalty:
        raise ValueError(f"penalty config needs 'P' (the thesis uses 0.1), got keys {sorted(penalty)}")
    extra = penalty.get("coefficient")
    if extra is not None and not isinstance(extra, dict):
        raise ValueError(f"penalty['coefficient'] must be a dict of AdaptivePenalty arguments, got {extra!r}")
    if extra is not None or penalty.get("adaptive"):
        extra = dict(extra or {})
        if "P_init" in extra and extra["P_init"] != penalty["P"]:
            raise ValueError(f"penalty['coefficient']['P_init']={extra['P_init']!r} disagrees with "
                             f"penalty['P']={penalty['P']!r} (P is the adaptive P_init): set only P")
        extra["P_init"] = penalty["P"]
        P = AdaptivePenalty(**extra)
    else:
        P = penalty["P"]
    return VecNeighbourhoodPenalty(venv, formula, d_s, P=P, mode=penalty.get("mode", "absolute"))
