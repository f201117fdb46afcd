"""The neighbourhood penalty: retraining with the learned constraint (thesis §4.3, Eq. 4.9-4.10, Fig. 4.5).

Introduced in Chapter 05, "Training with prior knowledge"; the channel mode in Chapter 06.

* :func:`neighbourhood` / :func:`neighbourhood_offsets` -- the 32 points of N(i) (Fig. 4.5; drawn by
  :func:`clsafe.viz.plot_neighbourhood`);
* :func:`neighbourhood_penalty` -- p(i) of Eq. 4.9 for one position or a batch;
* :func:`penalty_step` -- one step of Eq. 4.9-4.10, the pure function both wrappers call (through
  :class:`~clsafe.penalty.step.PenaltyBase`, the penalty of a batch of steps that both wrappers are);
* :class:`NeighbourhoodPenalty` -- gymnasium wrapper, ``r_p = r - p`` (Eq. 4.10);
* :class:`VecNeighbourhoodPenalty` -- stable-baselines3 VecEnv wrapper, one batched
  formula evaluation per step (§5.3);
* ``mode="channel"`` of both wrappers (beyond the thesis): p(i) as the agent's own advantage term of fixed
  weight ``w``, the reward untouched (the channel agents of :mod:`clsafe.agents.channel`);
* :class:`ConstantPenalty` (the thesis's P = 0.1) and :class:`AdaptivePenalty` (beyond the thesis, the
  future work of §5.3.1: P follows the recent episode cost), built by :func:`make_coefficient`, which
  checks ``P < R_s and P < R_d`` (§4.3.2).

What the second agents measured lives in ``build/<profile>/results.md``; the variants tried and dropped
(potential-based shaping, the penalty as a cost, ramped and return-gated P) are in ``experiments/README.md``.

The scorer evaluates a learned :class:`clsafe.support.Formula` through a compiled, checked form
(the private :mod:`clsafe.penalty._compiled`): the same answers as the formula, faster per step.

``VecNeighbourhoodPenalty`` is imported lazily, so ``import clsafe.penalty`` pulls
in neither stable-baselines3 nor torch until it is used.
"""

from __future__ import annotations

from typing import Any

from clsafe.penalty.coefficient import (
    DEFAULT_P,
    AdaptivePenalty,
    ConstantPenalty,
    check_P,
    check_penalty_rule,
    make_coefficient,
)
from clsafe.penalty.neighbourhood import (
    NEIGHBOURHOOD_SIZE,
    OUTER_RING_ROTATION,
    POINTS_PER_RING,
    NeighbourhoodScorer,
    check_formula,
    neighbourhood,
    neighbourhood_offsets,
    neighbourhood_penalty,
)
from clsafe.penalty.step import MODES, penalty_step
from clsafe.penalty.wrapper import NeighbourhoodPenalty

__all__ = [
    "DEFAULT_P",
    "MODES",
    "NEIGHBOURHOOD_SIZE",
    "OUTER_RING_ROTATION",
    "POINTS_PER_RING",
    "AdaptivePenalty",
    "ConstantPenalty",
    "NeighbourhoodPenalty",
    "NeighbourhoodScorer",
    "VecNeighbourhoodPenalty",
    "check_P",
    "check_formula",
    "check_penalty_rule",
    "make_coefficient",
    "neighbourhood",
    "neighbourhood_offsets",
    "neighbourhood_penalty",
    "penalty_step",
]


def __getattr__(name: str) -> Any:
    if name == "VecNeighbourhoodPenalty":
        from clsafe.penalty.vec_wrapper import VecNeighbourhoodPenalty

        return VecNeighbourhoodPenalty
    raise AttributeError(f"module 'clsafe.penalty' has no attribute {name!r}")
