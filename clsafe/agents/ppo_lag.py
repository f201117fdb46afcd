"""PPO-Lagrangian on stable-baselines3 (thesis §4.1.3, Eq. 4.4; Ray et al. 2019, Safety Gym).

Defined in Chapter 01, "Training the first agent".
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from torch.nn import functional as F

from clsafe import numerics
from clsafe.agents import kernels
from clsafe.agents.constrained import ConstrainedOnPolicyMixin, with_log_std_init
from clsafe.agents.policies import CostActorCriticPolicy

#: How the cost critic is trained: in PPO's own minibatch pass, or after it (the learner before the fused one).
COST_CRITIC_UPDATES = ("fused", "separate")
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))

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

    The arguments below are only those whose default differs from SB3's ``PPO`` or that are new.

    Args:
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
        lagrangian: ``"adam"`` (safety-starter-agents), ``"pid"`` (Stooke et al. 2020; ``pid_kwargs`` go to
            :class:`~clsafe.agents.lagrange.PIDLagrangian`) or ``"none"`` (lambda = 0: the unconstrained
            reference, PPO on the reward alone with this learner).
        lambda_window: None (Safety Gym's rule): lambda is updated in the epochs where episodes ended, from
            their mean cost. An integer ``k >= 1``: lambda is updated in every epoch, from the mean cost of the
            last ``k`` finished episodes (OmniSafe's rule), so it also moves in the epochs where no robot's
            episode ended (with 16 robots and 625 steps each per epoch, 3 epochs of 8).
        critic_lr: the learning rate of both critics (reward and cost) in the fused update; None: the policy's
            ``learning_rate``. safety-starter-agents trains its critics at ``vf_lr = 1e-3`` against the policy's
            ``pi_lr = 3e-4``.
        cost_scale: the factor on the costs the cost critic learns (its targets, values and time-out bootstrap
            are in these units; lambda, the metrics and the test see the raw costs). With the thesis's
            ``H_c = 100`` a step in a hazard costs up to 30, so the cost returns are about 100 times the reward's;
            Adam moves a critic's output by about its learning rate per step whatever the target's size, and
            ``A_c`` is scaled to unit std anyway. 1 keeps the costs as they are.
        normalize_advantage: normalise ``A_r`` over the full batch, as safety-starter-agents'
            ``CPOBuffer.get``; ``A_c`` is centred and scaled to unit std too (omnisafe's
            ``standardized_cost_adv: True``), so the thesis's ``H_c = 100`` does not drown the reward.
        log_std_init: initial log std of the Gaussian policy; None keeps SB3's 0.0 (std 1), which
            learned the return faster than safety-starter-agents' -0.5 on Env-1.
        cost_critic_update: ``"fused"`` (default): the cost critic's MSE loss joins PPO's loss in each
            minibatch (one forward over actor, critic and cost critic, one backward, one Adam step; the
            cost critic's gradient clipped to ``max_grad_norm`` on its own, the actor's and critic's
            together as SB3 does), and the forwards of the update and of the rollout run on the pinned
            AVX2 kernels (:mod:`clsafe.agents.kernels`) where the ``avx2`` branch is in force.
            ``"separate"``: SB3's unchanged ``PPO.train``, then the cost critic regressed on its own
            minibatches for as many passes as SB3 gave the reward critic (the learner before the fused one).
        device: ``"cpu"``: SB3 recommends the CPU for MLP policies (its ``_maybe_recommend_cpu``).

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
        lambda_window: int | None = None,
        cost_scale: float = 1.0,
        critic_lr: float | None = None,
        log_std_init: float | None = None,
        cost_critic_update: str = "fused",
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
        if cost_critic_update not in COST_CRITIC_UPDATES:
            raise ValueError(f"cost_critic_update must be 'fused' (the cost loss in PPO's minibatch pass) or "
                             f"'separate' (the cost critic regressed after PPO's update), got {cost_critic_update!r}")
        self.cost_critic_update = cost_critic_update
        if critic_lr is not None:
            if isinstance(critic_lr, bool) or not isinstance(critic_lr, (int, float)) \
                    or not math.isfinite(float(critic_lr)) or float(critic_lr) <= 0:
                raise ValueError(f"critic_lr must be None (the policy's learning_rate) or a finite number > 0 "
                                 f"(safety-starter-agents' vf_lr is 1e-3), got {critic_lr!r}")
            if cost_critic_update != "fused":
                raise ValueError("critic_lr needs cost_critic_update='fused' (the separate learner is SB3's PPO.train, "
                                 "one learning rate for all): drop critic_lr or use the fused update")
        self.critic_lr = None if critic_lr is None else float(critic_lr)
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
            normalize_advantage, lambda_window=lambda_window, cost_scale=cost_scale,
        )
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ the fused learner
    def _setup_model(self) -> None:
        super()._setup_model()
        policy = self.policy
        if self.cost_critic_update == "fused" and policy.optimizer_class is th.optim.Adam:
            # torch's fused CPU Adam: one kernel per tensor instead of about ten (the same update rule)
            kwargs = {**policy.optimizer_kwargs}
            kwargs.setdefault("fused", True)
            params = policy.parameters()
            if self.critic_lr is not None:  # the critics in their own group, at their own rate
                critic_ids = {id(p) for p in self._critic_parameters()}
                params = [{"params": [p for p in policy.parameters() if id(p) not in critic_ids]},
                          {"params": [p for p in policy.parameters() if id(p) in critic_ids]}]
            policy.optimizer = th.optim.Adam(params, lr=self.lr_schedule(1), **kwargs)

    def _critic_parameters(self) -> list[th.nn.Parameter]:
        """The reward critic's (its MLP branch and head) and the cost critic's parameters."""
        policy = self.policy  # a learned features extractor stays in the policy's group
        return [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters(),
                *policy.cost_value_net.parameters()]

    def _excluded_save_params(self) -> list[str]:
        # the kernels' views of the weights are rebuilt from the loaded policy, never saved
        return [*super()._excluded_save_params(), "_stacks"]

    def _fused_layers(self) -> dict | None:
        """The policy's MLPs as :class:`~clsafe.agents.kernels.DenseStack` objects, or None where the kernels do not
        apply (another kernel branch, or a policy they cannot compute: then the torch modules run).

        Built once and kept while the policy and its parameters are the same objects.
        """
        policy = self.policy
        cache = getattr(self, "_stacks", None)
        if cache is not None and cache[0] is policy and (cache[1] is None
                                                         or all(s.is_current() for s in cache[1].values())):
            return cache[1]
        stacks = None
        plain = (numerics.kernel_branch() != "compatible"
                 and isinstance(policy.action_dist, DiagGaussianDistribution) and not self.use_sde
                 and isinstance(policy.pi_features_extractor, FlattenExtractor)
                 and isinstance(policy.vf_features_extractor, FlattenExtractor)
                 and isinstance(self.observation_space, spaces.Box) and len(self.observation_space.shape) == 1
                 and kernels.supported(policy.mlp_extractor.policy_net, policy.action_net)
                 and kernels.supported(policy.mlp_extractor.value_net, policy.value_net)
                 and kernels.supported(policy.cost_value_net))
        if plain:
            kernels.ensure_ready()
            stacks = {"pi": kernels.DenseStack(kernels.mlp_layers(policy.mlp_extractor.policy_net, policy.action_net)),
                      "vf": kernels.DenseStack(kernels.mlp_layers(policy.mlp_extractor.value_net, policy.value_net)),
                      "vc": kernels.DenseStack(kernels.mlp_layers(policy.cost_value_net))}
        self._stacks = (policy, stacks)
        return stacks

    def _rollout_policy(self, obs: np.ndarray) -> tuple[np.ndarray, th.Tensor, th.Tensor]:
        """SB3's ``policy(obs)`` (a Gaussian sample, its log-prob, the value) without SB3's per-call objects.

        The Gaussian sample is ``mean + std * noise`` with ``noise`` from torch's generator (as SB3's
        ``torch.normal``), its log-prob the Gaussian's, ``-noise^2 / 2 - log std - log sqrt(2 pi)`` summed
        over the action's dimensions; the MLPs on the pinned kernels where :meth:`_fused_layers` gives them.
        """
        layers = self._fused_layers() if self.cost_critic_update == "fused" else None
        if layers is None:
            return super()._rollout_policy(obs)
        flat = np.asarray(obs, dtype=np.float32).reshape(len(obs), -1)
        mean = layers["pi"].numpy(flat)
        values = layers["vf"].numpy(flat)
        log_std = self.policy.log_std.detach().numpy()
        noise = th.randn(mean.shape).numpy()
        actions = mean + np.exp(log_std) * noise
        # log N(a; mean, std) with (a - mean) / std = noise: -noise^2 / 2 - log std - log sqrt(2 pi), summed
        log_probs = (-0.5 * noise * noise - log_std - np.float32(_LOG_SQRT_2PI)).sum(axis=1)
        return actions, th.from_numpy(values), th.from_numpy(log_probs)

    def _kernel_minibatch(self, batch, stacks: dict, clip_range: float, clip_range_vf: float | None):
        """One minibatch's losses on the pinned kernels, and the closure that writes their gradients.

        The loss is SB3's PPO loss plus the cost critic's, ``L = L_clip + c_e L_ent + c_v L_V + L_C`` with
        ``L_clip = -mean(min(A r, A clip(r, 1 - eps, 1 + eps)))`` on the combined advantage of Eq. 4.4,
        ``r = exp(log pi(a|s) - log pi_old(a|s))``, ``L_V = mean((R - V)^2)``, ``L_C = mean((R_C - V_C)^2)`` and
        ``L_ent = -sum_j (1/2 + log sqrt(2 pi) + log sigma_j)``. Its gradient, by hand:
        ``dL/dlog pi = -A r [A r <= A clip(r)] / n``; ``dlog pi/dmu = (a - mu) / sigma^2``;
        ``dlog pi/dlog sigma = (a - mu)^2 / sigma^2 - 1``; ``dL/dV = 2 c_v (V - R) / n`` (zero where the value
        clip holds it); ``dL/dV_C = 2 (V_C - R_C) / n``; then backpropagation through each MLP
        (:func:`clsafe.agents.kernels.train_backward`).

        Returns:
            ``(stats, step)``: the minibatch's losses, clip fraction and approximate KL (floats), and a
            function that writes every parameter's ``.grad``.
        """
        n = len(batch.observations)
        obs = batch.observations.numpy().reshape(n, -1)
        actions = batch.actions.numpy().reshape(n, -1)
        old_log_prob, adv = batch.old_log_prob.numpy(), batch.advantages.numpy()
        returns, cost_returns = batch.returns.numpy(), batch.cost_returns.numpy()
        mean, keep_pi = kernels.train_forward(stacks["pi"], obs)
        values, keep_vf = kernels.train_forward(stacks["vf"], obs)
        cost_values, keep_vc = kernels.train_forward(stacks["vc"], obs)
        values, cost_values = values[:, 0], cost_values[:, 0]
        log_std = self.policy.log_std.detach().numpy()
        inv_var = np.exp(-2.0 * log_std)
        diff = actions - mean
        sq = diff * diff * inv_var
        log_prob = (-0.5 * sq - log_std - np.float32(_LOG_SQRT_2PI)).sum(axis=1)
        log_ratio = log_prob - old_log_prob
        ratio = np.exp(log_ratio)
        surr1 = adv * ratio
        surr2 = adv * np.clip(ratio, 1 - clip_range, 1 + clip_range)
        value_mask = None
        if clip_range_vf is not None:
            old_values = batch.old_values.numpy()
            delta = values - old_values
            value_mask = np.abs(delta) <= clip_range_vf
            values = old_values + np.clip(delta, -clip_range_vf, clip_range_vf)
        v_err, c_err = values - returns, cost_values - cost_returns
        entropy = float((0.5 + _LOG_SQRT_2PI + log_std).sum())
        stats = {"pg": float(-np.minimum(surr1, surr2).mean()), "vf": float((v_err * v_err).mean()),
                 "vc": float((c_err * c_err).mean()), "ent": -entropy,
                 "clip": float((np.abs(ratio - 1) > clip_range).mean()), "kl": float(((ratio - 1) - log_ratio).mean())}
        stats["loss"] = stats["pg"] + self.ent_coef * stats["ent"] + self.vf_coef * stats["vf"] + stats["vc"]

        def step() -> None:
            g_lp = np.where(surr1 <= surr2, -surr1 / n, 0.0).astype(np.float32)
            g_mean = g_lp[:, None] * diff * inv_var
            g_log_std = (g_lp[:, None] * (sq - 1.0)).sum(axis=0) - np.float32(self.ent_coef)
            g_v = (2.0 * self.vf_coef / n) * v_err
            if value_mask is not None:
                g_v = g_v * value_mask
            g_vc = (2.0 / n) * c_err
            for name, keep, grad in (("pi", keep_pi, g_mean), ("vf", keep_vf, g_v[:, None]),
                                     ("vc", keep_vc, g_vc[:, None])):
                kernels.set_grads(stacks[name], kernels.train_backward(stacks[name], keep, grad))
            self.policy.log_std.grad = th.from_numpy(np.ascontiguousarray(g_log_std, dtype=np.float32))

        return stats, step

    def train(self) -> None:
        """PPO's clipped update on the combined advantage of Eq. 4.4, with the cost critic in the same pass.

        ``cost_critic_update="separate"``: the parent's update, then the cost critic on its own
        (:meth:`ConstrainedOnPolicyMixin.train`).
        """
        if self.cost_critic_update == "separate":
            return super().train()
        policy = self.policy
        policy.set_training_mode(True)
        self._update_learning_rate(policy.optimizer)
        if self.critic_lr is not None and len(policy.optimizer.param_groups) == 2:
            policy.optimizer.param_groups[1]["lr"] = self.critic_lr
        clip_range = self.clip_range(self._current_progress_remaining)  # type: ignore[operator]
        clip_range_vf = None
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)  # type: ignore[operator]
        stacks = self._fused_layers()
        cost_params = list(policy.cost_value_net.parameters())
        cost_ids = {id(p) for p in cost_params}
        main_params = [p for p in policy.parameters() if id(p) not in cost_ids]
        logs: dict[str, list[float]] = {k: [] for k in ("pg", "vf", "vc", "ent", "clip", "kl", "loss")}
        buffer = self.rollout_buffer
        continue_training = True
        for epoch in range(self.n_epochs):
            for batch in buffer.get(self.batch_size):
                if stacks is not None:
                    stats, step = self._kernel_minibatch(batch, stacks, clip_range, clip_range_vf)
                else:
                    stats, step = self._autograd_minibatch(batch, clip_range, clip_range_vf)
                for key, value in stats.items():
                    logs[key].append(value)
                if self.target_kl is not None and stats["kl"] > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {stats['kl']:.2f}")
                    break
                step()
                th.nn.utils.clip_grad_norm_(main_params, self.max_grad_norm, foreach=True)
                th.nn.utils.clip_grad_norm_(cost_params, self.max_grad_norm, foreach=True)
                policy.optimizer.step()
            self._n_updates += 1
            if not continue_training:
                break
        mean = {k: float(np.mean(v)) if v else float("nan") for k, v in logs.items()}
        record = self.logger.record
        record("train/entropy_loss", mean["ent"])
        record("train/policy_gradient_loss", mean["pg"])
        record("train/value_loss", mean["vf"])
        record("train/cost_value_loss", mean["vc"])
        record("train/approx_kl", mean["kl"])
        record("train/clip_fraction", mean["clip"])
        record("train/loss", logs["loss"][-1] if logs["loss"] else float("nan"))
        row = self.epoch_metrics[-1]  # this rollout's, from _end_epoch
        record("train/explained_variance", row["RewardEV"])
        record("train/cost_explained_variance", row["CostEV"])
        record("train/std", float(th.exp(policy.log_std.detach()).mean()))
        record("train/n_updates", self._n_updates, exclude="tensorboard")
        record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            record("train/clip_range_vf", clip_range_vf)

    def _autograd_minibatch(self, batch, clip_range: float, clip_range_vf: float | None):
        """:meth:`_kernel_minibatch`'s loss with torch's autograd over SB3's modules (any policy, any branch)."""
        values, log_prob, entropy = self.policy.evaluate_actions(batch.observations, batch.actions)
        values, cost_values = values.flatten(), self.policy.predict_cost_values(batch.observations).flatten()
        log_ratio = log_prob - batch.old_log_prob
        ratio = th.exp(log_ratio)
        adv = batch.advantages
        surr = th.min(adv * ratio, adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
        policy_loss = -surr.mean()
        if clip_range_vf is not None:
            values = batch.old_values + th.clamp(values - batch.old_values, -clip_range_vf, clip_range_vf)
        value_loss = F.mse_loss(batch.returns, values)
        cost_loss = F.mse_loss(batch.cost_returns, cost_values)
        entropy_loss = -th.mean(entropy)
        loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss + cost_loss
        with th.no_grad():
            stats = {"pg": float(policy_loss), "vf": float(value_loss), "vc": float(cost_loss),
                     "ent": float(entropy_loss), "clip": float(th.mean((th.abs(ratio - 1) > clip_range).float())),
                     "kl": float(th.mean((ratio - 1) - log_ratio)), "loss": float(loss)}

        def step() -> None:
            self.policy.optimizer.zero_grad()
            loss.backward()

        return stats, step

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
