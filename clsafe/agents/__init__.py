"""Constrained RL agents on stable-baselines3 (thesis §4.1.3, §5.1), their metrics and evaluation.

* :class:`PPOLagrangian` (subclass of SB3 ``PPO``) and :class:`TRPOLagrangian` (subclass of
  sb3-contrib ``TRPO``): the Lagrangian method of Eq. 4.4 with a cost critic.
* :class:`PPOLagrangianChannel` and :class:`TRPOLagrangianChannel` (beyond the thesis, Chapter 06): the
  same agents with the neighbourhood penalty as their own advantage term (:mod:`clsafe.agents.channel`);
  :func:`agent_class` picks the class a training config names (:mod:`clsafe.agents.registry`).
* :func:`evaluate`: test episodes -> EpRet / EpCost / EpLen, AverageEpRet, AverageEpCost,
  PercentageSafe and the recorded robot positions (§4.2.1).
* :mod:`clsafe.agents.lagrange`: the multiplier (softplus + Adam, or PID).
* :mod:`clsafe.agents.metrics`: the per-epoch table (``model.epoch_metrics``).

Importing this package imports torch and stable-baselines3.  Defined in Chapter 01.
"""

from clsafe.agents.buffers import CostRolloutBuffer
from clsafe.agents.channel import ChannelRolloutBuffer, PPOLagrangianChannel, TRPOLagrangianChannel
from clsafe.agents.evaluate import Evaluation, RandomPolicy, evaluate
from clsafe.agents.lagrange import LagrangeMultiplier, NoLagrangian, PIDLagrangian
from clsafe.agents.metrics import METRIC_NAMES, metrics_table
from clsafe.agents.policies import CostActorCriticPolicy
from clsafe.agents.ppo_lag import PPOLagrangian
from clsafe.agents.registry import agent_class
from clsafe.agents.trpo_lag import TRPOLagrangian

__all__ = [
    "PPOLagrangian",
    "TRPOLagrangian",
    "PPOLagrangianChannel",
    "TRPOLagrangianChannel",
    "agent_class",
    "evaluate",
    "RandomPolicy",
    "Evaluation",
    "LagrangeMultiplier",
    "PIDLagrangian",
    "NoLagrangian",
    "CostRolloutBuffer",
    "ChannelRolloutBuffer",
    "CostActorCriticPolicy",
    "METRIC_NAMES",
    "metrics_table",
]
