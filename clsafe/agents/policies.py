"""Actor-critic policy with a separate cost critic ``V_C`` (thesis §4.1.3).

:class:`CostActorCriticPolicy` is SB3's ``ActorCriticPolicy`` plus ``cost_value_net``, an
MLP with the critic's hidden sizes that predicts the discounted cost return, as the
``vc`` head of safety-starter-agents' ``mlp_actor_critic`` (``safe_rl/pg/network.py``).
It is built inside ``_build_mlp_extractor``, i.e. *before* ``_build`` creates the
optimizer, so its parameters are in ``policy.optimizer`` and are saved/loaded with the
policy.  Its name contains ``value`` so that sb3-contrib's TRPO leaves it out of the
natural-gradient step (``TRPO._compute_actor_grad`` skips such parameters).

``penalty_critic=True`` (beyond the thesis, :mod:`clsafe.penalty`'s ``mode="channel"``) adds
``penalty_value_net``, the same MLP again, which predicts the discounted penalty return ``V_P``:
the baseline of the penalty's own advantage term. It is built only when asked, after the cost
critic, so every other policy draws the same initial weights as before.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from torch import nn

__all__ = ["CostActorCriticPolicy"]


class CostActorCriticPolicy(ActorCriticPolicy):
    """SB3 ``MlpPolicy`` with an extra cost value head; same constructor arguments plus ``penalty_critic``."""

    cost_value_net: nn.Sequential
    penalty_value_net: nn.Sequential | None

    def __init__(self, *args, penalty_critic: bool = False, **kwargs):
        if not isinstance(penalty_critic, bool):
            raise ValueError(f"penalty_critic must be True or False (a penalty value head or none), got {penalty_critic!r}")
        self.penalty_critic = penalty_critic
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "penalty_critic": self.penalty_critic}

    def _critic_hidden_sizes(self) -> list[int]:
        arch = self.net_arch
        if isinstance(arch, dict):
            return list(arch.get("vf", []))
        return list(arch or [])

    def _build_mlp_extractor(self) -> None:
        super()._build_mlp_extractor()
        self.cost_value_net = self._value_mlp()
        self.penalty_value_net = self._value_mlp() if self.penalty_critic else None

    def _value_mlp(self) -> nn.Sequential:
        """An MLP with the critic's hidden sizes and one output, initialised as SB3's critic."""
        layers: list[nn.Module] = []
        last = self.features_dim
        for size in self._critic_hidden_sizes():
            layers += [nn.Linear(last, size), self.activation_fn()]
            last = size
        hidden = nn.Sequential(*layers)
        head = nn.Linear(last, 1)
        if self.ortho_init:
            # the gains SB3 uses for its own critic: sqrt(2) hidden, 1 for the output
            hidden.apply(partial(self.init_weights, gain=np.sqrt(2)))
            head.apply(partial(self.init_weights, gain=1.0))
        return nn.Sequential(hidden, head)

    def predict_cost_values(self, obs: th.Tensor) -> th.Tensor:
        """``V_C(s)``, shape ``(batch, 1)``."""
        features = BasePolicy.extract_features(self, obs, self.vf_features_extractor)
        return self.cost_value_net(features)

    def predict_penalty_values(self, obs: th.Tensor) -> th.Tensor:
        """``V_P(s)``, shape ``(batch, 1)``; needs ``penalty_critic=True``."""
        if self.penalty_value_net is None:
            raise ValueError("this policy has no penalty critic: build it with policy_kwargs={'penalty_critic': True} "
                             "(the agents' penalty_critic=True)")
        features = BasePolicy.extract_features(self, obs, self.vf_features_extractor)
        return self.penalty_value_net(features)
