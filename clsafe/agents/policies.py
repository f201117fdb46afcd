"""Actor-critic policy with a separate cost critic ``V_C`` (thesis §4.1.3).

:class:`CostActorCriticPolicy` is SB3's ``ActorCriticPolicy`` plus ``cost_value_net``, an
MLP with the critic's hidden sizes that predicts the discounted cost return, as the
``vc`` head of safety-starter-agents' ``mlp_actor_critic`` (``safe_rl/pg/network.py``).
It is built inside ``_build_mlp_extractor``, i.e. *before* ``_build`` creates the
optimizer, so its parameters are in ``policy.optimizer`` and are saved/loaded with the
policy.  Its name contains ``value`` so that sb3-contrib's TRPO leaves it out of the
natural-gradient step (``TRPO._compute_actor_grad`` skips such parameters).
"""

from __future__ import annotations

from functools import partial

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from torch import nn

__all__ = ["CostActorCriticPolicy"]


class CostActorCriticPolicy(ActorCriticPolicy):
    """SB3 ``MlpPolicy`` with an extra cost value head; the same constructor arguments."""

    cost_value_net: nn.Sequential

    def _critic_hidden_sizes(self) -> list[int]:
        arch = self.net_arch
        if isinstance(arch, dict):
            return list(arch.get("vf", []))
        return list(arch or [])

    def _build_mlp_extractor(self) -> None:
        super()._build_mlp_extractor()
        self.cost_value_net = self._value_mlp()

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
