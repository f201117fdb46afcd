"""What PPO-Lagrangian and TRPO-Lagrangian share, as a mixin over SB3's on-policy algorithms.

The Lagrangian method of thesis §4.1.3 (Eq. 4.4) added to an SB3 ``OnPolicyAlgorithm``
by overriding the smallest methods that do the job:

* ``_setup_model`` -- a :class:`~clsafe.agents.buffers.CostRolloutBuffer`, a policy with a
  cost critic (:class:`~clsafe.agents.policies.CostActorCriticPolicy`) and the multiplier
  (:mod:`clsafe.agents.lagrange`);
* ``collect_rollouts`` -- SB3's loop, plus ``info["cost"]`` per step, the cost critic's
  values (one batched pass over the rollout's states at its end), the time-out bootstrap of the cost (``c += cost_gamma * V_C(s_T)``, as SB3 does
  for the reward, SB3 issue #633), and at the end of the rollout, *before* the policy
  update: the lambda update from the mean episodic cost of the rollout's finished
  episodes against ``cost_limit`` z, the combined advantage ``(A_r - lam A_c)/(1 + lam)``
  and the per-epoch metrics (:mod:`clsafe.agents.metrics`);
* ``train`` -- the parent's unchanged PPO/TRPO update on the combined advantage (its own
  per-minibatch normalisation is switched off: normalisation happens over the full batch),
  then regression of the cost critic on the cost returns.
* ``_rollout_extras`` -- what else one step's infos give the buffer: nothing here; the channel
  agents of :mod:`clsafe.agents.channel` (beyond the thesis) read their penalty through it.

Save/load (SB3's zip) keeps the cost critic (inside the policy), lambda and the
multiplier's Adam state (``lagrange``, ``lagrange.optimizer`` state dicts), the per-epoch
table and the running cost statistics, so a checkpoint resumes training where it stopped.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import explained_variance, obs_as_tensor, safe_mean
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as F

from clsafe.agents.buffers import CostRolloutBuffer
from clsafe.agents.lagrange import LAGRANGIANS, LagrangeMultiplier, make_lagrangian
from clsafe.agents.metrics import EpisodeTracker, channel_penalties, step_costs
from clsafe.agents.policies import CostActorCriticPolicy

__all__ = ["ConstrainedOnPolicyMixin", "with_log_std_init"]


def with_log_std_init(policy_kwargs: dict[str, Any] | None, log_std_init: float | None) -> dict[str, Any] | None:
    """``policy_kwargs`` with the Gaussian policy's initial log std (None: keep SB3's 0.0 or what is given).

    Raises:
        ValueError: if ``policy_kwargs`` already sets another ``log_std_init``.
    """
    if log_std_init is None:
        return policy_kwargs
    if not np.isfinite(float(log_std_init)):
        raise ValueError(f"log_std_init must be a finite number (safety-starter-agents uses -0.5), got {log_std_init!r}")
    kwargs = dict(policy_kwargs or {})
    if "log_std_init" in kwargs and float(kwargs["log_std_init"]) != float(log_std_init):
        raise ValueError(
            f"log_std_init={log_std_init!r} and policy_kwargs['log_std_init']={kwargs['log_std_init']!r} disagree; set one"
        )
    kwargs["log_std_init"] = float(log_std_init)
    return kwargs


class ConstrainedOnPolicyMixin:
    """Lagrangian constraint handling for an SB3 on-policy algorithm (put it first in the MRO)."""

    # set by the concrete class's __init__ before _setup_model
    cost_limit: float
    cost_gamma: float
    cost_lam: float
    penalty_init: float
    penalty_lr: float
    penalty_param_loss: bool
    lagrangian: str
    pid_kwargs: dict[str, Any]
    normalize_reward_advantage: bool
    epoch_metrics: list[dict]

    def _init_constraint_params(
        self,
        cost_limit: float,
        cost_gamma: float,
        cost_lam: float,
        penalty_init: float,
        penalty_lr: float,
        penalty_param_loss: bool,
        lagrangian: str,
        pid_kwargs: dict[str, Any] | None,
        normalize_advantage: bool,
        lambda_window: int | None = None,
        cost_scale: float = 1.0,
    ) -> None:
        if isinstance(cost_scale, bool) or not isinstance(cost_scale, (int, float, np.floating)) \
                or not math.isfinite(float(cost_scale)) or float(cost_scale) <= 0:
            raise ValueError(f"cost_scale must be a finite number > 0 (the factor on the costs the cost critic "
                             f"learns; 1 keeps them as they are), got {cost_scale!r}")
        self.cost_scale = float(cost_scale)
        if lambda_window is not None and (isinstance(lambda_window, bool) or not isinstance(lambda_window, (int, np.integer))
                                          or int(lambda_window) < 1):
            raise ValueError(f"lambda_window must be None (lambda from each rollout's finished episodes) or an integer "
                             f">= 1 (lambda every epoch from the last lambda_window episodes), got {lambda_window!r}")
        self.lambda_window = None if lambda_window is None else int(lambda_window)
        self._cost_window: deque[float] = deque(maxlen=self.lambda_window)
        self.cost_limit = float(cost_limit)
        self.cost_gamma = float(cost_gamma)
        self.cost_lam = float(cost_lam)
        self.penalty_init = float(penalty_init)
        self.penalty_lr = float(penalty_lr)
        self.penalty_param_loss = bool(penalty_param_loss)
        self.lagrangian = str(lagrangian)
        self.pid_kwargs = dict(pid_kwargs or {})
        self.normalize_reward_advantage = bool(normalize_advantage)
        self.epoch_metrics = []
        self._tracker: EpisodeTracker | None = None
        if self.lagrangian not in LAGRANGIANS:
            raise ValueError(
                f"lagrangian must be 'adam' (safety-starter-agents), 'pid' (Stooke et al. 2020) or 'none' "
                f"(lambda = 0: the unconstrained reference), got {lagrangian!r}"
            )
        if self.pid_kwargs and self.lagrangian != "pid":
            raise ValueError("pid_kwargs is only used with lagrangian='pid'; drop it or set lagrangian='pid'")

    # ------------------------------------------------------------------ model set-up
    def _setup_model(self) -> None:
        if self.rollout_buffer_class is None:
            self.rollout_buffer_class = CostRolloutBuffer
        if not issubclass(self.rollout_buffer_class, CostRolloutBuffer):
            raise ValueError(
                f"rollout_buffer_class must be a CostRolloutBuffer subclass (it stores costs), "
                f"got {self.rollout_buffer_class.__name__}; leave it as None"
            )
        self.rollout_buffer_kwargs = {
            **self.rollout_buffer_kwargs,
            "cost_gamma": self.cost_gamma,
            "cost_lam": self.cost_lam,
        }
        super()._setup_model()  # type: ignore[misc]
        if not isinstance(self.policy, CostActorCriticPolicy):
            raise ValueError(
                f"the policy must be a CostActorCriticPolicy (it has the cost critic), got "
                f"{type(self.policy).__name__}; use policy='MlpPolicy'"
            )
        if self.lagrangian == "adam":
            self.lagrange = make_lagrangian(
                "adam", self.cost_limit, self.penalty_init, self.penalty_lr, penalty_param_loss=self.penalty_param_loss
            )
        else:
            self.lagrange = make_lagrangian(self.lagrangian, self.cost_limit, self.penalty_init, self.penalty_lr,
                                            **self.pid_kwargs)
        if getattr(self, "_tracker", None) is None:
            self._tracker = EpisodeTracker(self.n_envs)

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's seeding (random, numpy, torch, ``action_space``, env) plus torch's deterministic mode."""
        super().set_random_seed(seed)  # type: ignore[misc]
        if seed is not None:
            th.use_deterministic_algorithms(True, warn_only=True)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()  # type: ignore[misc]
        state_dicts = [*state_dicts, "lagrange"]
        if isinstance(getattr(self, "lagrange", None), LagrangeMultiplier):
            state_dicts.append("lagrange.optimizer")
        return state_dicts, tensors

    def _setup_learn(self, total_timesteps, callback=None, reset_num_timesteps=True, tb_log_name="run", progress_bar=False):
        last_obs = self._last_obs
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)  # type: ignore[misc]
        tracker = self._tracker
        if tracker is None or reset_num_timesteps:
            self._tracker = EpisodeTracker(self.env.num_envs)
            if reset_num_timesteps:
                self.epoch_metrics = []
        elif tracker.n_envs != self.env.num_envs or self._last_obs is not last_obs:
            # the env was reset: forget the episodes in progress, keep the cumulative cost
            fresh = EpisodeTracker(self.env.num_envs)
            fresh.cumulative_cost, fresh.total_steps = tracker.cumulative_cost, tracker.total_steps
            self._tracker = fresh
        return out

    # ------------------------------------------------------------------ properties
    @property
    def lam(self) -> float:
        """The current Lagrange multiplier lambda."""
        return self.lagrange.value

    # ------------------------------------------------------------------ rollouts
    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: CostRolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` with costs (see the module docstring)."""
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        tracker = self._tracker
        assert tracker is not None
        n_steps = 0
        rollout_buffer.reset()
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)
        callback.on_rollout_start()

        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                self.policy.reset_noise(env.num_envs)

            actions, values, log_probs = self._rollout_policy(self._last_obs)

            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)

            new_obs, rewards, dones, infos = env.step(clipped_actions)
            costs = step_costs(infos)
            self.num_timesteps += env.num_envs
            # before _update_info_buffer, so Monitor's episode dicts carry the summed cost "c"
            tracker.step(rewards, costs, dones, infos)
            if self.cost_scale != 1.0:  # the cost critic learns in these units; lambda and the metrics see raw costs
                costs = costs * self.cost_scale
            extras = self._rollout_extras(infos)

            callback.update_locals(locals())
            if not callback.on_step():
                return False

            self._update_info_buffer(infos, dones)
            n_steps += 1

            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)

            # time-out: bootstrap reward and cost with their critics (SB3 issue #633)
            for idx, done in enumerate(dones):
                if (
                    done
                    and infos[idx].get("terminal_observation") is not None
                    and infos[idx].get("TimeLimit.truncated", False)
                ):
                    terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    with th.no_grad():
                        terminal_value = self.policy.predict_values(terminal_obs)[0].item()
                        terminal_cost_value = self.policy.predict_cost_values(terminal_obs)[0].item()
                    rewards[idx] += self.gamma * terminal_value
                    costs[idx] += self.cost_gamma * terminal_cost_value

            rollout_buffer.add(
                self._last_obs,
                actions,
                rewards,
                self._last_episode_starts,
                values,
                log_probs,
                cost=costs,
                **extras,
            )
            self._last_obs = new_obs
            self._last_episode_starts = dones

        with th.no_grad():
            last_tensor = obs_as_tensor(new_obs, self.device)
            values = self.policy.predict_values(last_tensor)
            cost_values = self.policy.predict_cost_values(last_tensor)
            # V_C of every stored state in one batched pass: the policy is fixed during the
            # rollout, so this equals a per-step evaluation and keeps the step loop as SB3's
            rollout_buffer.cost_values[:] = self._batched_cost_values(rollout_buffer.observations)
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones, last_cost_values=cost_values)
        self._end_epoch(rollout_buffer)

        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _rollout_policy(self, obs: np.ndarray) -> tuple[np.ndarray, th.Tensor, th.Tensor]:
        """One rollout step's policy forward: sampled actions (numpy), values and log-probs (tensors).

        SB3's ``policy(obs)``; PPO-Lagrangian's fused learner overrides it with the same sample drawn on the
        pinned kernels (:mod:`clsafe.agents.kernels`).
        """
        with th.no_grad():
            obs_tensor = obs_as_tensor(obs, self.device)
            actions, values, log_probs = self.policy(obs_tensor)
        return actions.cpu().numpy(), values, log_probs

    def _rollout_extras(self, infos: Sequence[dict]) -> dict[str, Any]:
        """More ``rollout_buffer.add`` arguments from one step's infos: none for the thesis's agent.

        Raises:
            ValueError: if the env reports ``info["penalty_channel"]`` (a :mod:`clsafe.penalty` wrapper
                with ``mode="channel"``), a term this agent has not got.
        """
        if channel_penalties(infos) is not None:
            raise ValueError(
                f"the env reports info['penalty_channel'] (a penalty wrapper with mode='channel'), but "
                f"{type(self).__name__} has no penalty term: train it with the channel agent, "
                f"clsafe.agents.PPOLagrangianChannel or TRPOLagrangianChannel (penalty_advantage_weight = w > 0), "
                f"or wrap the env with mode='absolute' (Eq. 4.10)"
            )
        return {}

    def _batched_cost_values(self, observations: np.ndarray, chunk: int = 65_536) -> np.ndarray:
        """``V_C`` of ``(n_steps, n_envs, *obs_shape)`` observations, shape ``(n_steps, n_envs)``."""
        return self._batched_values(observations, self.policy.predict_cost_values, chunk)

    def _batched_values(self, observations: np.ndarray, predict, chunk: int = 65_536) -> np.ndarray:
        """``predict`` (a critic) of ``(n_steps, n_envs, *obs_shape)`` observations, shape ``(n_steps, n_envs)``."""
        n_steps, n_envs = observations.shape[:2]
        flat = observations.reshape(n_steps * n_envs, *observations.shape[2:])
        out = np.empty(n_steps * n_envs, dtype=np.float32)
        for start in range(0, len(flat), chunk):
            obs = obs_as_tensor(flat[start : start + chunk], self.device)
            out[start : start + chunk] = predict(obs).cpu().numpy().reshape(-1)
        return out.reshape(n_steps, n_envs)

    def _end_epoch(self, rollout_buffer: CostRolloutBuffer) -> None:
        """Lambda update (before the policy update), combined advantage and the epoch's metrics row."""
        tracker = self._tracker
        assert tracker is not None
        episodes = tracker.pop_finished()
        self.lagrange.cost_limit = self.cost_limit
        if self.lambda_window is not None:
            # every epoch, from the last `lambda_window` finished episodes (OmniSafe's rule): lambda moves in each
            # epoch, also in those where no robot's episode ended
            self._cost_window.extend(ep[1] for ep in episodes)
            costs = self._cost_window
        else:  # the rollout's finished episodes (Safety Gym's rule)
            costs = [ep[1] for ep in episodes]
        # no finished episode yet: nothing to measure J_C on
        lam = self.lagrange.update(float(np.mean(costs))) if costs else self.lagrange.value
        rollout_buffer.combine_advantages(
            lam,
            normalize_reward=self.normalize_reward_advantage,
            normalize_cost=True,  # A_c at unit std, as A_r (omnisafe's standardized_cost_adv)
        )
        row = tracker.epoch_row(len(self.epoch_metrics), self.num_timesteps, episodes, lam)
        # how well the critics predicted this rollout's returns, before this epoch's update
        row["RewardEV"] = float(explained_variance(rollout_buffer.values.flatten(), rollout_buffer.returns.flatten()))
        row["CostEV"] = float(explained_variance(rollout_buffer.cost_values.flatten(),
                                                 rollout_buffer.cost_returns.flatten()))
        self.epoch_metrics.append(row)
        for key in ("AverageEpRet", "AverageEpCost", "EpLen", "CostRate", "Lambda", "Episodes", "AverageEpPenalty"):
            self.logger.record(f"safe/{key}", row[key])
        if self.ep_info_buffer and "c" in self.ep_info_buffer[-1]:
            self.logger.record("rollout/ep_cost_mean", safe_mean([e.get("c", np.nan) for e in self.ep_info_buffer]))

    # ------------------------------------------------------------------ training
    def _cost_critic_passes(self, updates_done: int) -> int:
        """Passes over the buffer for the cost critic, given the parent's ``_n_updates`` increase."""
        raise NotImplementedError

    def _cost_critic_max_grad_norm(self) -> float:
        return 0.0

    def train(self) -> None:
        """The parent's policy/critic update on the combined advantage, then the cost critic."""
        n_updates = self._n_updates
        super().train()  # type: ignore[misc]
        self.policy.set_training_mode(True)
        max_norm = self._cost_critic_max_grad_norm()
        passes = self._cost_critic_passes(self._n_updates - n_updates)
        buffer = self.rollout_buffer
        losses = self._regress_critic(
            self.policy.cost_value_net, self.policy.predict_cost_values,
            lambda: buffer.critic_batches(self.batch_size, "cost_returns"), passes, max_norm)
        self.logger.record("train/cost_value_loss", float(np.mean(losses)) if losses else float("nan"))
        self.logger.record("train/cost_critic_passes", passes)
        self.logger.record("train/cost_explained_variance", self.epoch_metrics[-1]["CostEV"])  # this rollout's

    def _regress_critic(self, net, predict, batches, passes: int, max_norm: float) -> list[float]:
        """``passes`` of MSE regression of ``predict`` (the critic ``net``) on ``batches()``'s ``(obs, target)``
        minibatches with the policy's optimizer, ``net``'s gradient clipped to ``max_norm`` (0: no clipping)."""
        losses = []
        optimizer = self.policy.optimizer
        params = list(net.parameters())
        optimizer.zero_grad()  # every other parameter's gradient goes (to None): the optimizer steps only ``net``
        for _ in range(passes):
            for obs, target in batches():
                loss = F.mse_loss(target, predict(obs).flatten())
                for p in params:  # == optimizer.zero_grad() here: only net's parameters hold gradients
                    p.grad = None
                loss.backward()
                if max_norm > 0:
                    th.nn.utils.clip_grad_norm_(params, max_norm)
                optimizer.step()
                losses.append(loss.item())
        return losses
