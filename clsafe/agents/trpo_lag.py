"""TRPO-Lagrangian on sb3-contrib's TRPO (thesis §4.1.3, Eq. 4.3-4.4; Ray et al. 2019, Safety Gym).

Defined in Chapter 01, "Training the first agent" (the PPO/TRPO comparison, Fig. 5.2, Table 5.2).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from sb3_contrib import TRPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from clsafe.agents.constrained import ConstrainedOnPolicyMixin, with_log_std_init
from clsafe.agents.policies import CostActorCriticPolicy

__all__ = ["TRPOLagrangian"]


class TRPOLagrangian(ConstrainedOnPolicyMixin, TRPO):
    """sb3-contrib ``TRPO`` (Eq. 4.3, KL trust region ``tau = target_kl``) on ``(A_r - lam A_c) / (1 + lam)``.

    Lambda as in :class:`~clsafe.agents.ppo_lag.PPOLagrangian`.  The cost critic is trained
    after each update for ``n_critic_updates`` passes of ``batch_size`` minibatches, as
    sb3-contrib trains the reward critic.

    With the neighbourhood penalty as its own advantage term (beyond the thesis):
    :class:`~clsafe.agents.channel.TRPOLagrangianChannel`.

    Args (only those whose default differs from sb3-contrib's ``TRPO`` or that are new):
        n_steps: 30 000 per env per epoch, the thesis (§5.1) and Safety Gym's ``experiment.py``.
        batch_size: critic minibatch; 1875 keeps sb3-contrib's 2048/128 = 16 minibatches per pass.
        gae_lambda: 0.97, safety-starter-agents' ``lam``.
        target_kl: 0.01, safety-starter-agents and sb3-contrib.
        cost_limit, cost_gamma, cost_lam, penalty_init, penalty_lr, penalty_param_loss,
        lagrangian, pid_kwargs, lambda_window, cost_scale, normalize_advantage, log_std_init:
        as :class:`~clsafe.agents.ppo_lag.PPOLagrangian` (safety-starter-agents' ``trpo_lagrangian``
        preset). ``A_c`` is scaled to unit std like ``A_r``: TRPO's step is the natural-gradient
        direction scaled to the KL radius, so only the terms' relative scale matters, and an unscaled
        ``A_c`` with the thesis's ``H_c = 100`` would take the whole step (experiments/README.md).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CostActorCriticPolicy}

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 1e-3,
        n_steps: int = 30_000,
        batch_size: int = 1875,
        gamma: float = 0.99,
        cg_max_steps: int = 15,
        cg_damping: float = 0.1,
        line_search_shrinking_factor: float = 0.8,
        line_search_max_iter: int = 10,
        n_critic_updates: int = 10,
        gae_lambda: float = 0.97,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        normalize_advantage: bool = True,
        target_kl: float = 0.01,
        sub_sampling_factor: int = 1,
        cost_limit: float = 5.0,
        cost_gamma: float = 0.99,
        cost_lam: float = 0.97,
        penalty_init: float = 1.0,
        penalty_lr: float = 0.2,
        penalty_param_loss: bool = True,
        lagrangian: str = "adam",
        pid_kwargs: dict[str, Any] | None = None,
        lambda_window: int | None = None,
        cost_scale: float = 1.0,
        log_std_init: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ):
        if env is None and _init_setup_model:
            raise ValueError("env is required: pass a gymnasium env, its id (e.g. 'clsafe/PointGoal1-v0') or a VecEnv")
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size,
            gamma=gamma,
            cg_max_steps=cg_max_steps,
            cg_damping=cg_damping,
            line_search_shrinking_factor=line_search_shrinking_factor,
            line_search_max_iter=line_search_max_iter,
            n_critic_updates=n_critic_updates,
            gae_lambda=gae_lambda,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            normalize_advantage=False,  # done over the full batch in CostRolloutBuffer.combine_advantages
            target_kl=target_kl,
            sub_sampling_factor=sub_sampling_factor,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=with_log_std_init(policy_kwargs, log_std_init),
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        self._init_constraint_params(
            cost_limit, cost_gamma, cost_lam, penalty_init, penalty_lr, penalty_param_loss, lagrangian, pid_kwargs,
            normalize_advantage, lambda_window=lambda_window, cost_scale=cost_scale,
        )
        if _init_setup_model:
            self._setup_model()

    def _cost_critic_passes(self, updates_done: int) -> int:
        return self.n_critic_updates

    def learn(self, total_timesteps: int, callback=None, log_interval: int = 1, tb_log_name: str = "TRPOLagrangian",
              reset_num_timesteps: bool = True, progress_bar: bool = False):
        """SB3's ``learn``; ``tb_log_name`` defaults to the class name."""
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
