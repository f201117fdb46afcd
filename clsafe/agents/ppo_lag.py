"""PPO-Lagrangian on stable-baselines3 (thesis §4.1.3, Eq. 4.4; Ray et al. 2019, Safety Gym).

Defined in Chapter 01, "Training the first agent".
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from clsafe.agents.constrained import ConstrainedOnPolicyMixin, with_log_std_init
from clsafe.agents.policies import CostActorCriticPolicy

__all__ = ["PPOLagrangian"]


class PPOLagrangian(ConstrainedOnPolicyMixin, PPO):
    """SB3 ``PPO`` (clip) on the Lagrangian advantage ``(A_r - lam A_c) / (1 + lam)``.

    Lambda follows Eq. 4.4 (gradient descent on lambda, :mod:`clsafe.agents.lagrange`),
    once per rollout, before the policy update, from the mean episodic cost of the
    rollout's finished episodes.  Everything else is SB3's PPO: ``learn``, ``predict``,
    ``save``/``load``, callbacks, VecEnvs, ``progress_bar=True``.  Per-epoch metrics are in
    ``model.epoch_metrics`` and SB3's logger under ``safe/``.

    With the neighbourhood penalty as its own advantage term (beyond the thesis):
    :class:`~clsafe.agents.channel.PPOLagrangianChannel`.

    Args (only those whose default differs from SB3's ``PPO`` or that are new):
        n_steps: steps per env per epoch; 30 000 as the thesis (§5.1) and Safety Gym's
            ``scripts/experiment.py`` (``steps_per_epoch=30000``).
        batch_size: minibatch size; 1000 keeps SB3's default of 2048/64 = 32 minibatches
            per pass at the same order (30 per pass of a 30 000-step epoch).
        gae_lambda: 0.97, safety-starter-agents' ``lam``.
        target_kl: 0.01, safety-starter-agents' ``target_kl`` (SB3 stops a pass when the
            approximate KL exceeds ``1.5 * target_kl``).
        cost_limit: ``z``; 5 as in the thesis's runs (§5.1, Fig. 5.1).
        cost_gamma, cost_lam: 0.99 and 0.97, safety-starter-agents' ``cost_gamma``/``cost_lam``.
        penalty_init: 1.0, safety-starter-agents' ``penalty_init``.
        penalty_lr: 0.2, four times safety-starter-agents' 5e-2: with the cost advantage at unit std,
            lambda weighs two unit-std terms and must grow within the standard budget's updates
            (the measurements are in experiments/README.md).
        penalty_param_loss: True, as safety-starter-agents' ``ppo_lagrangian`` preset.
        lagrangian: ``"adam"`` (safety-starter-agents) or ``"pid"`` (Stooke et al. 2020);
            ``pid_kwargs`` go to :class:`~clsafe.agents.lagrange.PIDLagrangian`.
        normalize_advantage: normalise ``A_r`` over the full batch, as safety-starter-agents'
            ``CPOBuffer.get``; ``A_c`` is centred and scaled to unit std too (omnisafe's
            ``standardized_cost_adv: True``), so the thesis's ``H_c = 100`` does not drown the reward.
        log_std_init: initial log std of the Gaussian policy; None keeps SB3's 0.0 (std 1), which
            learned the return faster than safety-starter-agents' -0.5 on Env-1.
        device: ``"cpu"``: SB3 recommends the CPU for MLP policies (its ``_maybe_recommend_cpu``).

        The cost critic is trained after each update on ``batch_size`` minibatches with the
        policy's optimizer (its learning rate) and ``max_grad_norm``, for as many passes as
        SB3's PPO gave the reward critic (``n_epochs`` unless ``target_kl`` stopped it early).

    Why these defaults (the lambda rule, its learning rate, the cost advantage's scaling): the runs
    that decided them are in ``experiments/README.md``.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": CostActorCriticPolicy}

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 30_000,
        batch_size: int = 1000,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.97,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = 0.01,
        cost_limit: float = 5.0,
        cost_gamma: float = 0.99,
        cost_lam: float = 0.97,
        penalty_init: float = 1.0,
        penalty_lr: float = 0.2,
        penalty_param_loss: bool = True,
        lagrangian: str = "adam",
        pid_kwargs: dict[str, Any] | None = None,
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
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            normalize_advantage=False,  # done over the full batch in CostRolloutBuffer.combine_advantages
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            target_kl=target_kl,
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
            normalize_advantage,
        )
        if _init_setup_model:
            self._setup_model()

    def _cost_critic_passes(self, updates_done: int) -> int:
        # as many passes as SB3 gave the reward critic: PPO.train counts one update per
        # epoch and stops both actor and critic when the KL exceeds 1.5 * target_kl
        return max(1, min(int(updates_done), self.n_epochs))

    def _cost_critic_max_grad_norm(self) -> float:
        return float(self.max_grad_norm)

    def learn(self, total_timesteps: int, callback=None, log_interval: int = 1, tb_log_name: str = "PPOLagrangian",
              reset_num_timesteps: bool = True, progress_bar: bool = False):
        """SB3's ``learn``; ``tb_log_name`` defaults to the class name."""
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
