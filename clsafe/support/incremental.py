"""LEARN FORMULA and LEARN SUPPORT: the incremental INCAL+ scheme (thesis §4.2.2, Algorithm 2).

* :func:`learn_formula` -- one ``CNF(k, h)`` that classifies labelled examples exactly
  (the "LEARN FORMULA" call of Algorithm 2), on the ``"z3"`` or ``"milp"`` backend
  (:mod:`clsafe.support.backends`).
* :func:`learn_support` -- Algorithm 2 on positive-only data ``X``: bootstrap negatives
  from the complement of the union of boxes ``B_theta`` (Eq. 4.5, 4.6), learn from a
  random tenth of ``S = X u Neg``, add at most ``n/2`` misclassified examples per round,
  and raise ``(k, h)`` along the cost ``w_k k + w_h h`` (Eq. 4.8) when the solver
  answers *unsat*.
* ``learn_support(..., decompose=True)`` (beyond the thesis) -- the same scheme, one clause
  at a time: the bootstrapped negatives are split into clusters (:func:`negative_components`,
  a hazard is one cluster) and each cluster gets its own convex polygon against all of
  ``X``; the clauses are ANDed. A CNF's clauses each reject a group of negatives, so this
  fixes the clause-to-negatives assignment from the geometry instead of searching it --
  the joint search's refutations at too small ``k`` are what ran out of time on sub-areas
  with several hazards (``benchmarks/support_learning.py --decompose on,off``).

Defaults are the thesis's §5.2 "Parameters Setting": ``mu0 = 1.5``, ``alpha = 0.2``,
``nb = 1``, ``k0 = 1``, ``h0 = 4``, ``w_k = 3``, ``w_h = 1``, initial subset ``|X| / 10``.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any, Sequence

import numpy as np

from .backends import BACKENDS, MARGIN, make_solver
from .formula import Formula, check_extents, check_points

__all__ = [
    "learn_formula",
    "learn_support",
    "nn_distance",
    "theta_for",
    "in_boxes",
    "bootstrap_negatives",
    "complexity_schedule",
    "negative_components",
]


def _check_timeout(timeout: float, name: str = "timeout") -> float:
    try:
        t = float(timeout)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number of seconds, got {timeout!r}") from None
    if not t > 0 or not math.isfinite(t):
        raise ValueError(f"{name} must be a positive, finite number of seconds, got {timeout!r}")
    return t


def _check_work(value: Any, name: str) -> int | None:
    """A deterministic budget: None (none) or an integer >= 1, else a ValueError naming ``name``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be None or an integer >= 1 (a deterministic solver budget), got {value!r}")
    return int(value)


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


def _count_end(st: dict, res) -> None:
    """Record how a solve ended in ``st["ends"]``: sat / unsat, or the limit that stopped it."""
    key = res.status if res.status != "unknown" else (res.limit or "unknown")
    ends = st.setdefault("ends", {})
    ends[key] = ends.get(key, 0) + 1


def merge_ends(total: dict, ends: dict | None) -> dict:
    """Add the solve-ending counts ``ends`` into ``total`` (in place) and return it."""
    for key, n in (ends or {}).items():
        total[key] = total.get(key, 0) + int(n)
    return total


def _check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return backend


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
    timeout = _check_timeout(timeout)
    _check_backend(backend)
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
                        coverage: np.ndarray | None = None) -> np.ndarray:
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
    """
    x0, y0, x1, y1 = extents
    draws = rng.uniform((x0, y0), (x1, y1), size=(int(n_draws), 2))
    if coverage is not None and len(coverage):
        X = np.vstack([X, coverage])
    core = ~in_boxes(draws, X, theta)
    if low_factor is None or not core.any():
        return draws[core]
    if not 0 < low_factor < 1:
        raise ValueError(f"low_factor must be in (0, 1), got {low_factor!r}")
    low = ~in_boxes(draws, X, (theta[0] * low_factor, theta[1] * low_factor))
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



def learn_support(X: Any, extents: Sequence[float], mu: float = 1.5, timeout: float = 60.0, tolerance: float = 0.2,
                  nb: float = 1.0, backend: str = "z3", seed: int = 0, *, k0: int = 1, h0: int = 4,
                  w_k: float = 3.0, w_h: float = 1.0, initial_fraction: float = 0.1, d: float | None = None,
                  max_k: int | None = None, max_h: int | None = None, margin: float = MARGIN,
                  symmetries: str = "", negations: bool = False, polish: int = 20,
                  refine: bool = False, refine_position: float = 0.5, low_factor: float | None = None,
                  solver_tolerance: bool = False, clause_sides: tuple[int, int] | None = None,
                  carry: bool = False, decompose: bool = False, min_cluster: int = 1, negatives: Any = None,
                  coverage: Any = None, rlimit: int | None = None, mip_nodes: int | None = None,
                  stats: dict | None = None) -> Formula | None:
    """LEARN SUPPORT (Algorithm 2): a ``CNF(k, h)`` covering ``X`` but not the far-away region.

    Args:
        X: ``(N, 2)`` positive-only positions, inside ``extents``.
        extents: ``(xmin, ymin, xmax, ymax)``, the variable domains (Safety Gym's
            ``placement_extents``).
        mu: threshold multiplier; ``theta = mu * d`` (Eq. 4.5, 4.6). Thesis default 1.5.
        timeout: seconds for the whole call; each solver call gets what is left. With ``rlimit`` /
            ``mip_nodes`` set it is only the safety net (a run ended by it depends on the machine).
        tolerance: alpha; a formula is accepted when it misclassifies at most
            ``alpha |X|`` positives and at most ``alpha |Neg|`` negatives. This per-class
            reading of "right on ``|S| - alpha |S|`` instances" is stricter than the total
            count (it implies it) and stops the all-safe formula from being accepted
            when negatives are few. A pair ``(alpha_pos, alpha_neg)`` sets the two
            separately. Thesis default 0.2.
        nb: negatives bootstrap coefficient: ``nb |X|`` uniform draws (thesis default 1).
        backend: ``"z3"`` (default) or ``"milp"``.
        seed: seeds the negatives, the subsets and the solver.
        k0, h0, w_k, w_h: start and weights of Eq. 4.8 (thesis: 1, 4, 3, 1).
        initial_fraction: size of the first subset ``D`` as a fraction of ``|X|`` (1/10).
        d: precomputed Eq. 4.5 distance (normalised); computed from ``X`` if None.
        max_k, max_h: optional caps on the schedule.
        margin, symmetries, negations: backend options (:mod:`clsafe.support.backends`).
        polish: beyond the thesis: once a formula is accepted, keep adding misclassified
            examples for up to ``polish`` more rounds at the same ``(k, h)`` and return the
            formula with the fewest errors on ``S`` (stops early at zero errors, at unsat or
            at the deadline). ``0`` is the thesis's Algorithm 2 (return at acceptance).
        low_factor: beyond the thesis: hysteresis negatives (:func:`bootstrap_negatives`).
        clause_sides: beyond the thesis: ``(lo, hi)`` skips the ``(k, h)`` of Eq. 4.8 outside
            ``lo k <= h <= hi k`` -- a hazard is a compact convex blob, so each clause gets
            between ``lo`` and ``hi`` halfspaces (e.g. ``(4, 8)``: quadrilateral to octagon).
            Fewer levels to refute before the right ``k`` is reached. None: every level.
        carry: beyond the thesis: bootstrap the negatives once and start each new ``(k, h)``
            from the previous level's subset ``D`` (the examples that refuted it), as INCAL's
            parameter-free learner passes its data on, instead of a fresh random tenth.
        decompose: beyond the thesis: split the bootstrapped negatives into their clusters
            (:func:`negative_components`, links no longer than ``theta``) and learn one CNF per
            cluster against all of ``X`` with the same Eq. 4.8 schedule, then AND them (their
            clauses stacked). A hazard is one cluster, so each needs its own clause(s); learning
            them one at a time replaces one joint search over which clause rejects which negative
            -- the part of the problem whose refutation at too small ``k`` eats the time budget --
            by small independent ones. Each cluster gets one clause (a convex polygon of up to
            ``clause_sides[1]`` sides, 8 without it, along Eq. 4.8's ``k = 1`` levels); a
            cluster that no such polygon holds (two touching hazards) is split in two by a
            deterministic 2-means and each half is learned in turn. Pieces are learned largest
            first, each with a share of the time left in proportion to its size (what it leaves
            over flows on); a piece with no formula in its share is left out, and its negatives
            count as errors for the tolerance check of the whole. Same seeds give the same formula.
        min_cluster: with ``decompose``, clusters of fewer negatives are left out (their
            negatives count as errors for the tolerance): a few draws in a gap of the data
            rather than a hazard. 1 keeps every cluster.
        negatives: beyond the thesis: use these ``(M, 2)`` negatives instead of bootstrapping
            them (``decompose`` passes each cluster this way).
        coverage: beyond the thesis: ``(M, 2)`` further positive positions (e.g. the rest of a
            sub-area's trajectory data beyond ``S``) that only veto bootstrapped negatives -- a
            draw inside the box ``b(p)`` of one of them is not kept -- and are not examples of the
            solver, so the problem's size stays that of ``X``. Where the data are sparse, the
            ``|S|`` points alone leave gaps that fill with negatives although other recorded
            positions lie in them. None (the thesis): only ``X``'s boxes count.
        solver_tolerance: beyond the thesis: let each solver call skip up to ``alpha`` of the
            active positives / negatives (:mod:`clsafe.support.backends`), so a few stray
            bootstrapped negatives in the subset do not force extra clauses or *unsat*.
        refine, refine_position: beyond the thesis: re-solve the accepted formula's
            coefficients as a max-margin QP on ``S`` (:func:`clsafe.support.refine.refine_formula`).
        rlimit: beyond the thesis (issue 19): the deterministic budget of the whole call for the z3
            backend, in z3 resource units (``rlimit``); each solve gets what is left. The same
            inputs then give the same formula on any machine. None: the wall clock only.
        mip_nodes: the same for the MILP backend, in HiGHS branch-and-bound nodes (each solve
            costs at least one).
        stats: if a dict is given, it is filled with ``k``, ``h``, ``rounds``, ``n_neg``,
            ``levels`` (``[(k, h, status)]``), ``status`` ("found", "timeout", "exhausted"; "timeout"
            when a budget ran out), ``work`` (the budget units used), ``ends`` (how many solves
            ended sat / unsat / by ``"rlimit"``, ``"nodes"`` or ``"wall"``) and ``limit`` (the
            budget that ended the call, if one did).

    Returns:
        The formula (single part, ``area=None``; ``meta`` holds ``theta``, ``mu``, ``k``,
        ``h``) or ``None`` if none was found within ``timeout``. Clauses that reject no
        bootstrapped negative are dropped (an unsafe region without evidence; with no
        negatives at all the formula is True).
    """
    t0 = time.monotonic()
    X = check_points(X, "X", allow_empty=False)
    extents = check_extents(extents)
    check_inside(X, extents)
    timeout = _check_timeout(timeout)
    _check_backend(backend)
    if not (isinstance(mu, (int, float, np.floating)) and mu > 0 and math.isfinite(mu)):
        raise ValueError(f"mu must be a positive number, got {mu!r}")
    tol_pos, tol_neg = (tolerance, tolerance) if np.isscalar(tolerance) else tuple(tolerance)
    if not (0 <= tol_pos < 1 and 0 <= tol_neg < 1):
        raise ValueError(f"tolerance must be in [0, 1) (or a (positives, negatives) pair of such), got {tolerance!r}")
    if not nb > 0:
        raise ValueError(f"nb must be > 0 (it sets nb*|X| negative draws), got {nb!r}")
    if not 0 < initial_fraction <= 1:
        raise ValueError(f"initial_fraction must be in (0, 1], got {initial_fraction!r}")
    rlimit = _check_work(rlimit, "rlimit")
    mip_nodes = _check_work(mip_nodes, "mip_nodes")
    budget = _Budget(timeout - (time.monotonic() - t0), rlimit if backend == "z3" else mip_nodes,
                     "rlimit" if backend == "z3" else "nodes")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4242]))
    if d is None:
        d = nn_distance(X, extents)
    theta = theta_for(d, float(mu), extents)
    n_draws = max(1, int(round(nb * len(X))))
    st = stats if stats is not None else {}
    st.update(levels=[], rounds=0, status="exhausted", theta=theta, ends={}, work=0, limit=None)
    opts: dict[str, Any] = {"margin": margin}
    if backend == "z3":
        opts.update(symmetries=symmetries, negations=negations)

    fixed_neg = None if negatives is None else check_points(negatives, "negatives", allow_empty=True)
    cover = None if coverage is None else check_points(coverage, "coverage", allow_empty=True)
    if decompose:
        if fixed_neg is not None:
            raise ValueError("decompose=True bootstraps its own negatives; pass negatives=None")
        neg = bootstrap_negatives(X, extents, theta, n_draws, rng, low_factor, cover)
        comps = [c for c in negative_components(neg, theta) if len(c) >= int(min_cluster)]
        if len(neg):
            return _learn_decomposed(
                X, extents, neg, comps, budget, st, tol_pos=tol_pos, tol_neg=tol_neg,
                meta={"theta": list(theta), "mu": float(mu), "d": float(d), "backend": backend, "seed": int(seed)},
                refine=refine, refine_position=refine_position,
                kwargs=dict(mu=mu, nb=nb, backend=backend, k0=k0, h0=h0, w_k=w_k, w_h=w_h,
                            initial_fraction=initial_fraction, d=d, max_k=max_k, max_h=max_h, margin=margin,
                            symmetries=symmetries, negations=negations, polish=polish,
                            solver_tolerance=solver_tolerance, clause_sides=clause_sides, carry=carry))
        fixed_neg = neg  # no negatives: the plain scheme (the formula True)
    if max_h is not None:
        max_k = max_h if max_k is None else min(max_k, max_h)
    cap_cost = w_k * max_k + w_h * max_h if (max_k is not None and max_h is not None) else math.inf
    carried = None
    for k, h in complexity_schedule(k0, h0, w_k, w_h):
        if w_k * k + w_h * h > cap_cost:
            break
        if (max_k is not None and k > max_k) or (max_h is not None and h > max_h):
            continue
        if clause_sides is not None and not (clause_sides[0] * k <= h <= clause_sides[1] * k):
            continue
        if budget.over():
            st.update(status="timeout", limit=budget.over(), work=budget.used)
            return None
        if not carry or carried is None:  # Algorithm 2, line 6: fresh negatives for this (k, h)
            neg = (bootstrap_negatives(X, extents, theta, n_draws, rng, low_factor, cover) if fixed_neg is None
                   else fixed_neg)
            S = np.vstack([X, neg])
            lab = np.concatenate([np.ones(len(X), bool), np.zeros(len(neg), bool)])
        n_pos_allowed = int(math.floor(tol_pos * len(X)))
        n_neg_allowed = int(math.floor(tol_neg * len(neg)))
        n = max(1, int(math.ceil(initial_fraction * len(X))))
        n = min(n, len(S))
        if carry and carried is not None:
            first = np.flatnonzero(carried)
        else:
            first = rng.choice(len(S), size=n, replace=False)
        active = np.zeros(len(S), dtype=bool)
        active[first] = True
        carried = active  # the same array: the examples added below are carried on too
        solver = make_solver(backend, k, h, seed=seed, **opts)
        solver.add(S[first], lab[first])
        best, best_wrong, polish_left = None, 0, 0

        def _found() -> Formula:
            f, wrong = best
            st["levels"].append((k, h, "sat"))
            st.update(status="found", k=k, h=h, n_neg=len(neg), errors=int(wrong.sum()), negatives=neg)
            st.update(work=budget.used)
            meta = {"theta": list(theta), "mu": float(mu), "d": float(d), "k": k, "h": h,
                    "backend": backend, "seed": int(seed), "n_pos": len(X), "n_neg": int(len(neg)),
                    "errors_pos": int(wrong[: len(X)].sum()), "errors_neg": int(wrong[len(X):].sum()),
                    "ends": dict(st["ends"])}
            f = _prune(Formula(f.parts, meta), neg)
            if refine:
                from .refine import refine_formula

                f = refine_formula(f, X, neg, position=refine_position)
            return f

        while True:
            ran_out = budget.over()
            if ran_out and best is not None:
                st["limit"] = ran_out
                return _found()
            if ran_out:
                st["levels"].append((k, h, "timeout"))
                st.update(status="timeout", limit=ran_out, work=budget.used)
                return None
            skip_pos = int(math.floor(tol_pos * active[: len(X)].sum())) if solver_tolerance else 0
            skip_neg = int(math.floor(tol_neg * active[len(X):].sum())) if solver_tolerance else 0
            res = solver.solve(budget.wall_left(), skip_pos, skip_neg, work=budget.left)
            budget.charge(res.work)
            _count_end(st, res)
            st["rounds"] += 1
            if res.status != "sat" and best is not None:
                if res.status == "unknown":
                    st["limit"] = res.limit
                return _found()
            if res.status == "unknown":
                st["levels"].append((k, h, "timeout"))
                st.update(status="timeout", limit=res.limit, work=budget.used)
                return None
            if res.status == "unsat":
                st["levels"].append((k, h, "unsat"))
                break
            f = Formula.cnf(res.halfspaces, res.clauses)
            wrong = f(S) != lab
            n_wrong = int(wrong.sum())
            if best is None and wrong[: len(X)].sum() <= n_pos_allowed and wrong[len(X):].sum() <= n_neg_allowed:
                best, best_wrong = (f, wrong), n_wrong  # accepted (Algorithm 2, line 11)
                polish_left = int(polish)
            elif best is not None and n_wrong <= best_wrong:
                best, best_wrong = (f, wrong), n_wrong
                polish_left -= 1
            elif best is not None:
                polish_left -= 1
            if best is not None and (best_wrong == 0 or polish_left <= 0):
                return _found()
            cand = np.flatnonzero(wrong & ~active)
            if len(cand) == 0:  # every misclassified example is already active: cannot happen for exact solvers
                if best is not None:
                    return _found()
                st["levels"].append((k, h, "stuck"))
                break
            pick = rng.choice(cand, size=min(len(cand), max(1, n // 2)), replace=False)
            active[pick] = True
            solver.add(S[pick], lab[pick])
    st["work"] = budget.used
    return None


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


def _learn_decomposed(X: np.ndarray, extents, neg: np.ndarray, comps: list[np.ndarray], budget: _Budget, st: dict,
                      tol_pos: float, tol_neg: float, meta: dict, refine: bool, refine_position: float,
                      kwargs: dict) -> Formula | None:
    """``decompose=True`` of :func:`learn_support`: one convex polygon (a clause) per piece, ANDed."""
    seed = int(meta["seed"])
    rows, clauses, failed = [], [], []
    st["components"] = len(comps)
    cs = kwargs.get("clause_sides")
    h_cap = int(cs[1]) if cs is not None else 8
    if kwargs.get("max_h") is not None:
        h_cap = min(h_cap, int(kwargs["max_h"]))
    kw = dict(kwargs, max_k=1, max_h=max(h_cap, int(kwargs.get("h0", 4))))
    queue = [np.asarray(c) for c in comps]
    pos_wrong = np.zeros(len(X), dtype=bool)
    n_pieces = 0
    n_fail_neg = 0
    while queue:
        idx = queue.pop(0)
        remaining = budget.wall_left()
        ran_out = budget.over()
        if ran_out:
            st["levels"].append((None, None, "timeout"))
            st["limit"] = ran_out
            failed.extend(range(n_pieces, n_pieces + 1 + len(queue)))
            n_fail_neg += len(idx) + sum(len(c) for c in queue)
            break
        sub: dict = {}
        frac = len(idx) / (len(idx) + sum(len(c) for c in queue))  # by size; leftovers flow on
        share = remaining * frac
        work_share = None if budget.left is None else max(1, int(math.floor(budget.left * frac)))
        # the positives the pieces may misclassify share one budget, alpha_pos |X| (an upper bound on the whole's)
        pos_left = max(0, math.floor(tol_pos * len(X)) - pos_wrong.sum())
        f = learn_support(X, extents, timeout=share, tolerance=(pos_left / len(X) + 1e-12, tol_neg),
                          seed=int(np.random.SeedSequence([seed, 7, n_pieces]).generate_state(1)[0]),
                          refine=False, negatives=neg[idx], stats=sub,
                          **dict(kw, **{("rlimit" if budget.unit == "rlimit" else "mip_nodes"): work_share}))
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
            n_fail_neg += len(idx)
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
    if e_pos > math.floor(tol_pos * len(X)) or e_neg > math.floor(tol_neg * len(neg)):
        st["status"] = "timeout" if budget.over() else "exhausted"
        return None
    k, h = len(clauses), len(hs)
    st.update(status="found", k=k, h=h, n_neg=len(neg), errors=e_pos + e_neg, negatives=neg)
    f = Formula(f.parts,
                dict(meta, k=k, h=h, n_pos=len(X), n_neg=int(len(neg)), errors_pos=e_pos, errors_neg=e_neg,
                     components=len(comps), pieces=n_pieces, failed_components=failed, ends=dict(st["ends"])))
    f = _prune(f, neg)
    if refine:
        from .refine import refine_formula

        f = refine_formula(f, X, neg, position=refine_position)
    return f
