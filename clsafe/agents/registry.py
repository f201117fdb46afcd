"""Which class trains a config's agent: the thesis's PPO-/TRPO-Lagrangian, or its channel agent.

A training config (:func:`clsafe.pipeline.agent_config`) names ``algo`` and holds the resolved knobs,
among them the channel's weight ``penalty_advantage_weight``: 0 for every agent of the thesis,
``w > 0`` for a channel agent (:mod:`clsafe.agents.channel`, beyond the thesis). :func:`agent_class`
is the one place that turns the two into a class; the pipeline trains and loads through it.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

from clsafe.agents.channel import PPOLagrangianChannel, TRPOLagrangianChannel, check_weight
from clsafe.agents.ppo_lag import PPOLagrangian
from clsafe.agents.trpo_lag import TRPOLagrangian

__all__ = ["AGENTS", "CHANNEL_WEIGHT", "agent_class", "check_channel", "knob_defaults"]

#: algo -> (the thesis's agent, the same agent with the penalty channel).
AGENTS: dict[str, tuple[type, type]] = {
    "PPOLagrangian": (PPOLagrangian, PPOLagrangianChannel),
    "TRPOLagrangian": (TRPOLagrangian, TRPOLagrangianChannel),
}

#: The knob that holds the channel's weight w; 0 means no channel.
CHANNEL_WEIGHT = "penalty_advantage_weight"


def _pair(algo: str) -> tuple[type, type]:
    try:
        return AGENTS[algo]
    except KeyError:
        raise ValueError(f"algo must be one of {sorted(AGENTS)}, got {algo!r}") from None


def knob_defaults(algo: str) -> dict[str, Any]:
    """The constructor defaults of ``algo``'s thesis agent, and ``penalty_advantage_weight = 0`` (no channel)."""
    params = inspect.signature(_pair(algo)[0].__init__).parameters
    out = {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}
    out[CHANNEL_WEIGHT] = 0.0
    return out


def agent_class(algo: str, agent_kwargs: Mapping[str, Any] | None = None) -> tuple[type, dict[str, Any]]:
    """The class that trains ``algo`` with these knobs, and the keyword arguments to build it with.

    Args:
        algo: ``"PPOLagrangian"`` or ``"TRPOLagrangian"`` (a config's ``algo``).
        agent_kwargs: the config's resolved knobs; ``penalty_advantage_weight`` other than 0 picks the channel
            agent, which takes it, and 0 (or none) the thesis's agent, which has no such argument.
    """
    base, channel = _pair(algo)
    kwargs = dict(agent_kwargs or {})
    weight = kwargs.pop(CHANNEL_WEIGHT, 0.0)
    if weight == 0.0:
        return base, kwargs
    return channel, {**kwargs, CHANNEL_WEIGHT: weight}


def check_channel(mode: str | None, agent_kwargs: Mapping[str, Any] | None) -> None:
    """Refuse a penalty ``mode`` and agent knobs that disagree: ``mode="channel"`` needs ``w > 0``
    (:func:`~clsafe.agents.channel.check_weight`), and a weight acts only with ``mode="channel"``.
    """
    weight = (agent_kwargs or {}).get(CHANNEL_WEIGHT, 0.0)
    if mode == "channel":
        try:
            check_weight(weight)
        except ValueError as exc:
            raise ValueError(f"mode='channel' needs the channel agent's weight: pass agent_kwargs="
                             f"{{'{CHANNEL_WEIGHT}': w}} with w > 0 ({exc})") from None
    elif weight != 0.0:
        raise ValueError(f"agent_kwargs['{CHANNEL_WEIGHT}']={weight!r} only acts with mode='channel' (got "
                         f"mode={mode!r}): set mode='channel' or drop the weight")
