"""The neighbourhood penalty: retraining with the learned constraint (thesis §4.3, Eq. 4.9-4.10, Fig. 4.5).

Introduced in Chapter 05, "Training with prior knowledge".

* :func:`neighbourhood` / :func:`neighbourhood_offsets` -- the 32 points of N(i) (Fig. 4.5; drawn by
  :func:`clsafe.viz.plot_neighbourhood`);
* :func:`neighbourhood_penalty` -- p(i) of Eq. 4.9 for one position or a batch;
* :class:`NeighbourhoodPenalty` -- gymnasium wrapper, ``r_p = r - p`` (Eq. 4.10);
* :class:`VecNeighbourhoodPenalty` -- stable-baselines3 VecEnv wrapper, one batched
  formula evaluation per step (§5.3);
* :func:`compile_formula` -- a learned formula as stacked arrays, for a fast per-step call;
* ``mode="cost"`` of both wrappers (beyond the thesis): p(i) as a cost for the agent's cost critic, the
  reward untouched (:mod:`clsafe.penalty.wrapper`);
* :class:`ConstantPenalty` (the thesis's P = 0.1), :class:`AdaptivePenalty`
  (beyond the thesis: P follows the recent episode cost) and :class:`RampPenalty`
  (beyond the thesis: P ramps from the reward's per-step scale to the thesis's P), built by
  :func:`make_coefficient`, which checks ``P < R_s and P < R_d`` (§4.3.2).

Measured (standard profile, Env-1 layout 0, 1.2M steps = half the first agent's, 500 deterministic test
episodes, three training runs each, mean ± sample std; first agent: 98.8 % safe, AvgEpRet 7.59):

=========================  ==============  ===============
second agent               % safe          AvgEpRet
=========================  ==============  ===============
P = 0 (control)            81.2 ± 16.0     12.30 ± 2.22
P = 0.1 (thesis)           95.1 ± 4.0      0.05 ± 1.26
P = 0.024 (~ R_d d_s)      90.9 ± 14.8     2.15 ± 4.79
adaptive P                 98.3 ± 1.7      -2.10 ± 1.35
``mode="cost"``, P = 1     89.7 ± 7.9      -0.39 ± 10.00
=========================  ==============  ===============

The penalty buys safety against the same budget without it, and pays for it with the return: the
penalised agents learn to stay away from the hazards and rarely reach a goal (at P = 0.1 with a near
exact formula, 99.8 % safe and AvgEpRet -0.17, the robot covers a tenth of the first agent's distance
per step and spends 46 % of its steps outside the extents). Single runs vary widely: two controls whose
rewards differ only in their last bits (P = 0 and P = 1e-9) tested at 64 % and 97 % safe episodes.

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
    ReturnGatedPenalty,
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
    "ReturnGatedPenalty",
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
