"""Learning the safe region from positive-only data: INCAL+-style support learning (thesis §4.2, §5.2).

Public API (names are stable; chapters 03 and 04 use them):

* :class:`Formula` -- the learned theory chi-hat, ``OR_j (in area_j AND CNF_j)`` (Eq. 5.2), True = safe.
* :func:`learn_formula` -- LEARN FORMULA: a ``CNF(k, h)`` that fits labelled examples (z3 or MILP).
* :func:`learn_support` -- LEARN SUPPORT, Algorithm 2 (Eq. 4.5, 4.6, 4.8); its options are a
  :class:`SupportOptions` (the thesis's §5.2 defaults, one line per field).
* :func:`learn_supports_adaptive` -- Algorithm 1, the mu search of Eq. 4.7.
* :func:`validate` -- Algorithm 3.
* :func:`create_subsets`, :func:`learn_support_in_subareas` -- Algorithm 4 and §5.2.1, in parallel; its options
  are a :class:`SubareaOptions` (the book's defaults, ``SubareaOptions.thesis()`` the thesis's); beyond the
  thesis, with certain negatives (the cost events, ``negatives=``, :data:`NEGATIVE_SETTINGS`).
* :func:`score` -- macro F1 against the ground truth (Eq. 5.1); :func:`coverage_ceiling` -- the
  best a distance-to-data estimate could score on the same points (beyond the thesis).
* :func:`refine_formula` -- max-margin refinement (beyond the thesis).

Importing this package loads numpy only; z3, scipy and cvxpy are imported when first used,
and torch never.
"""

from .adaptive import learn_supports_adaptive
from .formula import Formula, Part
from .incremental import learn_formula, learn_support
from .options import SubareaOptions, SupportOptions
from .refine import refine_formula
from .scoring import coverage_ceiling, score
from .subareas import NEGATIVE_SETTINGS, TRAJECTORY_SETTINGS, create_subsets, learn_support_in_subareas
from .validation import split_train_validation, validate

__all__ = [
    "Formula",
    "Part",
    "learn_formula",
    "learn_support",
    "SupportOptions",
    "SubareaOptions",
    "learn_supports_adaptive",
    "validate",
    "create_subsets",
    "TRAJECTORY_SETTINGS",
    "NEGATIVE_SETTINGS",
    "learn_support_in_subareas",
    "score",
    "coverage_ceiling",
    "refine_formula",
    "split_train_validation",
]
