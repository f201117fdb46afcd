"""A rollout buffer that also stores costs, cost values, cost returns and cost advantages.

It extends SB3's :class:`~stable_baselines3.common.buffers.RolloutBuffer` (same layout
``(n_steps, n_envs)``, same flattening in :meth:`get`) with the four cost arrays of
safety-starter-agents' ``CPOBuffer`` (``safe_rl/pg/buffer.py``).  Cost advantages use
GAE(``cost_gamma``, ``cost_lam``) -- Schulman et al. 2016, Eq. 16 -- with their own
discount and lambda (safety-starter-agents' defaults: 0.99 and 0.97).  Unlike
``CPOBuffer``, which discounts the cost TD error with the *reward* gamma, the cost
recursion here uses ``cost_gamma`` throughout.

:meth:`combine_advantages` writes the Lagrangian advantage of §4.1.3 (Eq. 4.4) into
``advantages`` so that SB3's unmodified PPO/TRPO losses optimise it.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

__all__ = ["CostRolloutBuffer", "CostRolloutBufferSamples", "gae"]


class CostRolloutBufferSamples(NamedTuple):
    """SB3's ``RolloutBufferSamples`` fields plus the cost critic's targets."""

    observations: th.Tensor
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_cost_values: th.Tensor
    cost_returns: th.Tensor


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    episode_starts: np.ndarray,
    last_values: np.ndarray,
    dones: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """GAE(gamma, lam) advantages over ``(n_steps, n_envs)`` arrays, SB3's recursion.

    ``episode_starts[t]`` is 1 where step ``t`` begins a new episode; ``dones`` marks
    envs whose last step ended an episode.  Truncation is handled by the caller, which
    adds ``gamma * V(terminal_obs)`` to the last reward of a time-limited episode.
    """
    n_steps = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float32)
    last = np.zeros(rewards.shape[1:], dtype=np.float32)
    for t in reversed(range(n_steps)):
        if t == n_steps - 1:
            non_terminal = 1.0 - dones.astype(np.float32)
            next_values = last_values
        else:
            non_terminal = 1.0 - episode_starts[t + 1]
            next_values = values[t + 1]
        delta = rewards[t] + gamma * next_values * non_terminal - values[t]
        last = delta + gamma * lam * non_terminal * last
        adv[t] = last
    return adv


class CostRolloutBuffer(RolloutBuffer):
    """SB3 rollout buffer with ``costs``, ``cost_values``, ``cost_returns``, ``cost_advantages``.

    Args:
        cost_gamma: discount of the cost returns (safety-starter-agents: 0.99).
        cost_lam: GAE lambda of the cost advantages (safety-starter-agents: 0.97).
        Remaining arguments as SB3's ``RolloutBuffer``.
    """

    costs: np.ndarray
    cost_values: np.ndarray
    cost_returns: np.ndarray
    cost_advantages: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        cost_gamma: float = 0.99,
        cost_lam: float = 0.97,
    ):
        if not 0.0 <= float(cost_gamma) <= 1.0:
            raise ValueError(f"cost_gamma must lie in [0, 1] (safety-starter-agents uses 0.99), got {cost_gamma!r}")
        if not 0.0 <= float(cost_lam) <= 1.0:
            raise ValueError(f"cost_lam must lie in [0, 1] (safety-starter-agents uses 0.97), got {cost_lam!r}")
        self.cost_gamma = float(cost_gamma)
        self.cost_lam = float(cost_lam)
        super().__init__(buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        shape = (self.buffer_size, self.n_envs)
        self.costs = np.zeros(shape, dtype=np.float32)
        self.cost_values = np.zeros(shape, dtype=np.float32)
        self.cost_returns = np.zeros(shape, dtype=np.float32)
        self.cost_advantages = np.zeros(shape, dtype=np.float32)
        self.reward_advantages = np.zeros(shape, dtype=np.float32)
        super().reset()

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        episode_start: np.ndarray,
        value: th.Tensor,
        log_prob: th.Tensor,
        cost: np.ndarray | None = None,
        cost_value: th.Tensor | None = None,
    ) -> None:
        """SB3's ``add`` plus this step's ``cost`` and the cost critic's ``cost_value``."""
        pos = self.pos
        super().add(obs, action, reward, episode_start, value, log_prob)
        if cost is not None:
            self.costs[pos] = np.asarray(cost, dtype=np.float32).reshape(self.n_envs)
        if cost_value is not None:
            self.cost_values[pos] = cost_value.clone().cpu().numpy().flatten()

    def compute_returns_and_advantage(  # type: ignore[override]
        self, last_values: th.Tensor, dones: np.ndarray, last_cost_values: th.Tensor | None = None,
    ) -> None:
        """Reward GAE as SB3, then cost GAE(``cost_gamma``, ``cost_lam``) and TD(lambda) cost returns."""
        super().compute_returns_and_advantage(last_values, dones)
        last_c = (
            np.zeros(self.n_envs, dtype=np.float32)
            if last_cost_values is None
            else last_cost_values.clone().cpu().numpy().flatten()
        )
        self.cost_advantages = gae(
            self.costs, self.cost_values, self.episode_starts, last_c, dones, self.cost_gamma, self.cost_lam
        )
        self.cost_returns = self.cost_advantages + self.cost_values
        self.reward_advantages = self.advantages.copy()

    def combine_advantages(self, lam: float, normalize_reward: bool = True, normalize_cost: bool = False) -> None:
        """Write ``(A_r - lam * A_c) / (1 + lam)`` into ``advantages`` (Eq. 4.4, §4.1.3).

        Over the full batch: ``A_r`` normalised to zero mean and unit std (if
        ``normalize_reward``), ``A_c`` only centred -- safety-starter-agents'
        ``CPOBuffer.get`` and its ``pi_objective /= (1 + penalty)``.  Must be called
        after :meth:`compute_returns_and_advantage` and before :meth:`get`.
        ``normalize_cost=True`` also scales ``A_c`` to unit std (omnisafe's
        ``standardized_cost_adv: True``), which keeps a large cost weight such as the thesis's
        ``H_c = 100`` from swamping the reward term.
        """
        a_r, a_c = self._standardized_advantages(lam, normalize_reward, normalize_cost)
        self.advantages = ((a_r - lam * a_c) / (1.0 + lam)).astype(np.float32)

    def _standardized_advantages(self, lam: float, normalize_reward: bool,
                                 normalize_cost: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(A_r, A_c)`` in float64 as :meth:`combine_advantages` weighs them (``lam`` is only checked)."""
        if self.generator_ready:
            raise RuntimeError("combine_advantages must be called before get(): the buffer is already flattened")
        if not np.isfinite(lam) or lam < 0:
            raise ValueError(f"lam (the Lagrange multiplier) must be finite and >= 0, got {lam!r}")
        a_r = self.reward_advantages.astype(np.float64)
        if normalize_reward and a_r.size > 1:
            a_r = (a_r - a_r.mean()) / (a_r.std() + 1e-8)
        a_c = self.cost_advantages.astype(np.float64)
        a_c = a_c - a_c.mean()
        if normalize_cost and a_c.size > 1:
            a_c = a_c / (float(a_c.std()) + 1e-8)
        return a_r, a_c

    def get(self, batch_size: int | None = None) -> Generator[CostRolloutBufferSamples, None, None]:  # type: ignore[override]
        assert self.full, "the rollout buffer must be full before get()"
        indices = np.random.permutation(self.buffer_size * self.n_envs)
        if not self.generator_ready:
            for name in (
                "observations",
                "actions",
                "values",
                "log_probs",
                "advantages",
                "returns",
                "cost_values",
                "cost_returns",
            ):
                self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
            self.generator_ready = True
        if batch_size is None:
            batch_size = self.buffer_size * self.n_envs
        start = 0
        while start < self.buffer_size * self.n_envs:
            yield self._get_samples(indices[start : start + batch_size])
            start += batch_size

    def critic_batches(self, batch_size: int, target: str = "cost_returns") -> Generator[tuple[th.Tensor, th.Tensor], None, None]:
        """Shuffled ``(observations, target)`` minibatches for a critic's regression (after :meth:`get`).

        The same minibatches as one pass of :meth:`get` (one ``np.random.permutation`` of the buffer,
        the same slices), converting only the two arrays a critic needs.

        Args:
            batch_size: minibatch size.
            target: the flattened buffer array to regress on (``cost_returns``).
        """
        if not self.generator_ready:
            raise RuntimeError("critic_batches needs the flattened buffer: iterate get() first")
        n = self.buffer_size * self.n_envs
        indices = np.random.permutation(n)
        values = self.__dict__[target]
        for start in range(0, n, batch_size):
            idx = indices[start : start + batch_size]
            yield self.to_torch(self.observations[idx]), self.to_torch(values[idx].flatten())

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> CostRolloutBufferSamples:  # type: ignore[override]
        data = (
            self.observations[batch_inds],
            self.actions[batch_inds].astype(np.float32, copy=False),
            self.values[batch_inds].flatten(),
            self.log_probs[batch_inds].flatten(),
            self.advantages[batch_inds].flatten(),
            self.returns[batch_inds].flatten(),
            self.cost_values[batch_inds].flatten(),
            self.cost_returns[batch_inds].flatten(),
        )
        return CostRolloutBufferSamples(*tuple(map(self.to_torch, data)))
