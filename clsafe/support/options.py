"""The options of LEARN SUPPORT (thesis Algorithm 2), one frozen dataclass with a line per field.

:class:`SupportOptions` holds every knob of :func:`~clsafe.support.incremental.learn_support`;
its defaults are the thesis's §5.2 "Parameters Setting" (``mu0 = 1.5``, ``alpha = 0.2``,
``nb = 1``, ``k0 = 1``, ``h0 = 4``, ``w_k = 3``, ``w_h = 1``, first subset ``|X| / 10``) except
where a field's line says "beyond the thesis". Every field is checked when the options are
made, and a bad value raises a ValueError that names the field and says what it accepts::

    opts = SupportOptions(mu=1.0, timeout=30.0)        # the thesis's method, other knobs
    f = learn_support(X, extents, opts)
    f = learn_support(X, extents, opts, seed=3)        # keywords override single fields
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .backends import BACKENDS, MARGIN

__all__ = ["SupportOptions"]


@dataclass(frozen=True)
class SupportOptions:
    """Options of LEARN SUPPORT (Algorithm 2, Eq. 4.5-4.8); the defaults are the thesis's (§5.2)."""

    # -- Algorithm 2 as printed
    mu: float = 1.5
    """threshold multiplier: ``theta = mu * d`` (Eq. 4.5, 4.6); thesis 1.5."""
    timeout: float = 60.0
    """wall-clock seconds for the whole call; with ``rlimit`` / ``mip_nodes`` set only the safety net."""
    tolerance: Any = 0.2
    """alpha: accept a formula wrong on at most ``alpha |X|`` positives and ``alpha |Neg|`` negatives; a pair
    ``(alpha_pos, alpha_neg)`` sets the two apart (per class, stricter than the total count); thesis 0.2."""
    nb: float = 1.0
    """negatives bootstrap coefficient: ``nb |X|`` uniform draws (Algorithm 2, line 6); thesis 1."""
    backend: str = "z3"
    """LEARN FORMULA's solver: ``"z3"`` (INCAL's SMT encoding) or ``"milp"`` (cvxpy + HiGHS)."""
    seed: int = 0
    """seeds the negatives, the subsets ``D`` and the solver."""
    k0: int = 1
    """first number of clauses of Eq. 4.8's schedule; thesis 1."""
    h0: int = 4
    """first number of halfspaces of Eq. 4.8's schedule; thesis 4."""
    w_k: float = 3.0
    """weight of ``k`` in Eq. 4.8's cost ``w_k k + w_h h``; thesis 3."""
    w_h: float = 1.0
    """weight of ``h`` in Eq. 4.8's cost; thesis 1."""
    initial_fraction: float = 0.1
    """size of the first subset ``D`` as a fraction of ``|X|``; thesis 1/10."""
    # -- budgets and caps
    rlimit: Any = None
    """z3's deterministic budget for the whole call, in resource units (the same formula on any machine); None: the
    wall clock only."""
    mip_nodes: Any = None
    """the MILP backend's deterministic budget, in HiGHS branch-and-bound nodes; None: the wall clock only."""
    max_k: Any = None
    """cap on the clauses ``k`` of the schedule; None: no cap."""
    max_h: Any = None
    """cap on the halfspaces ``h`` of the schedule (and on ``k``); None: no cap."""
    # -- LEARN FORMULA's encoding (clsafe.support.backends)
    margin: float = MARGIN
    """distance, in the positions' units, that every example keeps from every boundary (twice its half)."""
    symmetries: str = ""
    """z3 only: INCAL's symmetry-breaking string (``"h"``, ``"v"``, ``"m"``); empty: none."""
    negations: bool = False
    """z3 only: literals may be negated halfspaces."""
    # -- beyond the thesis
    polish: int = 20
    """beyond the thesis: after acceptance, up to this many more rounds at the same ``(k, h)`` keep the formula with
    the fewest errors on ``S``; 0 is Algorithm 2 as printed (return at acceptance)."""
    refine: bool = False
    """beyond the thesis: re-solve the accepted formula as a max-margin QP (:mod:`clsafe.support.refine`)."""
    refine_position: float = 0.5
    """beyond the thesis: where ``refine`` puts the boundary in the gap, 0.5 = midway (``0 < p < 1``)."""
    low_factor: Any = None
    """beyond the thesis: hysteresis negatives down to ``low_factor * theta`` (``bootstrap_negatives``); None: the
    thesis's bootstrap."""
    solver_tolerance: bool = False
    """beyond the thesis: each solve may skip up to ``alpha`` of the active positives / negatives."""
    clause_sides: Any = None
    """beyond the thesis: ``(lo, hi)`` keeps only the levels with ``lo k <= h <= hi k``; None: every level."""
    carry: bool = False
    """beyond the thesis: bootstrap once and start each ``(k, h)`` from the previous level's ``D``."""
    decompose: bool = False
    """beyond the thesis: one clause per cluster of bootstrapped negatives, ANDed (``learn_support``)."""
    min_cluster: int = 1
    """beyond the thesis: with ``decompose``, clusters of fewer negatives are left out; 1 keeps every one."""
    gap_rule: float = 0.0
    """beyond the thesis: keep a cluster of bootstrapped negatives only if one of its draws lies farther from every
    known-safe point than ``gap_rule`` times the largest empty disk that chance leaves (``drop_chance_gaps``); 0
    keeps every cluster (the thesis)."""
    hull_grow: Any = None
    """beyond the thesis: cut each clause's unsafe set to the convex hull of the negatives it rejects, its facets moved
    out by ``hull_grow * theta`` (``hull_cut``; > 0); None: no cut (the thesis)."""
    certain_radius: float = 1.0
    """beyond the thesis, with certain negatives (``learn_support``'s ``negatives``): no bootstrapped draw is kept
    within ``certain_radius`` boxes ``b(p)`` (Eq. 4.6, in units of theta) of a certain negative; 0 keeps every draw."""
    certain_margin: float = 0.0
    """beyond the thesis, with certain negatives (even none in this area): the boxes ``b(p)`` that veto bootstrapped
    draws grow by this distance (the positions' units): the margin the robot kept, measured from the cost events
    (``learn_support_in_subareas``' ``event_margin``), so the negatives fill the hazard, not the band around it."""
    certain_fill: str = "near"
    """beyond the thesis, with certain negatives: which bootstrapped draws ``certain_radius`` removes: ``"near"``
    (those within it) or ``"cluster"`` (every cluster, linked by theta, that has a draw within it)."""

    def __post_init__(self) -> None:
        def _set(name: str, value: Any) -> None:  # frozen: the checked value replaces the given one
            object.__setattr__(self, name, value)

        _set("mu", _positive("mu", self.mu, "theta = mu * d, Eq. 4.6; the thesis uses 1.5"))
        _set("timeout", check_timeout(self.timeout))
        _set("tolerance", _tolerance(self.tolerance))
        _set("nb", _positive("nb", self.nb, "it sets nb*|X| negative draws; the thesis uses 1"))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        _set("seed", _integer("seed", self.seed, 0, "a NumPy seed"))
        _set("k0", _integer("k0", self.k0, 1, "Eq. 4.8 starts at k0 clauses; the thesis uses 1"))
        _set("h0", _integer("h0", self.h0, 1, "Eq. 4.8 starts at h0 halfspaces; the thesis uses 4"))
        _set("w_k", _positive("w_k", self.w_k, "Eq. 4.8's weight of k; the thesis uses 3"))
        _set("w_h", _positive("w_h", self.w_h, "Eq. 4.8's weight of h; the thesis uses 1"))
        if not (_is_number(self.initial_fraction) and 0 < self.initial_fraction <= 1):
            raise ValueError(f"initial_fraction must be in (0, 1] (the first subset D is that share of |X|; the "
                             f"thesis uses 0.1), got {self.initial_fraction!r}")
        _set("rlimit", check_work(self.rlimit, "rlimit"))
        _set("mip_nodes", check_work(self.mip_nodes, "mip_nodes"))
        for name in ("max_k", "max_h"):
            if getattr(self, name) is not None:
                _set(name, _integer(name, getattr(self, name), 1, "a cap on Eq. 4.8's schedule, or None"))
        if not self.margin > 0:  # the backends' own check (the value is theirs to use as given)
            raise ValueError(f"margin must be > 0 (in the positions' units; the default is {MARGIN}), got {self.margin!r}")
        if not isinstance(self.symmetries, str) or set(self.symmetries) - set("hvm"):
            raise ValueError(f"symmetries may contain only 'h', 'v', 'm' (INCAL's symmetry breaking; '' for none), "
                             f"got {self.symmetries!r}")
        _set("polish", _integer("polish", self.polish, 0, "0 returns at acceptance, as Algorithm 2"))
        if not (_is_number(self.refine_position) and 0 < self.refine_position < 1):
            raise ValueError(f"refine_position must be in (0, 1) (0.5 = max margin), got {self.refine_position!r}")
        if self.low_factor is not None and not (_is_number(self.low_factor) and 0 < self.low_factor < 1):
            raise ValueError(f"low_factor must be None (the thesis's bootstrap) or in (0, 1), got {self.low_factor!r}")
        _set("clause_sides", _clause_sides(self.clause_sides))
        _set("min_cluster", _integer("min_cluster", self.min_cluster, 1, "1 keeps every cluster"))
        if not (_is_number(self.gap_rule) and 0 <= self.gap_rule and math.isfinite(self.gap_rule)):
            raise ValueError(f"gap_rule must be a finite number >= 0 (a multiple of the chance gap's radius; 0 keeps "
                             f"every cluster of negatives), got {self.gap_rule!r}")
        _set("gap_rule", float(self.gap_rule))
        if not (_is_number(self.certain_radius) and 0 <= self.certain_radius and math.isfinite(self.certain_radius)):
            raise ValueError(f"certain_radius must be a finite number >= 0 (in units of theta; 0 keeps every "
                             f"bootstrapped draw beside the certain negatives), got {self.certain_radius!r}")
        _set("certain_radius", float(self.certain_radius))
        if not (_is_number(self.certain_margin) and 0 <= self.certain_margin and math.isfinite(self.certain_margin)):
            raise ValueError(f"certain_margin must be a finite distance >= 0 (0: the boxes of Eq. 4.6 as they are), "
                             f"got {self.certain_margin!r}")
        _set("certain_margin", float(self.certain_margin))
        if self.certain_fill not in ("near", "cluster"):
            raise ValueError(f"certain_fill must be 'near' or 'cluster', got {self.certain_fill!r}")
        if self.hull_grow is not None:
            if not (_is_number(self.hull_grow) and 0 < self.hull_grow and math.isfinite(self.hull_grow)):
                raise ValueError(f"hull_grow must be None (no cut) or a positive, finite number (the hull's growth "
                                 f"in units of theta; at 0 the negatives on the hull would count as safe), got "
                                 f"{self.hull_grow!r}")
            _set("hull_grow", float(self.hull_grow))
        for name in ("negations", "refine", "solver_tolerance", "carry", "decompose"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
            _set(name, bool(getattr(self, name)))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """Each field's default as declared (the thesis's values; what the formula artifacts' keys hold)."""
        return {f.name: f.default for f in dataclasses.fields(cls)}

    def replace(self, **changes: Any) -> "SupportOptions":
        """A copy with ``changes`` applied (checked like new options); an unknown name raises a TypeError."""
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            raise TypeError(f"{unknown} are not options of learn_support; SupportOptions has {list(self.names())}")
        return dataclasses.replace(self, **changes) if changes else self


# ---------------------------------------------------------------------------------- checks


def check_positive(value: Any, name: str, what: str = "number") -> float:
    """A positive, finite number as a float, else a ValueError naming ``name`` (``what`` it is: "number", ...)."""
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive {what}, got {value!r}") from None
    if not t > 0 or not math.isfinite(t):
        raise ValueError(f"{name} must be a positive, finite {what}, got {value!r}")
    return t


def check_timeout(timeout: Any, name: str = "timeout") -> float:
    """A positive, finite number of seconds as a float, else a ValueError naming ``name``."""
    return check_positive(timeout, name, "number of seconds")


def check_mu_min(value: Any) -> float | None:
    """The floor of Eq. 4.7's mu: None (no floor, the thesis) or a positive, finite number, else a ValueError."""
    if value is None:
        return None
    if not (_is_number(value) and 0 < value < math.inf):
        raise ValueError(f"mu_min must be None (no floor, the thesis) or a positive, finite number (the smallest mu "
                         f"of Eq. 4.7), got {value!r}")
    return float(value)


def check_work(value: Any, name: str) -> int | None:
    """A deterministic budget: None (none) or an integer >= 1, else a ValueError naming ``name``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be None or an integer >= 1 (a deterministic solver budget), got {value!r}")
    return int(value)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _positive(name: str, value: Any, why: str) -> float:
    if not (_is_number(value) and value > 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a positive number ({why}), got {value!r}")
    return float(value)


def _integer(name: str, value: Any, minimum: int, why: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum} ({why}), got {value!r}")
    return int(value)


def _tolerance(tolerance: Any) -> float | tuple[float, float]:
    pair = np.ndim(tolerance) == 1 and len(tolerance) == 2
    values = tuple(tolerance) if pair else (tolerance,)
    if not (np.ndim(tolerance) in (0, 1) and all(_is_number(v) and 0 <= v < 1 for v in values)
            and (pair or np.ndim(tolerance) == 0)):
        raise ValueError(f"tolerance must be in [0, 1) (or a (positives, negatives) pair of such), got {tolerance!r}")
    return (float(values[0]), float(values[1])) if pair else float(values[0])


def _clause_sides(sides: Any) -> tuple[int, int] | None:
    if sides is None:
        return None
    ok = np.ndim(sides) == 1 and len(sides) == 2 and all(
        isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in sides)
    if not ok or not 1 <= sides[0] <= sides[1]:
        raise ValueError(f"clause_sides must be None (every level) or a pair (lo, hi) of integers with "
                         f"1 <= lo <= hi, e.g. (4, 8), got {sides!r}")
    return (int(sides[0]), int(sides[1]))
