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
* ``mode="channel"`` of both wrappers (beyond the thesis): p(i) as the agent's own advantage term of fixed
  weight ``w`` (``penalty_advantage_weight`` of :class:`clsafe.agents.PPOLagrangian`), the reward untouched;
* :class:`ConstantPenalty` (the thesis's P = 0.1), :class:`AdaptivePenalty`
  (beyond the thesis: P follows the recent episode cost), :class:`RampPenalty`
  (beyond the thesis: P ramps from ``P_start`` to the thesis's P, optionally after a delay) and
  :class:`ReturnGatedPenalty` (beyond the thesis: P scaled by the recent return over the first agent's),
  built by :func:`make_coefficient`, which checks ``P < R_s and P < R_d`` (§4.3.2).

Measured (standard profile, Env-1 layout 0, 1.2M steps = half the first agent's, 500 deterministic test
episodes, three training runs each, mean ± sample std; first agent: 98.8 % safe, AvgEpRet 7.59):

=========================  ==============  ===============
second agent               % safe          AvgEpRet
=========================  ==============  ===============
P = 0 (control)            81.2 ± 16.0     12.30 ± 2.72
P = 0.1 (thesis)           95.1 ± 4.0      0.05 ± 1.54
P = 0.024 (~ R_d d_s)      90.9 ± 14.8     2.15 ± 5.87
adaptive P                 98.3 ± 1.7      -2.10 ± 1.65
``mode="cost"``, P = 1     89.7 ± 7.9      -0.39 ± 12.24
``mode="channel"``, w=0.5  81.7 ± 10.7     9.20 ± 5.62
``mode="channel"``, w=1    95.7 ± 2.9      -0.69 ± 10.24
w=1, outside unsafe        86.7 ± 7.1      7.11 ± 2.41
w=2, outside unsafe        97.3 ± 0.7      5.90 ± 2.17
w=2, outside, V_P critic   67.8, 85.2      14.55, 13.95
w=6, outside, V_P critic   85.6, 97.8      2.49, 0.42
=========================  ==============  ===============

(the critic rows: two runs each, training seeds 0 and 100, ``penalty_critic=True``; not in the book.)

With Eq. 4.10 the agents never learn to reach a goal: their environment return stays near 0 from the first
epochs, because the untrained robot collects far more penalty (about 8 per episode at P = 0.1) than reward
(about ±0.2), and PPO scales the two together, so the normalised advantage is mostly the penalty. They learn
to stay away from the hazards and park (at P = 0.1 with a near exact formula, 99.8 % safe and AvgEpRet -0.17;
the robot covers a tenth of the first agent's distance per step and spends 46 % of its steps outside the
extents). Neither a delay, a ramp from 0, a return gate, potential-based shaping, a penalised outside of the
extents nor the near exact formula changed that (single runs, training seed 0, 500 test episodes each).
In ``mode="channel"`` the training return rises like the control's (Chapter 05, Fig. 5.8), but the test
return of the safer weight falls again: ``w`` trades safety for return, on the same frontier as the others.
Its worst runs leave the arena, where the formula is safe; with every neighbour past the extents unsafe
(``second_agent(outside_extents="unsafe")``) the return stays within 15 % of the first agent's at w = 1, and
w = 2 gave the best trade-off over the book's three runs (96.6-98.0 % safe, 78 % of the first agent's return),
but two more runs (training seeds 300, 400) gave 100.0 % / -1.50 and 73.6 % / 6.08: over five runs 93.1 ± 11.0 %
safe and AvgEpRet 4.46 ± 3.67.
Single runs vary widely: two controls whose rewards differ only in their last bits (P = 0 and P = 1e-9)
tested at 64 % and 97 % safe episodes.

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
