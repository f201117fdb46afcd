"""One step of the neighbourhood penalty (thesis Eq. 4.9-4.10), shared by both wrappers.

:func:`penalty_step` is a pure function of one step's reward, unsafe-neighbour count, coefficient
and mode: the gymnasium wrapper (:class:`clsafe.penalty.NeighbourhoodPenalty`) calls it once per
step, the VecEnv wrapper (:class:`clsafe.penalty.VecNeighbourhoodPenalty`) once per env and step,
so the two cannot disagree.

Modes:

* ``"absolute"`` -- the thesis's Eq. 4.10: ``r_p(i) = r(i) - p(i)``.
* ``"channel"`` (beyond the thesis, Chapter 06): the reward is left alone and ``p(i)`` is reported
  as ``info["penalty_channel"]``, which the channel agents (:mod:`clsafe.agents.channel`, e.g.
  :class:`clsafe.agents.PPOLagrangianChannel`) turn into their own advantage term,
  ``(A_r - lambda A_c - w A_p) / (1 + lambda)``. P then never enters the reward, so the rule
  ``P < R_s and P < R_d`` (§4.3.2) is not checked.
"""

from __future__ import annotations

from typing import Any

from clsafe.penalty.neighbourhood import NEIGHBOURHOOD_SIZE

__all__ = ["MODES", "UNCHECKED_MODES", "check_mode", "penalty_step"]

#: ``"absolute"``: Eq. 4.10 as printed (thesis); ``"channel"``: the penalty as its own advantage term.
MODES = ("absolute", "channel")

#: Modes in which P never enters the reward, so the rule ``P < R_s and P < R_d`` is not checked.
UNCHECKED_MODES = ("channel",)


def check_mode(mode: Any) -> str:
    """``mode`` checked against :data:`MODES`, or a ``ValueError`` naming the choices."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES} ('absolute' is the thesis's Eq. 4.10), got {mode!r}")
    return mode


def penalty_step(reward: float, unsafe: int, coef: float, mode: str) -> tuple[float, dict]:
    """The reward the agent sees and the info keys of one step (Eq. 4.9, Eq. 4.10).

    Args:
        reward: the environment's reward r(i) of the step.
        unsafe: how many of the 32 neighbours of N(i) the formula calls unsafe.
        coef: the coefficient P in force at this step.
        mode: one of :data:`MODES`.

    Returns:
        ``(r_p, keys)``: ``r_p = r - p`` in ``"absolute"`` mode and ``r`` in ``"channel"`` mode, and the
        keys to add to the step's info: ``penalty`` (what was subtracted), ``penalty_coef`` (P),
        ``unsafe_neighbours`` and, in ``"channel"`` mode, ``penalty_channel`` (p).
    """
    p = coef * unsafe / NEIGHBOURHOOD_SIZE  # Eq. 4.9: p(i) = P / 32 * #{unsafe neighbours}
    keys = {"penalty_coef": coef, "unsafe_neighbours": unsafe}
    if mode == "channel":
        keys["penalty_channel"], p = p, 0.0
    keys["penalty"] = p
    return float(reward) - p, keys  # Eq. 4.10
