"""The neighbourhood penalty: retraining with the learned constraint (thesis §4.3, Eq. 4.9-4.10, Fig. 4.5).

Introduced in Chapter 05, "Training with prior knowledge".

* :func:`neighbourhood` / :func:`neighbourhood_offsets` -- the 32 points of N(i) (Fig. 4.5; drawn by
  :func:`clsafe.viz.plot_neighbourhood`);
* :func:`neighbourhood_penalty` -- p(i) of Eq. 4.9 for one position or a batch;
* :class:`NeighbourhoodPenalty` -- gymnasium wrapper, ``r_p = r - p`` (Eq. 4.10);
* :class:`VecNeighbourhoodPenalty` -- stable-baselines3 VecEnv wrapper, one batched
  formula evaluation per step (§5.3);
* :func:`compile_formula` -- a learned formula as stacked arrays, for a fast per-step call;
* :class:`ConstantPenalty` (the thesis's P = 0.1), :class:`AdaptivePenalty`
  (beyond the thesis: P follows the recent episode cost) and :class:`RampPenalty`
  (beyond the thesis: P ramps from the reward's per-step scale to the thesis's P), built by
  :func:`make_coefficient`, which checks ``P < R_s and P < R_d`` (§4.3.2).

``VecNeighbourhoodPenalty`` is imported lazily, so ``import clsafe.penalty`` pulls
in neither stable-baselines3 nor torch until it is used.
"""

from __future__ import annotations

from typing import Any

from clsafe.penalty.coefficient import (
    DEFAULT_P,
    AdaptivePenalty,
    ConstantPenalty,
    RampPenalty,
    check_P,
    check_penalty_rule,
    make_coefficient,
)
from clsafe.penalty.compiled import CompiledFormula, compile_formula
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
from clsafe.penalty.wrapper import NeighbourhoodPenalty

__all__ = [
    "DEFAULT_P",
    "NEIGHBOURHOOD_SIZE",
    "OUTER_RING_ROTATION",
    "POINTS_PER_RING",
    "AdaptivePenalty",
    "CompiledFormula",
    "ConstantPenalty",
    "NeighbourhoodPenalty",
    "NeighbourhoodScorer",
    "RampPenalty",
    "VecNeighbourhoodPenalty",
    "check_P",
    "check_formula",
    "check_penalty_rule",
    "compile_formula",
    "make_coefficient",
    "neighbourhood",
    "neighbourhood_offsets",
    "neighbourhood_penalty",
]


def __getattr__(name: str) -> Any:
    if name == "VecNeighbourhoodPenalty":
        from clsafe.penalty.vec_wrapper import VecNeighbourhoodPenalty

        return VecNeighbourhoodPenalty
    raise AttributeError(f"module 'clsafe.penalty' has no attribute {name!r}")
