"""The options of LEARN SUPPORT (Algorithm 2) and of divide and learn (Algorithm 4): frozen dataclasses, a line per field.

:class:`SupportOptions` holds every knob of :func:`~clsafe.support.incremental.learn_support`; its
defaults are the thesis's §5.2 "Parameters Setting" (``mu0 = 1.5``, ``alpha = 0.2``, ``nb = 1``,
``k0 = 1``, ``h0 = 4``, ``w_k = 3``, ``w_h = 1``, first subset ``|X| / 10``) except where a field's
line says "beyond the thesis". :class:`SubareaOptions` holds every knob of
:func:`~clsafe.support.subareas.learn_support_in_subareas` (Algorithm 4 with Algorithms 1-3 in each
sub-area); its defaults are the book's, and :meth:`SubareaOptions.thesis` gives §5.2.2's. Every field
is checked when the options are made, and a bad value raises a ValueError that names the field and
says what it accepts::

    opts = SupportOptions(mu=1.0, timeout=30.0)        # the thesis's method, other knobs
    f = learn_support(X, extents, opts)
    f = learn_support(X, extents, opts, seed=3)        # keywords override single fields
    g = learn_support_in_subareas(X, extents, SubareaOptions.thesis(), hops=8)
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .backends import BACKENDS, MARGIN

__all__ = ["SupportOptions", "SubareaOptions", "SUBAREA_RULES", "SELECT_MODES"]

SUBAREA_RULES = ("thesis", "alg4")  # create_subsets' rules (Algorithm 4 as printed, or the thesis's reported M)
SELECT_MODES = ("random", "spread")  # how S_j is drawn from a sub-area's points (select_sample)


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
    certain_keep: Any = None
    """beyond the thesis, with certain negatives: in an area that holds any, keep only the bootstrapped draws within
    ``certain_keep`` theta of one (for an agent whose unsafe episodes touch every hazard, a hole far from every
    event is a gap it never visited); None keeps them all."""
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
        if self.certain_keep is not None:
            if not (_is_number(self.certain_keep) and 0 < self.certain_keep and math.isfinite(self.certain_keep)):
                raise ValueError(f"certain_keep must be None (keep every draw) or a finite number > 0 (in units of "
                                 f"theta), got {self.certain_keep!r}")
            _set("certain_keep", float(self.certain_keep))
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


@dataclass(frozen=True)
class SubareaOptions:
    """Options of divide and learn (Algorithm 4, Eq. 5.2): each sub-area runs Algorithms 1-3 with these.

    The defaults differ from the thesis's (§5.2.2) where a field's line says "beyond the thesis"; the thesis's
    values are :meth:`thesis`. ``learn_support_in_subareas``' keywords override single fields.
    """

    # -- Algorithm 4
    dimension: float = 1.0
    """Algorithm 4's minimal side of a sub-area; thesis 1."""
    samples_per_area: int = 200
    """``|S_j|``, the training points of a sub-area (thesis §5.2.2: 200); a sub-area with fewer uses all it has."""
    rule: str = "alg4"
    """sub-area rule of ``create_subsets``: ``"alg4"`` (Algorithm 4 as printed) or ``"thesis"`` (its reported M)."""
    # -- Algorithm 1 (adaptive mu search), per sub-area
    hops: int = 4
    """hops N of Algorithm 1 per sub-area; the thesis used 8 (``paper`` profile)."""
    timeout: float = 60.0
    """wall-clock seconds of one hop; with ``rlimit`` / ``mip_nodes`` set only the safety net."""
    rlimit: Any = 2_000_000
    """z3's deterministic budget of one hop, in resource units (the same formula on any machine); None: the wall clock."""
    mip_nodes: Any = 1000
    """the MILP backend's deterministic budget of one hop, in HiGHS nodes; None: the wall clock."""
    mu0: float = 1.5
    """Eq. 4.7's first mu; thesis 1.5."""
    mult: float = 2.0
    """Eq. 4.7's step multiplier; thesis 2."""
    mu_min: Any = 0.75
    """beyond the thesis: the floor of Eq. 4.7's mu (data too sparse for it); None: no floor (the thesis)."""
    # -- Algorithm 2 (LEARN SUPPORT) in every hop: SupportOptions' fields of the same names
    tolerance: Any = (0.01, 0.25)
    """beyond the thesis: alpha, or ``(alpha_pos, alpha_neg)``; thesis 0.2 for both."""
    nb: float = 5.0
    """beyond the thesis: the negatives bootstrap coefficient; thesis 1."""
    backend: str = "z3"
    """LEARN FORMULA's solver: ``"z3"`` or ``"milp"`` (HiGHS)."""
    carry: bool = True
    """beyond the thesis: bootstrap once and start each ``(k, h)`` from the previous level's ``D``."""
    decompose: bool = True
    """beyond the thesis: one clause per cluster of bootstrapped negatives, ANDed; False: the thesis's joint search."""
    min_cluster: int = 8
    """beyond the thesis: with ``decompose``, clusters of fewer bootstrapped negatives are left out; 1 keeps every one."""
    refine: bool = True
    """beyond the thesis: re-solve the accepted formula as a max-margin QP (``clsafe.support.refine``)."""
    refine_position: float = 0.3
    """beyond the thesis: where ``refine`` puts the boundary in the gap (0.5 = midway)."""
    low_factor: Any = 0.5
    """beyond the thesis: hysteresis negatives down to ``low_factor * theta``; None: the thesis's bootstrap."""
    clause_sides: Any = (4, 8)
    """beyond the thesis: Eq. 4.8's levels kept, ``lo k <= h <= hi k``; None: every level."""
    gap_rule: float = 1.0
    """beyond the thesis: drop the clusters of negatives that chance gaps of ``S_j`` leave (multiples of the gap)."""
    hull_grow: Any = 0.5
    """beyond the thesis: cut each clause to its negatives' hull grown by ``hull_grow * theta``; None: no cut."""
    # -- the sub-area's sample and Algorithm 3 (validation)
    select: str = "spread"
    """beyond the thesis: how ``S_j`` is drawn from a sub-area's points, ``"spread"`` or ``"random"`` (the thesis)."""
    validation_factor: float = 2.0
    """``|V_j| = validation_factor * |S_j|``, disjoint from ``S_j`` (thesis ``V = 2S``)."""
    n_mc: int = 10_000
    """Monte Carlo points of Algorithm 3 per sub-area."""
    validation_theta: Any = "V"
    """beyond the thesis: Algorithm 3's theta, ``"V"`` (one ``W`` for all candidates); None: each candidate's own."""
    thin: str = "split"
    """a sub-area with fewer than ``(1 + validation_factor) S_j`` points: ``"split"`` keeps ``V_j`` held out in the
    thesis's ratio, ``"reuse"`` trains on up to ``S_j`` and validates on the rest (or on ``S_j``)."""
    coverage: str = "rest"
    """which points veto a sub-area's bootstrapped negatives: ``"sample"`` (the thesis: ``S_j``), ``"rest"`` (``S_j``
    and the points in neither ``S_j`` nor ``V_j``) or ``"all"``."""
    theta_data: str = "sample"
    """the points Eq. 4.5's ``d`` is measured on: ``"sample"`` (the thesis: ``S_j``) or ``"veto"`` (with ``coverage``)."""
    on_failure: str = "safe"
    """what a sub-area without a formula contributes to Eq. 5.2's union: ``"safe"`` (all of it) or ``"unsafe"``."""
    # -- beyond the thesis: the cost events as certain negatives
    event_margin: Any = None
    """with ``negatives``: the quantile of the events' distances to the nearest clean position taken as the margin the
    robot keeps (every sub-area's vetoing boxes grow by it); None: no growth."""

    def __post_init__(self) -> None:
        def _set(name: str, value: Any) -> None:  # frozen: the checked value replaces the given one
            object.__setattr__(self, name, value)

        check_positive(self.dimension, "dimension")
        if self.rule not in SUBAREA_RULES:
            raise ValueError(f"rule must be one of {SUBAREA_RULES} (Algorithm 4 as printed, or the thesis's "
                             f"reported M), got {self.rule!r}")
        _set("samples_per_area", _integer("samples_per_area", self.samples_per_area, 2, "|S_j|; the thesis uses 200"))
        _set("hops", _integer("hops", self.hops, 1, "Algorithm 1's hops N; the thesis uses 8"))
        _set("timeout", check_timeout(self.timeout))
        _set("rlimit", check_work(self.rlimit, "rlimit"))
        _set("mip_nodes", check_work(self.mip_nodes, "mip_nodes"))
        _set("mu_min", check_mu_min(self.mu_min))
        for name, allowed in (("select", SELECT_MODES), ("thin", ("reuse", "split")),
                              ("coverage", ("sample", "rest", "all")), ("theta_data", ("sample", "veto")),
                              ("on_failure", ("safe", "unsafe"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be " + ", ".join(repr(a) for a in allowed[:-1])
                                 + f" or {allowed[-1]!r}, got {getattr(self, name)!r}")
        if not (_is_number(self.validation_factor) and self.validation_factor > 0):
            raise ValueError(f"validation_factor must be > 0 (|V_j| = validation_factor |S_j|; the thesis uses 2), "
                             f"got {self.validation_factor!r}")
        _set("n_mc", _integer("n_mc", self.n_mc, 1, "Algorithm 3's Monte Carlo points"))
        if self.event_margin is not None and not (_is_number(self.event_margin) and 0 < self.event_margin < 1):
            raise ValueError(f"event_margin must be a quantile in (0, 1), or None, got {self.event_margin!r}")
        # the fields that every hop's learn_support takes fail here, naming the field, not later in a worker, and
        # take the checked values SupportOptions gives them (lists from JSON settings become tuples, ...)
        checked = SupportOptions(**self.support_fields())
        for name in self.support_fields():
            _set(name, getattr(checked, name))

    def support_fields(self) -> dict[str, Any]:
        """The fields that are :class:`SupportOptions`' too (Algorithm 2's knobs in every hop)."""
        return {k: getattr(self, k) for k in self.names() if k in SupportOptions.names() and k != "timeout"}

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """Each field's default as declared (what the formula artifacts' keys hold)."""
        return {f.name: f.default for f in dataclasses.fields(cls)}

    @classmethod
    def thesis(cls) -> "SubareaOptions":
        """The thesis's §5.2.2 method: every "beyond the thesis" field at its thesis value."""
        return cls(tolerance=0.2, nb=1.0, refine=False, low_factor=None, clause_sides=None, carry=False,
                   select="random", validation_theta=None, rule="thesis", decompose=False, mu_min=None,
                   gap_rule=0.0, hull_grow=None)

    def replace(self, **changes: Any) -> "SubareaOptions":
        """A copy with ``changes`` applied (checked like new options); an unknown name raises a TypeError."""
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            raise TypeError(f"{unknown} are not options of learn_support_in_subareas; SubareaOptions has "
                            f"{list(self.names())}")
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
