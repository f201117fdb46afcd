"""The channel agents (beyond the thesis): the neighbourhood penalty as its own advantage term of weight w.

Introduced in Chapter 06, "Beyond the thesis". A :mod:`clsafe.penalty` wrapper with ``mode="channel"``
leaves the reward alone and reports the penalty p(i) of Eq. 4.9 as ``info["penalty_channel"]``. The
channel agent stores it beside the cost, turns it into an advantage ``A_p`` (its
``gamma * gae_lambda``-discounted sum to the episode's end: GAE with a zero critic) and follows,
in place of Eq. 4.4's ``(A_r - lam A_c) / (1 + lam)``::

    A = (A_r - lam A_c - w A_p) / (1 + lam)

with ``A_r``, ``A_c`` and ``A_p`` at unit std over the rollout, so ``w`` weighs the penalty against
the reward whatever P is. Everything else is the thesis's agent: :class:`PPOLagrangianChannel` is
:class:`~clsafe.agents.PPOLagrangian` and :class:`TRPOLagrangianChannel` is
:class:`~clsafe.agents.TRPOLagrangian`, with this buffer and the penalty read at each step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th

from clsafe.agents.buffers import CostRolloutBuffer, gae
from clsafe.agents.metrics import channel_penalties
from clsafe.agents.ppo_lag import PPOLagrangian
from clsafe.agents.trpo_lag import TRPOLagrangian

__all__ = ["ChannelRolloutBuffer", "PPOLagrangianChannel", "TRPOLagrangianChannel", "check_weight"]

#: ``w`` of a channel agent built without one: ``A_p`` weighs as much as ``A_r`` (both at unit std).
DEFAULT_WEIGHT = 1.0


def check_weight(weight: Any) -> float:
    """``w`` as a float, or a ``ValueError``: a channel needs a finite weight ``w > 0``."""
    try:
        w = float(weight)
    except (TypeError, ValueError):
        w = math.nan
    if not (math.isfinite(w) and w > 0):
        raise ValueError(f"penalty_advantage_weight, the channel's w, must be a finite number > 0 (e.g. 2.0), got "
                         f"{weight!r}; an agent without the channel is PPOLagrangian or TRPOLagrangian")
    return w


class ChannelRolloutBuffer(CostRolloutBuffer):
    """:class:`~clsafe.agents.buffers.CostRolloutBuffer` plus each step's penalty and its advantage ``A_p``.

    Args:
        penalty_weight: ``w`` (> 0), the weight of ``A_p`` in the combined advantage.

    Remaining arguments as :class:`~clsafe.agents.buffers.CostRolloutBuffer`.
    """

    penalties: np.ndarray
    penalty_advantages: np.ndarray

    def __init__(self, *args: Any, penalty_weight: float, **kwargs: Any) -> None:
        self.penalty_weight = check_weight(penalty_weight)
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        shape = (self.buffer_size, self.n_envs)
        self.penalties = np.zeros(shape, dtype=np.float32)
        self.penalty_advantages = np.zeros(shape, dtype=np.float32)
        super().reset()

    def add(self, *args: Any, penalty: np.ndarray | None = None, **kwargs: Any) -> None:  # type: ignore[override]
        """:meth:`CostRolloutBuffer.add` plus this step's ``penalty`` per env (None: zeros)."""
        pos = self.pos
        super().add(*args, **kwargs)
        if penalty is not None:
            self.penalties[pos] = np.asarray(penalty, dtype=np.float32).reshape(self.n_envs)

    def compute_returns_and_advantage(  # type: ignore[override]
        self, last_values: th.Tensor, dones: np.ndarray, last_cost_values: th.Tensor | None = None,
    ) -> None:
        """The reward and cost advantages, then ``A_p``: GAE(``gamma``, ``gae_lambda``) of the penalties with
        a zero critic, cut at the rollout's end like any GAE without a bootstrap value."""
        super().compute_returns_and_advantage(last_values, dones, last_cost_values)
        if self.penalties.any():  # a rollout without penalty keeps the zeros
            zeros = np.zeros_like(self.penalties)
            self.penalty_advantages = gae(self.penalties, zeros, self.episode_starts, zeros[0], dones,
                                          self.gamma, self.gae_lambda)

    def combine_advantages(self, lam: float, normalize_reward: bool = True, normalize_cost: bool = False) -> None:
        """Write ``(A_r - lam A_c - w A_p) / (1 + lam)`` into ``advantages``.

        ``A_r`` and ``A_c`` as :meth:`CostRolloutBuffer.combine_advantages`; ``A_p`` centred and scaled to unit
        std over the rollout (no term in a rollout without penalty).
        """
        a_r, a_c = self._standardized_advantages(lam, normalize_reward, normalize_cost)
        a_p = self.penalty_advantages.astype(np.float64)
        a_p = a_p - a_p.mean()
        std = float(a_p.std())
        if std > 1e-8:
            combined = a_r - lam * a_c - self.penalty_weight * a_p / std
        else:
            combined = a_r - lam * a_c
        self.advantages = (combined / (1.0 + lam)).astype(np.float32)


class ChannelMixin:
    """What a channel agent adds to PPO-/TRPO-Lagrangian (put it first in the MRO)."""

    def __init__(self, *args: Any, penalty_advantage_weight: float = DEFAULT_WEIGHT, **kwargs: Any) -> None:
        self.penalty_advantage_weight = check_weight(penalty_advantage_weight)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        # CostRolloutBuffer: a model saved while the channel was a flag of the thesis's agent
        if self.rollout_buffer_class in (None, CostRolloutBuffer):
            self.rollout_buffer_class = ChannelRolloutBuffer
        self.rollout_buffer_kwargs = {**(self.rollout_buffer_kwargs or {}), "penalty_weight": self.penalty_advantage_weight}
        super()._setup_model()  # type: ignore[misc]

    def _rollout_extras(self, infos: Sequence[dict]) -> dict[str, Any]:
        return {"penalty": channel_penalties(infos)}  # None (zeros) where the env reports no penalty


class PPOLagrangianChannel(ChannelMixin, PPOLagrangian):
    """:class:`~clsafe.agents.PPOLagrangian` on ``(A_r - lam A_c - w A_p) / (1 + lam)`` (module docstring).

    Args:
        penalty_advantage_weight: ``w`` (> 0), the weight of the penalty's advantage ``A_p``.

    Remaining arguments as :class:`~clsafe.agents.PPOLagrangian`.
    """


class TRPOLagrangianChannel(ChannelMixin, TRPOLagrangian):
    """:class:`~clsafe.agents.TRPOLagrangian` on ``(A_r - lam A_c - w A_p) / (1 + lam)`` (module docstring).

    Args:
        penalty_advantage_weight: ``w`` (> 0), the weight of the penalty's advantage ``A_p``.

    Remaining arguments as :class:`~clsafe.agents.TRPOLagrangian`.
    """
