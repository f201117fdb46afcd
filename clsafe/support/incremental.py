"""LEARN FORMULA and LEARN SUPPORT: the incremental INCAL+ scheme (thesis §4.2.2, Algorithm 2).

* :func:`learn_formula` -- one ``CNF(k, h)`` that classifies labelled examples exactly
  (the "LEARN FORMULA" call of Algorithm 2), on the ``"z3"`` or ``"milp"`` backend
  (:mod:`clsafe.support.backends`).
* :func:`learn_support` -- Algorithm 2 on positive-only data ``X``, in one function that
  follows the printed lines: bootstrap negatives from the complement of the union of boxes
  ``B_theta`` (Eq. 4.5, 4.6), learn from a random tenth of ``S = X u Neg``, add at most
  ``n/2`` misclassified examples per round, and raise ``(k, h)`` along the cost
  ``w_k k + w_h h`` (Eq. 4.8) when the solver answers *unsat*. Its options are a
  :class:`~clsafe.support.options.SupportOptions` (the thesis's §5.2 defaults).
* The extensions beyond the thesis sit in helpers named after them: ``polish`` in
  :class:`_Accepted`, ``clause_sides`` and the caps in :func:`_levels`, ``refine`` and the
  pruning in :meth:`_Run.finish`, ``gap_rule`` in :func:`drop_chance_gaps`, ``hull_grow`` in
  :func:`hull_cut`, ``solver_tolerance`` in :meth:`_Run.solve`, and
  ``decompose`` in :func:`_learn_decomposed` -- the same scheme one clause at a time, one
  convex polygon per cluster of negatives (:func:`negative_components`), the clauses ANDed.
"""
from __future__ import annotations

import heapq
import math
import time
import warnings
from typing import Any, Sequence

import numpy as np

from .backends import BACKENDS, make_solver
from .formula import Formula, check_extents, check_points
from .options import SupportOptions, check_timeout

__all__ = [
    "learn_formula",
    "learn_support",
    "nn_distance",
    "theta_for",
    "in_boxes",
    "bootstrap_negatives",
    "complexity_schedule",
    "negative_components",
    "chance_gap_radius",
    "drop_chance_gaps",
    "hull_cut",
]


def check_inside(X: np.ndarray, extents: Sequence[float], name: str = "X") -> None:
    """Raise ValueError if any row of ``X`` lies outside ``extents`` (boundary allowed)."""
    x0, y0, x1, y1 = extents
    out = (X[:, 0] < x0) | (X[:, 0] > x1) | (X[:, 1] < y0) | (X[:, 1] > y1)
    if out.any():
        rows = np.flatnonzero(out)[:5].tolist()
        raise ValueError(
            f"{name} has {int(out.sum())} points outside the extents {tuple(extents)} (first rows {rows}); "
            "clip or drop them, or pass wider extents"
        )


class ContradictingNegativesWarning(UserWarning):
    """Certain negatives lie on clean positions (closer than the encoding's margin): the data contradict each other."""


def check_negatives(negatives: Any, X: np.ndarray, extents: Sequence[float], name: str = "negatives") -> np.ndarray:
    """The certain negatives as an ``(M, 2)`` float64 array, checked against the positives ``X`` and ``extents``.

    Raises ValueError, naming ``name``, for a shape other than ``(M, 2)``, NaN or inf, or a point outside the
    extents. Warns (:class:`ContradictingNegativesWarning`, with the count) for negatives that lie on a
    positive -- closer than the solver's margin, so no formula can separate the two -- and goes on: the
    tolerance ``alpha`` absorbs them.
    """
    from scipy.spatial import cKDTree

    from .backends import MARGIN

    neg = check_points(negatives, name, allow_empty=True)
    check_inside(neg, extents, name)
    if len(neg) and len(X):
        dist, _ = cKDTree(X).query(neg, k=1)
        on = int((dist < MARGIN).sum())
        if on:
            warnings.warn(f"{on} of {len(neg)} {name} lie on a clean position (closer than {MARGIN:g}): the data "
                          "contradict each other there; the learner goes on and counts them against the tolerance",
                          ContradictingNegativesWarning, stacklevel=3)
    return neg


# ---------------------------------------------------------------------------------- LEARN FORMULA


def learn_formula(examples: Any, labels: Any, k: int, h: int, backend: str = "z3", timeout: float = 60.0,
                  seed: int = 0, **options) -> Formula | None:
    """LEARN FORMULA (Algorithm 2, line 10): a ``CNF(k, h)`` true on every positive example.

    Args:
        examples: ``(N, 2)`` positions.
        labels: ``(N,)`` booleans, True = positive (safe).
        k, h: number of clauses and of halfspaces (INCAL's ``conjunction_count`` and
            ``half_space_count``).
        backend: ``"z3"`` (INCAL's SMT encoding) or ``"milp"`` (cvxpy + HiGHS).
        timeout: seconds for the solver call.
        seed: solver random seed.
        options: backend options (z3: ``symmetries``, ``negations``; both: ``margin``).

    Returns:
        A single-part :class:`Formula` (``area=None``) that classifies every example as
        labelled (each example at least ``margin / 2`` from every boundary), or ``None``
        when no such formula exists (unsat) or none was found in time.
    """
    P = check_points(examples, "examples", allow_empty=False)
    y = np.asarray(labels).reshape(-1)
    if len(y) != len(P):
        raise ValueError(f"labels must have one entry per example: {len(y)} labels for {len(P)} examples")
    if y.dtype != bool:
        if not np.isin(y, (0, 1)).all():
            raise ValueError("labels must be booleans (True = positive / safe) or 0/1")
        y = y.astype(bool)
    if int(k) < 1 or int(h) < 1:
        raise ValueError(f"k and h must be >= 1, got k={k}, h={h}")
    timeout = check_timeout(timeout)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    t0 = time.monotonic()
    solver = make_solver(backend, int(k), int(h), seed=seed, **options)
    solver.add(P, y)
    res = solver.solve(timeout - (time.monotonic() - t0))
    if res.status != "sat":
        return None
    return Formula.cnf(res.halfspaces, res.clauses, meta={"k": int(k), "h": int(h), "backend": backend})


# ---------------------------------------------------------------------------------- negatives


def nn_distance(X: np.ndarray, extents: Sequence[float]) -> float:
    """Eq. 4.5, normalised for the variable domains: ``d = max_x1 min_{x2 != x1} L2(x1, x2)``.

    Coordinates are first scaled to ``[0, 1]`` by the extents, so ``d`` is a fraction of
    the domain width; :func:`theta_for` maps it back per axis.
    """
    from scipy.spatial import cKDTree

    X = check_points(X, "X", allow_empty=False)
    if len(X) < 2:
        raise ValueError("Eq. 4.5 needs at least 2 points in X to measure nearest-neighbour distances")
    x0, y0, x1, y1 = check_extents(extents)
    U = (X - (x0, y0)) / (x1 - x0, y1 - y0)
    dist, _ = cKDTree(U).query(U, k=2)
    return float(dist[:, 1].max())


def theta_for(d: float, mu: float, extents: Sequence[float]) -> tuple[float, float]:
    """``theta = mu * d`` in the units of each axis (Algorithm 2, line 3)."""
    x0, y0, x1, y1 = extents
    return (mu * d * (x1 - x0), mu * d * (y1 - y0))


def in_boxes(points: np.ndarray, centres: np.ndarray, theta: tuple[float, float]) -> np.ndarray:
    """True where a point lies in the union of boxes ``b(p)`` of Eq. 4.6 around ``centres``."""
    from scipy.spatial import cKDTree

    if len(centres) == 0 or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    scale = np.asarray(theta, dtype=np.float64)
    dist, _ = cKDTree(centres / scale).query(points / scale, k=1, p=np.inf)
    return dist <= 1.0


def bootstrap_negatives(X: np.ndarray, extents: Sequence[float], theta: tuple[float, float], n_draws: int,
                        rng: np.random.Generator, low_factor: float | None = None,
                        coverage: np.ndarray | None = None, grow: float = 0.0) -> np.ndarray:
    """INCAL+'s negatives (Algorithm 2, line 6): ``n_draws = nb |X|`` uniform points in the
    extents, kept where they fall outside every box ``b(p)``, ``p`` in ``X`` (Eq. 4.6).

    ``low_factor`` (beyond the thesis; None = the thesis's rule) keeps more negatives by
    hysteresis: a draw outside the boxes of the smaller size ``low_factor * theta`` is
    kept too when it is connected to a thesis negative through draws of that kind (links
    no longer than ``theta``). A hazard then fills with negatives up to ``low_factor *
    theta`` from the positives, while the small holes that random data always has --
    which hold no thesis negative -- stay empty, so they cost no extra clauses.

    ``coverage`` (beyond the thesis): further known-safe positions whose boxes veto draws
    too, without becoming training examples -- see :func:`learn_support`.

    ``grow`` (beyond the thesis): the vetoing boxes' half-sizes grow by this distance (``certain_margin``);
    the links between draws keep ``theta``. 0 is the boxes of Eq. 4.6.
    """
    x0, y0, x1, y1 = extents
    draws = rng.uniform((x0, y0), (x1, y1), size=(int(n_draws), 2))
    if coverage is not None and len(coverage):
        X = np.vstack([X, coverage])
    core = ~in_boxes(draws, X, (theta[0] + grow, theta[1] + grow))
    if low_factor is None or not core.any():
        return draws[core]
    if not 0 < low_factor < 1:
        raise ValueError(f"low_factor must be in (0, 1), got {low_factor!r}")
    low = ~in_boxes(draws, X, (theta[0] * low_factor + grow, theta[1] * low_factor + grow))
    cand = np.flatnonzero(low)  # includes every core draw
    comp = _theta_linked_labels(draws[cand], theta)
    seeded = np.unique(comp[core[cand]])
    keep = cand[np.isin(comp, seeded)]
    return draws[np.sort(keep)]


# ---------------------------------------------------------------------------------- (k, h) schedule


def complexity_schedule(k0: int = 1, h0: int = 4, w_k: float = 3.0, w_h: float = 1.0):
    """Yield ``(k, h)`` by increasing cost ``w_k k + w_h h`` (Eq. 4.8), ties by smaller k.

    INCAL's ``DoubleSearchStrategy``: a frontier seeded with ``(k0, h0)``; popping
    ``(k, h)`` pushes ``(k + 1, h)`` and ``(k, h + 1)``. Pairs with ``h < k`` are skipped
    (without negations a clause needs a halfspace of its own to add anything).
    """
    if int(k0) < 1 or int(h0) < 1:
        raise ValueError(f"k0 and h0 must be >= 1, got k0={k0}, h0={h0}")
    if not (w_k > 0 and w_h > 0):
        raise ValueError(f"w_k and w_h must be > 0, got w_k={w_k}, w_h={w_h}")
    frontier = [(w_k * k0 + w_h * h0, k0, h0)]
    seen = {(k0, h0)}
    while frontier:
        _, k, h = heapq.heappop(frontier)
        if h >= k:
            yield k, h
        for nk, nh in ((k + 1, h), (k, h + 1)):
            if (nk, nh) not in seen:
                seen.add((nk, nh))
                heapq.heappush(frontier, (w_k * nk + w_h * nh, nk, nh))


# ---------------------------------------------------------------------------------- LEARN SUPPORT


def learn_support(X: Any, extents: Sequence[float], options: SupportOptions | None = None, *, d: float | None = None,
                  negatives: Any = None, fixed_negatives: Any = None, coverage: Any = None,
                  stats: dict | None = None, **overrides: Any) -> Formula | None:
    """LEARN SUPPORT (Algorithm 2): a ``CNF(k, h)`` covering ``X`` but not the far-away region.

    Algorithm 2 as printed, line by line, with the extensions of :class:`SupportOptions` (``polish``,
    ``carry``, ``clause_sides``, ``solver_tolerance``, ``refine``, ``decompose``, ...) in the helpers
    below; with the defaults it is the thesis's method except ``polish`` (0 is the thesis's).

    Args:
        X: ``(N, 2)`` positive-only positions, inside ``extents``.
        extents: ``(xmin, ymin, xmax, ymax)``, the variable domains (Safety Gym's ``placement_extents``).
        options: the learner's :class:`SupportOptions`; None: the thesis's defaults.
        d: precomputed Eq. 4.5 distance (normalised, :func:`nn_distance`); None computes it from ``X``.
        negatives: beyond the thesis: ``(M, 2)`` certain negatives (positions where the robot paid cost). They
            join the bootstrapped negatives of line 6, which keep away from them (no draw within
            ``certain_radius`` boxes ``b(p)`` of one); an accepted formula calls at most ``alpha_neg`` of them
            safe (line 11 counts them apart). None: the thesis's positive-only learner, bit for bit.
        fixed_negatives: ``(M, 2)`` negatives to use instead of bootstrapping them (the decomposed learner's
            pieces; tests).
        coverage: beyond the thesis: ``(M, 2)`` further safe positions whose boxes ``b(p)`` veto
            bootstrapped negatives without becoming examples (the problem keeps the size of ``X``).
        stats: if a dict is given, it is filled with ``k``, ``h``, ``rounds``, ``n_neg``, ``levels``
            (``[(k, h, status)]``), ``status`` (``"found"``, ``"timeout"`` -- also when a budget ran out --
            or ``"exhausted"``), ``work`` (budget units used), ``ends`` (solves ended sat / unsat / by
            ``"rlimit"``, ``"nodes"`` or ``"wall"``) and ``limit`` (the budget that ended the call, if one did).
        overrides: single fields of :class:`SupportOptions` (``mu=1.0``, ``timeout=30``, ``seed=3``, ...),
            applied over ``options``.

    Returns:
        The formula (single part, ``area=None``; ``meta`` holds ``theta``, ``mu``, ``k``, ``h``) or
        None if none was found within the budget. Clauses that reject no bootstrapped negative are
        dropped (an unsafe region without evidence; with no negatives at all the formula is True).
    """
    t0 = time.monotonic()
    X = check_points(X, "X", allow_empty=False)
    extents = check_extents(extents)
    check_inside(X, extents)
    opts = _options(options, overrides)
    if negatives is not None and fixed_negatives is not None:
        raise ValueError("pass either negatives= (certain negatives beside the bootstrapped ones) or "
                         "fixed_negatives= (instead of them), not both")
    certain = None if negatives is None else check_negatives(negatives, X, extents)
    run = _Run(X, extents, opts, d, coverage, stats, t0, certain)
    fixed_neg = None if fixed_negatives is None else check_points(fixed_negatives, "fixed_negatives",
                                                                   allow_empty=True)
    if opts.decompose:  # beyond the thesis: one clause per cluster of negatives
        if fixed_neg is not None:
            raise ValueError("decompose=True bootstraps its own negatives; pass fixed_negatives=None")
        fixed_neg = run.negatives()
        if len(fixed_neg):
            return _learn_decomposed(run, fixed_neg)
    n = max(1, math.ceil(opts.initial_fraction * len(X)))  # |D|: a tenth of |X|
    D = None  # the examples given to the solver, a mask over S
    for k, h in _levels(opts):  # lines 2, 15: (k, h) by increasing w_k k + w_h h (Eq. 4.8)
        if ran_out := run.budget.over():  # line 5: while timeout
            return run.timed_out(ran_out)
        if D is None or not opts.carry:  # beyond the thesis, carry keeps Neg and D for the next (k, h)
            neg = run.negatives() if fixed_neg is None else fixed_neg  # line 6: Neg from the complement of B_theta
            S = np.vstack([X, neg])  # line 7: S <- X u Neg
            labels = np.concatenate([np.ones(len(X), bool), np.zeros(len(neg), bool)])
            first = run.rng.choice(len(S), size=n, replace=False)  # line 8: D <- sample from S
        else:
            first = np.flatnonzero(D)
        exceptions = run.exceptions(len(neg))  # line 4: tolerance |X|, per class
        D = np.zeros(len(S), dtype=bool)
        D[first] = True
        solver = make_solver(opts.backend, k, h, seed=opts.seed, **run.solver_options)
        solver.add(S[first], labels[first])
        best = _Accepted(opts.polish)
        while True:  # line 9: while |D| > 0
            if ran_out := run.budget.over():
                return run.found(k, h, best, neg, ran_out) if best else run.timed_out(ran_out, k, h)
            res = run.solve(solver, D)  # line 10: chi <- LEARN FORMULA(D, k, h)
            if res.status != "sat" and best:
                return run.found(k, h, best, neg, res.limit if res.status == "unknown" else None)
            if res.status == "unknown":
                return run.timed_out(res.limit, k, h)
            if res.status == "unsat":
                run.level(k, h, "unsat")
                break  # line 15: increase k, h
            chi = Formula.cnf(res.halfspaces, res.clauses)
            wrong = chi(S) != labels
            best.offer(chi, wrong, accepted=wrong[: len(X)].sum() <= exceptions[0]
                       and wrong[len(X):].sum() <= exceptions[1]  # line 11: sat on |S| - exceptions of S
                       and run.certain_ok(wrong, len(neg)))
            if best.done():
                return run.found(k, h, best, neg)  # line 12: return chi
            violated = np.flatnonzero(wrong & ~D)
            if len(violated) == 0:  # every wrong example is in D already: cannot happen for exact solvers
                if best:
                    return run.found(k, h, best, neg)
                run.level(k, h, "stuck")
                break
            pick = run.rng.choice(violated, size=min(len(violated), max(1, n // 2)), replace=False)  # line 14
            D[pick] = True
            solver.add(S[pick], labels[pick])
    run.stats["work"] = run.budget.used
    return None


def _options(options: SupportOptions | None, overrides: dict) -> SupportOptions:
    """``options`` (None: the defaults) with ``overrides`` applied, each field checked."""
    if options is None:
        options = SupportOptions()
    elif not isinstance(options, SupportOptions):
        raise TypeError(f"options must be a SupportOptions (or None), got {type(options).__name__}; pass single "
                        "options by keyword, e.g. learn_support(X, extents, mu=1.0)")
    return options.replace(**overrides)


def _levels(opts: SupportOptions):
    """The ``(k, h)`` of Eq. 4.8's schedule that ``opts`` allows: within ``max_k`` / ``max_h`` (``k <= max_h``
    too) and, beyond the thesis, with ``clause_sides[0] k <= h <= clause_sides[1] k``."""
    max_k, max_h, sides = opts.max_k, opts.max_h, opts.clause_sides
    if max_h is not None:
        max_k = max_h if max_k is None else min(max_k, max_h)
    cap_cost = opts.w_k * max_k + opts.w_h * max_h if (max_k is not None and max_h is not None) else math.inf
    for k, h in complexity_schedule(opts.k0, opts.h0, opts.w_k, opts.w_h):
        if opts.w_k * k + opts.w_h * h > cap_cost:
            return
        if (max_k is not None and k > max_k) or (max_h is not None and h > max_h):
            continue
        if sides is not None and not (sides[0] * k <= h <= sides[1] * k):
            continue
        yield k, h


class _Accepted:
    """The formula one ``(k, h)`` returns: the first accepted (Algorithm 2, line 11) and, beyond the thesis
    (``polish`` rounds), any later one with no more errors on ``S``; false until one is accepted."""

    def __init__(self, polish: int):
        self.polish, self.formula, self.wrong, self.errors, self.left = int(polish), None, None, 0, 0

    def __bool__(self) -> bool:
        return self.formula is not None

    def offer(self, chi: Formula, wrong: np.ndarray, accepted: bool) -> None:
        n_wrong = int(wrong.sum())
        if self.formula is None:
            if accepted:
                self.formula, self.wrong, self.errors, self.left = chi, wrong, n_wrong, self.polish
            return
        if n_wrong <= self.errors:
            self.formula, self.wrong, self.errors = chi, wrong, n_wrong
        self.left -= 1

    def done(self) -> bool:
        """Return now: no error left, or the polish rounds are used up (at once with ``polish=0``)."""
        return self.formula is not None and (self.errors == 0 or self.left <= 0)


class _Budget:
    """What is left of one call's limits: ``work`` (z3 rlimit units or MILP nodes, deterministic;
    None for none) and a wall-clock deadline (the safety net)."""

    def __init__(self, seconds: float, work: int | None, unit: str):
        self.deadline = time.monotonic() + seconds
        self.left, self.unit, self.used = work, unit, 0

    def wall_left(self) -> float:
        return self.deadline - time.monotonic()

    def over(self) -> str | None:
        """None while both limits hold, else the one that ran out (``unit`` or ``"wall"``)."""
        if self.left is not None and self.left <= 0:
            return self.unit
        return "wall" if self.wall_left() <= 0 else None

    def charge(self, work: int) -> None:
        self.used += int(work)
        if self.left is not None:
            self.left -= int(work)


class _Run:
    """One call of :func:`learn_support`: its data, ``theta`` (Algorithm 2, line 3), random stream, budget and stats."""

    def __init__(self, X: np.ndarray, extents, opts: SupportOptions, d: float | None, coverage: Any,
                 stats: dict | None, t0: float, certain: np.ndarray | None = None):
        self.X, self.extents, self.opts, self.certain = X, extents, opts, certain
        z3 = opts.backend == "z3"
        self.budget = _Budget(opts.timeout - (time.monotonic() - t0), opts.rlimit if z3 else opts.mip_nodes,
                              "rlimit" if z3 else "nodes")
        self.rng = np.random.default_rng(np.random.SeedSequence([opts.seed, 4242]))
        self.d = nn_distance(X, extents) if d is None else d
        self.theta = theta_for(self.d, opts.mu, extents)  # line 3: theta <- mu d, normalised for the domains
        self.n_draws = max(1, int(round(opts.nb * len(X))))
        self.cover = None if coverage is None else check_points(coverage, "coverage", allow_empty=True)
        self.tolerance = opts.tolerance if isinstance(opts.tolerance, tuple) else (opts.tolerance, opts.tolerance)
        self.solver_options = {"margin": opts.margin}
        if z3:
            self.solver_options.update(symmetries=opts.symmetries, negations=opts.negations)
        self.stats = stats if stats is not None else {}
        self.stats.update(levels=[], rounds=0, status="exhausted", theta=self.theta, ends={}, work=0, limit=None)

    def negatives(self) -> np.ndarray:
        """Algorithm 2, line 6: ``nb |X|`` draws outside every box ``b(p)`` (:func:`bootstrap_negatives`)."""
        grow = self.opts.certain_margin if self.certain is not None else 0.0
        neg = bootstrap_negatives(self.X, self.extents, self.theta, self.n_draws, self.rng, self.opts.low_factor,
                                  self.cover, grow)
        if self.opts.gap_rule > 0:  # beyond the thesis: the clusters that chance gaps of the data leave go
            known = self.X if self.cover is None or not len(self.cover) else np.vstack([self.X, self.cover])
            neg = drop_chance_gaps(neg, known, self.extents, self.theta, self.opts.gap_rule)
        if self.certain is not None:  # beyond the thesis: the certain negatives last, the draws kept away from them
            r = self.opts.certain_radius
            if r > 0 and len(neg) and len(self.certain):
                near = in_boxes(neg, self.certain, (r * self.theta[0], r * self.theta[1]))
                if self.opts.certain_fill == "cluster" and near.any():  # the whole cluster a near draw is in
                    comp = _theta_linked_labels(neg, self.theta)
                    near = np.isin(comp, np.unique(comp[near]))
                neg = neg[~near]
            keep = self.opts.certain_keep
            if keep is not None and len(neg) and len(self.certain):  # only where an event says a hazard is
                from scipy.spatial import cKDTree

                reach = keep * max(self.theta)
                neg = neg[np.isfinite(cKDTree(self.certain).query(neg, k=1, distance_upper_bound=reach)[0])]
            neg = np.vstack([neg, self.certain])
        return neg

    def certain_ok(self, wrong: np.ndarray, n_neg: int) -> bool:
        """Beyond the thesis: at most ``alpha_neg`` of the certain negatives (the last rows of ``Neg``) called safe."""
        if self.certain is None or not len(self.certain):
            return True
        return int(wrong[len(wrong) - len(self.certain):].sum()) <= math.floor(self.tolerance[1] * len(self.certain))

    def exceptions(self, n_neg: int) -> tuple[int, int]:
        """Algorithm 2, line 4: how many positives and negatives an accepted formula may get wrong."""
        return int(math.floor(self.tolerance[0] * len(self.X))), int(math.floor(self.tolerance[1] * n_neg))

    def solve(self, solver, D: np.ndarray):
        """LEARN FORMULA on the examples added so far, within what is left of the budget."""
        skip = (0, 0)
        if self.opts.solver_tolerance:  # beyond the thesis: each solve may skip alpha of the active examples
            n_pos = len(self.X)
            skip = (int(math.floor(self.tolerance[0] * D[:n_pos].sum())),
                    int(math.floor(self.tolerance[1] * D[n_pos:].sum())))
        res = solver.solve(self.budget.wall_left(), *skip, work=self.budget.left)
        self.budget.charge(res.work)
        key = res.status if res.status != "unknown" else (res.limit or "unknown")
        self.stats["ends"][key] = self.stats["ends"].get(key, 0) + 1
        self.stats["rounds"] += 1
        return res

    def level(self, k: int | None, h: int | None, status: str) -> None:
        self.stats["levels"].append((k, h, status))

    def timed_out(self, limit: str | None, k: int | None = None, h: int | None = None) -> None:
        """The budget ran out before a formula was accepted (at level ``(k, h)``, if one was under way)."""
        if k is not None:
            self.level(k, h, "timeout")
        self.stats.update(status="timeout", limit=limit, work=self.budget.used)
        return None

    def found(self, k: int, h: int, best: _Accepted, neg: np.ndarray, limit: str | None = None) -> Formula:
        """The accepted formula of level ``(k, h)`` with its meta, pruned (and refined) by :meth:`finish`."""
        if limit:
            self.stats["limit"] = limit
        wrong, n_pos = best.wrong, len(self.X)
        self.level(k, h, "sat")
        self.stats.update(status="found", k=k, h=h, n_neg=len(neg), errors=int(wrong.sum()), negatives=neg)
        self.stats.update(work=self.budget.used)
        meta = {"theta": list(self.theta), "mu": self.opts.mu, "d": float(self.d), "k": k, "h": h,
                "backend": self.opts.backend, "seed": self.opts.seed, "n_pos": n_pos, "n_neg": int(len(neg)),
                "errors_pos": int(wrong[:n_pos].sum()), "errors_neg": int(wrong[n_pos:].sum()),
                "ends": dict(self.stats["ends"])}
        return self.finish(Formula(best.formula.parts, meta), neg)

    def finish(self, f: Formula, neg: np.ndarray) -> Formula:
        """Drop the clauses without evidence (:func:`_prune`); beyond the thesis, ``refine`` the rest, then
        ``hull_grow`` cuts each clause to its negatives (:func:`hull_cut`)."""
        f = _prune(f, neg)
        if self.opts.refine:
            from .refine import refine_formula

            f = refine_formula(f, self.X, neg, position=self.opts.refine_position)
        if self.opts.hull_grow is not None:
            f = hull_cut(f, neg, self.opts.hull_grow * min(self.theta))
        return f


def _prune(f: Formula, neg: np.ndarray) -> Formula:
    """Drop clauses that reject no bootstrapped negative: an unsafe region without evidence.

    Dropping a clause only makes points safe, so every positive stays covered and every
    negative stays rejected by its other clause; with no negatives at all the result is
    the formula True (no clause), not an arbitrary polygon the solver happened to return.
    """
    from .formula import Part

    part = f.parts[0]
    lit = neg @ part.halfspaces[:, :2].T <= part.halfspaces[:, 2] if len(neg) else np.zeros((0, len(part.halfspaces)), bool)
    keep = [c for c in part.clauses if len(neg) and (~lit[:, list(c)].any(axis=1)).any()]
    if len(keep) == len(part.clauses):
        return f
    used = sorted({j for c in keep for j in c})
    remap = {j: n for n, j in enumerate(used)}
    hs = part.halfspaces[used].reshape(-1, 3)
    meta = dict(f.meta, pruned_clauses=len(part.clauses) - len(keep))
    return Formula((Part(part.area, hs, tuple(tuple(remap[j] for j in c) for c in keep)),), meta)


def chance_gap_radius(n: int, area: float) -> float:
    """Radius of the largest empty disk that ``n`` uniform points leave by chance in ``area`` (a heuristic).

    ``r = sqrt((ln n + 2 ln ln n) / (pi n / area))``, ``n`` taken as at least 3. It is of the order of the
    asymptotic largest empty disk of a Poisson pattern of density ``n / area`` (the coverage threshold of
    Janson's theorem, ``ln n + ln ln n``, with a larger second term); ``gap_rule``'s factor ``K = 1`` was tuned
    with this form, so it is kept as it is (``experiments/README.md``, "the three sparse-data rules").
    """
    if not area > 0:
        raise ValueError(f"area must be > 0 (the extents' area, for the points' density), got {area!r}")
    n = max(int(n), 3)
    return math.sqrt((math.log(n) + 2 * math.log(math.log(n))) / (math.pi * n / area))


def drop_chance_gaps(neg: np.ndarray, known: np.ndarray, extents: Sequence[float], theta: tuple[float, float],
                     factor: float) -> np.ndarray:
    """Beyond the thesis (``gap_rule``): the bootstrapped negatives without the clusters that a gap of the data left.

    A cluster (:func:`negative_components`, links no longer than ``theta``) is kept only if its largest
    empty circle -- the largest distance from one of its draws to the nearest point of ``known`` -- exceeds
    ``factor`` times :func:`chance_gap_radius` of ``len(known)`` points in the extents' area. A hazard leaves a
    hole larger than any chance gap, so its cluster stays whole and its boundary does not move; the clusters
    in the chance gaps of sparse data go, and with them the clauses that would hold no hazard.

    Args:
        neg: ``(M, 2)`` bootstrapped negatives (Algorithm 2, line 6).
        known: ``(N, 2)`` known-safe positions (``X`` and the ``coverage`` points).
        extents: ``(xmin, ymin, xmax, ymax)`` of the (sub-)area, for the density.
        theta: Eq. 4.6's box half-sizes, the clusters' link length.
        factor: ``K``: a cluster stays when its empty circle exceeds ``K`` chance gaps.

    Returns:
        The kept negatives, in their original order.
    """
    from scipy.spatial import cKDTree

    if len(neg) == 0:
        return neg
    x0, y0, x1, y1 = extents
    r_gap = chance_gap_radius(len(known), (x1 - x0) * (y1 - y0))
    empty, _ = cKDTree(known).query(neg, k=1)
    keep = [c for c in negative_components(neg, theta) if empty[c].max() > factor * r_gap]
    return neg[np.sort(np.concatenate(keep))] if keep else neg[:0]


def hull_cut(f: Formula, neg: np.ndarray, grow: float) -> Formula:
    """Beyond the thesis (``hull_grow``): each clause's unsafe set cut to its own evidence.

    A clause calls unsafe the points where all its literals are false. The cut adds to each clause
    one literal per facet of the convex hull of the negatives it rejects, each facet moved outwards by
    ``grow`` (in the positions' units): the clause then calls unsafe only inside that grown hull, however
    far the positives let its polygon reach. (Moving the facets out grows a vertex of angle ``a`` by
    ``grow / sin(a / 2)``, so a thin hull reaches farther along its length than ``grow``.) Every negative
    a clause rejected stays rejected and every positive stays covered (a clause only gains literals). A clause with fewer than 3 negatives, or with
    collinear ones, is left as it is. A literal the formula already holds is reused, not added again (a
    decomposed clause is cut in its piece and again in the whole, usually by the same hull).
    ``meta["hull_cut"]`` is set; ``meta``'s ``k`` and ``h`` stay those of Eq. 4.8's level, as after pruning
    (``Formula.h`` counts the halfspaces).

    Args:
        f: a single-part formula (``learn_support``'s; cut a sub-area formula part by part).
        neg: ``(M, 2)`` the bootstrapped negatives it was learned against.
        grow: the facets' outward move, in the positions' units (``hull_grow * theta``), > 0: at 0 the
            negatives on the hull would satisfy the new literals and count as safe.
    """
    from scipy.spatial import ConvexHull, QhullError

    from .formula import Part

    if len(f.parts) != 1:
        raise ValueError(f"hull_cut takes a single-part formula (learn_support's), got {len(f.parts)} parts; cut "
                         "each part's own formula")
    if not (isinstance(grow, (int, float, np.integer, np.floating)) and 0 < grow < math.inf):
        raise ValueError(f"grow must be a positive, finite distance (hull_grow * theta), got {grow!r}")
    part = f.parts[0]
    if not part.clauses or len(neg) == 0:
        return f
    lit = neg @ part.halfspaces[:, :2].T <= part.halfspaces[:, 2]
    rows = [np.asarray(r, dtype=np.float64) for r in part.halfspaces]
    index = {r.tobytes(): j for j, r in enumerate(rows)}  # a literal already in the formula is reused
    clauses = []
    for c in part.clauses:
        mine = neg[~lit[:, list(c)].any(axis=1)]
        try:
            eq = ConvexHull(mine).equations if len(mine) >= 3 else None
        except QhullError:  # collinear negatives: no hull to cut to
            eq = None
        if eq is None:
            clauses.append(tuple(c))
            continue
        # the facet a x + b y + c <= 0 grown by ``grow``; a point beyond it (outside the hull) satisfies the literal
        new = list(c)
        for r in np.column_stack([-eq[:, :2], eq[:, 2] - grow]):
            j = index.setdefault(r.tobytes(), len(rows))
            if j == len(rows):
                rows.append(r)
            if j not in new:  # the same literal twice in a clause (a clause cut twice) is the same clause
                new.append(j)
        clauses.append(tuple(new))
    return Formula((Part(part.area, np.vstack(rows), tuple(clauses)),), dict(f.meta, hull_cut=True))


def merge_ends(total: dict, ends: dict | None) -> dict:
    """Add the solve-ending counts ``ends`` into ``total`` (in place) and return it."""
    for key, n in (ends or {}).items():
        total[key] = total.get(key, 0) + int(n)
    return total


# ---------------------------------------------------------------------------------- decompose (beyond the thesis)


def _theta_linked_labels(points: np.ndarray, theta: tuple[float, float]) -> np.ndarray:
    """Connected-component label of each point, two points linked when no farther apart than
    ``theta`` per axis (the box of Eq. 4.6): a KD-tree's pairs in theta-scaled Chebyshev distance."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    P = np.asarray(points, dtype=np.float64) / np.asarray(theta, dtype=np.float64)
    pairs = cKDTree(P).query_pairs(1.0, p=np.inf, output_type="ndarray")
    n = len(P)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else coo_matrix((n, n))
    return connected_components(g, directed=False)[1]


def negative_components(neg: np.ndarray, theta: tuple[float, float]) -> list[np.ndarray]:
    """Clusters of bootstrapped negatives: connected components of the graph linking two
    negatives no farther apart than ``theta`` (per axis, the box of Eq. 4.6).

    Returns index arrays, largest cluster first (ties by the smallest index), so the order
    depends on the negatives only.
    """
    if len(neg) == 0:
        return []
    comp = _theta_linked_labels(neg, theta)
    groups = [np.flatnonzero(comp == c) for c in range(int(comp.max()) + 1)]
    return sorted(groups, key=lambda g_: (-len(g_), int(g_[0])))


def _split_two(P: np.ndarray, iters: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic 2-means: start from the two ends of the cluster's longest extent."""
    a = int(np.argmax(np.sum((P - P[0]) ** 2, axis=1)))
    b = int(np.argmax(np.sum((P - P[a]) ** 2, axis=1)))
    c = P[[a, b]].astype(np.float64)
    lab = np.zeros(len(P), dtype=bool)
    for _ in range(iters):
        new = np.sum((P - c[1]) ** 2, axis=1) < np.sum((P - c[0]) ** 2, axis=1)
        if new.all() or not new.any():
            new = np.arange(len(P)) >= len(P) // 2  # degenerate (coincident points): halve by index
        if (new == lab).all():
            break
        lab = new
        c = np.array([P[~lab].mean(axis=0), P[lab].mean(axis=0)])
    return np.flatnonzero(~lab), np.flatnonzero(lab)


def _learn_decomposed(run: _Run, neg: np.ndarray) -> Formula | None:
    """``decompose=True`` (beyond the thesis): Algorithm 2 one clause at a time, the clauses ANDed.

    The bootstrapped negatives are split into clusters (:func:`negative_components`, links no
    longer than ``theta``; those under ``min_cluster`` are left out); a hazard is one cluster, so
    each needs clauses of its own. Each cluster is learned by :func:`learn_support` with ``k = 1``
    against all of ``X`` -- a convex polygon of up to ``clause_sides[1]`` sides (8 without it) --
    which fixes the clause-to-negatives assignment from the geometry instead of searching it. A
    cluster that no such polygon holds (two touching hazards) is split in two (:func:`_split_two`)
    and each half learned in turn. Pieces go largest first, each with a share of what is left of
    the budget in proportion to its size (what it leaves over flows on); a piece with no formula is
    left out and its negatives count as errors for the tolerance check of the whole.
    """
    X, opts, st, budget = run.X, run.opts, run.stats, run.budget
    tol_pos, tol_neg = run.tolerance
    first_certain = len(neg) - (0 if run.certain is None else len(run.certain))
    # a cluster that holds a certain negative is a hazard the robot touched, however few its draws
    comps = [c for c in negative_components(neg, run.theta) if len(c) >= opts.min_cluster or c.max() >= first_certain]
    st["components"] = len(comps)
    h_cap = opts.clause_sides[1] if opts.clause_sides is not None else 8
    if opts.max_h is not None:
        h_cap = min(h_cap, opts.max_h)
    piece_opts = opts.replace(max_k=1, max_h=max(h_cap, opts.h0), decompose=False, refine=False)
    rows, clauses, failed = [], [], []
    queue = [np.asarray(c) for c in comps]
    pos_wrong = np.zeros(len(X), dtype=bool)
    n_pieces = 0
    while queue:
        idx = queue.pop(0)
        remaining = budget.wall_left()
        ran_out = budget.over()
        if ran_out:
            run.level(None, None, "timeout")
            st["limit"] = ran_out
            failed.extend(range(n_pieces, n_pieces + 1 + len(queue)))
            break
        frac = len(idx) / (len(idx) + sum(len(c) for c in queue))  # by size; leftovers flow on
        work_share = None if budget.left is None else max(1, int(math.floor(budget.left * frac)))
        # the positives the pieces may misclassify share one budget, alpha_pos |X| (an upper bound on the whole's)
        pos_left = max(0, math.floor(tol_pos * len(X)) - pos_wrong.sum())
        sub: dict = {}
        f = learn_support(X, run.extents, piece_opts, d=run.d, fixed_negatives=neg[idx], stats=sub,
                          timeout=remaining * frac, tolerance=(pos_left / len(X) + 1e-12, tol_neg),
                          seed=int(np.random.SeedSequence([opts.seed, 7, n_pieces]).generate_state(1)[0]),
                          **{("rlimit" if budget.unit == "rlimit" else "mip_nodes"): work_share})
        budget.charge(sub.get("work", 0))
        merge_ends(st["ends"], sub.get("ends"))
        if sub.get("limit"):
            st["limit"] = sub["limit"]
        st["rounds"] += sub.get("rounds", 0)
        st["levels"].extend(sub.get("levels", []))
        if f is None and sub.get("status") == "exhausted" and len(idx) >= 2:
            a, b = _split_two(neg[idx])  # no convex polygon holds the cluster: split it
            queue = sorted([idx[a], idx[b]], key=len, reverse=True) + queue
            continue
        if f is None:
            failed.append(n_pieces)
        else:
            part = f.parts[0]
            pos_wrong |= ~part.cnf(X)
            off = sum(len(r) for r in rows)
            rows.append(part.halfspaces)
            clauses.extend(tuple(j + off for j in c) for c in part.clauses)
        n_pieces += 1
    hs = np.vstack(rows) if rows else np.zeros((0, 3))
    f = Formula.cnf(hs, clauses)
    S = np.vstack([X, neg])
    lab = np.concatenate([np.ones(len(X), bool), np.zeros(len(neg), bool)])
    wrong = f(S) != lab
    e_pos, e_neg = int(wrong[: len(X)].sum()), int(wrong[len(X):].sum())
    st.update(failed_components=failed, pieces=n_pieces, work=budget.used)
    if e_pos > math.floor(tol_pos * len(X)) or e_neg > math.floor(tol_neg * len(neg)) or not run.certain_ok(wrong, len(neg)):
        st["status"] = "timeout" if budget.over() else "exhausted"
        return None
    k, h = len(clauses), len(hs)
    st.update(status="found", k=k, h=h, n_neg=len(neg), errors=e_pos + e_neg, negatives=neg)
    meta = {"theta": list(run.theta), "mu": opts.mu, "d": float(run.d), "backend": opts.backend, "seed": opts.seed,
            "k": k, "h": h, "n_pos": len(X), "n_neg": int(len(neg)), "errors_pos": e_pos, "errors_neg": e_neg,
            "components": len(comps), "pieces": n_pieces, "failed_components": failed, "ends": dict(st["ends"])}
    return run.finish(Formula(f.parts, meta), neg)
