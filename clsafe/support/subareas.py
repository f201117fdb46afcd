"""Divide and learn: support learning in sub-areas, in parallel (thesis §5.2.1, Algorithm 4, Eq. 5.2).

:func:`create_subsets` splits the extents into a grid of sub-areas; :func:`learn_support_in_subareas`
learns one formula per sub-area from its own sample ``S_j`` (LEARN SUPPORTS ADAPTIVE +
VALIDATION) and returns their union ``OR_j (in area_j AND chi_j)`` (Eq. 5.2).

Sub-area rule. Algorithm 4 cuts each axis of length ``l`` into ``l // dimension``
intervals, which gives 3 x 3 = 9 sub-areas for the 3 x 3 extents of Env-1/2 and
5 x 5 = 25 for Env-3 with ``dimension = 1``; the thesis reports ``M = 4`` and ``M = 16``
(§5.2.2), i.e. 2 x 2 and 4 x 4 grids. Those counts are what ``numpy.linspace(lo, hi,
l // dimension)`` gives when its points are taken as interval *edges* (``n`` edges make
``n - 1`` intervals). ``rule="alg4"`` (the default) is Algorithm 4 as written,
``max(1, l // dimension)`` intervals per axis; ``rule="thesis"`` reproduces the reported
counts, ``max(1, l // dimension - 1)``. With the same ``S_j = 200`` a smaller
sub-area holds denser data, so Eq. 4.5's ``d`` and ``theta`` shrink and the negatives
reach closer to the hazard edges; the price is more sub-areas (time). (Why ``"alg4"`` is the
default: experiments/README.md, section "Earlier sessions' measurements, moved out of the docstrings".)

Parallelism (the thesis names it as future work): sub-areas are independent, so they
are learned in worker processes (``multiprocessing`` ``spawn`` context, so z3 and cvxpy start
clean, whatever threads the parent runs). The workers need nothing from the main module, so
while they start the main module is hidden from ``spawn`` and a plain script needs no
``if __name__ == "__main__":`` guard (:func:`_without_main_reimport`); should a child still
re-enter the learner while importing, the error names the cause and the fix. Each sub-area's seed is derived from the global seed and the
sub-area index only (:func:`area_seed`), never from the worker, so the formula is the
same for any number of workers (up to z3 time limits, see
:mod:`clsafe.support.backends`). A worker that dies (killed, out of memory) makes the
call raise :class:`RuntimeError` naming the sub-area; it never hangs.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any, Sequence

import numpy as np

from .adaptive import learn_supports_adaptive
from .formula import Formula, Part, check_extents, check_points
from .incremental import ContradictingNegativesWarning, check_inside, check_negatives, merge_ends
from .options import SELECT_MODES, SUBAREA_RULES, SubareaOptions, SupportOptions, check_positive
from .validation import validate

__all__ = ["create_subsets", "learn_support_in_subareas", "SafetyNetWarning", "area_seed", "select_sample",
           "SUBAREA_RULES", "TRAJECTORY_SETTINGS"]

_CRASH_ENV = "CLSAFE_SUPPORT_CRASH_AREA"  # test hook: a worker learning this sub-area index kills itself


#: Beyond the thesis: :func:`learn_support_in_subareas` options for trajectory data (regime (b)).
#: The defaults were chosen on uniform points (regime (a)); on an agent's trajectories Algorithm 1's mu
#: search with Algorithm 3's validation keeps choosing the smallest theta, because the validation score
#: rewards calling the unvisited area unsafe, and the hysteresis negatives (``low_factor``) and the
#: boundary placed near the positives (``refine_position=0.3``) push the same way. These settings keep the
#: thesis's mu0 = 1.5 as the only hop, the thesis's bootstrap and the max-margin boundary. They help on
#: trajectories and hurt on uniform points (dense uniform data need the small theta that trajectories do not
#: support), so they are not the defaults (why: experiments/README.md, section "Earlier sessions'
#: measurements, moved out of the docstrings").
TRAJECTORY_SETTINGS = {"hops": 1, "low_factor": None, "refine_position": 0.5}


def _intervals(length: float, dimension: float, rule: str) -> int:
    m = int(math.floor(length / dimension + 1e-9))
    if rule == "thesis":
        return max(1, m - 1)
    return max(1, m)


def _check_int(value: Any, name: str, minimum: int) -> None:
    """An integer (not a bool or a string) of at least ``minimum``, else a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def create_subsets(extents: Sequence[float], dimension: float = 1.0,
                   rule: str = "alg4") -> list[tuple[float, float, float, float]]:
    """CREATESUBSETS (Algorithm 4): the sub-areas ``(xmin, ymin, xmax, ymax)``, x-major order.

    Args:
        extents: ``(xmin, ymin, xmax, ymax)`` (``placement_extents``).
        dimension: desired minimal side of a sub-area (thesis §5.2.2: 1).
        rule: ``"alg4"`` (default, ``l // dimension`` intervals per axis, Algorithm 4 as printed) or
            ``"thesis"`` (``l // dimension - 1``, the reported M = 4 / 16); at least one interval.
    """
    x0, y0, x1, y1 = check_extents(extents)
    dim = check_positive(dimension, "dimension")
    if rule not in SUBAREA_RULES:
        raise ValueError(f"rule must be one of {SUBAREA_RULES}, got {rule!r}")
    nx = _intervals(x1 - x0, dim, rule)
    ny = _intervals(y1 - y0, dim, rule)
    xs = np.linspace(x0, x1, nx + 1)
    ys = np.linspace(y0, y1, ny + 1)
    return [(float(xs[i]), float(ys[j]), float(xs[i + 1]), float(ys[j + 1])) for i in range(nx) for j in range(ny)]


def area_seed(seed: int, index: int) -> int:
    """Seed of sub-area ``index``, derived from the global ``seed`` and the index only."""
    return int(np.random.SeedSequence([int(seed), 5, int(index)]).generate_state(1)[0])


def _area_members(X: np.ndarray, areas: list, extents: tuple) -> list[np.ndarray]:
    """Each point goes to exactly one sub-area (half-open cells, the outer edges closed)."""
    xs = sorted({a[0] for a in areas} | {a[2] for a in areas})
    ys = sorted({a[1] for a in areas} | {a[3] for a in areas})
    ix = np.clip(np.searchsorted(xs, X[:, 0], side="right") - 1, 0, len(xs) - 2)
    iy = np.clip(np.searchsorted(ys, X[:, 1], side="right") - 1, 0, len(ys) - 2)
    cell = {(xs.index(a[0]), ys.index(a[1])): j for j, a in enumerate(areas)}
    owner = np.array([cell[(i, k)] for i, k in zip(ix, iy)], dtype=int) if len(X) else np.zeros(0, int)
    return [np.flatnonzero(owner == j) for j in range(len(areas))]


def select_sample(pool: np.ndarray, size: int, rng: np.random.Generator, how: str = "random") -> np.ndarray:
    """Indices of the training sample ``S`` drawn from ``pool``.

    ``"random"``: a uniform random subset (the thesis). ``"spread"``: greedy farthest-point
    sampling from a random start, which covers the sub-area evenly and so keeps Eq. 4.5's
    ``d`` and the gaps between points small for the same ``|S|`` (beyond the thesis).
    """
    n = len(pool)
    if size >= n:
        return rng.permutation(n)
    if how == "random":
        return rng.choice(n, size=size, replace=False)
    if how != "spread":
        raise ValueError(f"select must be one of {SELECT_MODES}, got {how!r}")
    order = rng.permutation(n)
    P = pool[order]
    chosen = [0]
    dist = np.sum((P - P[0]) ** 2, axis=1)
    for _ in range(size - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.sum((P - P[nxt]) ** 2, axis=1))
    return order[np.asarray(chosen)]


def _learn_area(task: dict) -> dict:
    """Worker: LEARN SUPPORTS ADAPTIVE + VALIDATION on one sub-area (top level, so 'spawn' can pickle it).

    An exception (a solver error, a bad option) is re-raised as a :class:`RuntimeError` naming the
    sub-area, in this process or from a worker; no formula is made up for it.
    """
    try:
        return _learn_one_area(task)
    except Exception as exc:
        raise RuntimeError(f"support learning failed in sub-area {task['index']} {tuple(task['area'])}: "
                           f"{type(exc).__name__}: {exc}") from exc


def _learn_one_area(task: dict) -> dict:
    crash = os.environ.get(_CRASH_ENV)
    if crash is not None and int(crash) == task["index"]:
        os._exit(17)  # simulate a killed worker (tests only)
    t0 = time.monotonic()
    area, S, V = task["area"], task["S"], task["V"]
    hist: list = []
    d = None
    if task.get("theta_data") == "veto" and len(task["adaptive"].get("coverage", ())):
        from .incremental import nn_distance

        d = nn_distance(np.vstack([S, task["adaptive"]["coverage"]]), area)
    with warnings.catch_warnings():  # the caller warned of contradicting negatives once, for all sub-areas
        warnings.simplefilter("ignore", ContradictingNegativesWarning)
        cands = learn_supports_adaptive(S, area, seed=task["seed"], history=hist, d=d, **task["adaptive"])
    f, theta, scores = validate(cands, V, area, n_mc=task["n_mc"], seed=task["seed"] % (2**32),
                                theta=task["validation_theta"])
    ends: dict = {}
    for hop in hist:
        merge_ends(ends, hop.get("ends"))
    out = {"index": task["index"], "seconds": time.monotonic() - t0, "history": hist, "n_candidates": len(cands),
           "scores": scores, "theta": theta, "ends": ends, "work": int(sum(hop.get("work", 0) for hop in hist)),
           # the safety net ended a hop: inside a solve (ends) or between two (the hop's limit)
           "wall_limited": any(hop.get("limit") == "wall" or (hop.get("ends") or {}).get("wall") for hop in hist)}
    out["part"] = None if f is None else f.restricted(area).parts[0].to_dict()
    out["meta"] = None if f is None else {k: v for k, v in f.meta.items() if isinstance(v, (int, float, str, list))}
    return out


#: The sub-area learner's settings beside certain negatives (the cost events), for the book's formula with them and
#: the command's ``--negatives``: the draws kept a box away from each event and, in a sub-area with events, only
#: within 3 theta of one (a hole far from every event is taken for a gap the agent never visited), the robot's
#: margin read as the lower quartile of the events' distances to the clean data, and each clause cut to its
#: negatives' hull grown by a quarter of theta (half without events), as the negatives now reach the hazards'
#: edges (chosen on the tuning layouts, walks and an agent's own data: experiments/README.md, "cost events as
#: certain negatives" and "the same settings on an agent's own data").
NEGATIVE_SETTINGS = {"certain_radius": 1.0, "event_margin": 0.25, "hull_grow": 0.25, "certain_keep": 3.0}


def learn_support_in_subareas(X: Any, extents: Sequence[float], options: SubareaOptions | None = None, *,
                              seed: int = 0, workers: int = 2, negatives: Any = None, progress: bool = True,
                              details: list | None = None, **overrides: Any) -> Formula:
    """Learn the safe region sub-area by sub-area and return the union (§5.2.1, Algorithm 4, Eq. 5.2).

    Each sub-area ``j`` draws its sample ``S_j`` and a disjoint ``V_j`` from its own points, runs LEARN SUPPORTS
    ADAPTIVE (Algorithm 1, with Algorithm 2 in every hop) on ``S_j`` and keeps the candidate that VALIDATION
    (Algorithm 3) scores best on ``V_j``; the formula is ``OR_j (in area_j AND chi_j)``.

    Args:
        X: ``(N, 2)`` positive positions (clean trajectories or uniform safe points) inside ``extents``.
        extents: ``(xmin, ymin, xmax, ymax)``.
        options: the learner's :class:`~clsafe.support.SubareaOptions`; None: the book's defaults
            (``SubareaOptions.thesis()`` is §5.2.2's method).
        seed: global seed; sub-area seeds derive from it and the sub-area index (:func:`area_seed`).
        workers: processes; ``1`` learns in this process. The result does not depend on it.
        negatives: beyond the thesis: ``(M, 2)`` certain negatives (the positions where a test episode paid cost,
            :attr:`~clsafe.trajectories.TrajectoryDataset.negatives`), inside ``extents``. Each sub-area's join
            its bootstrapped negatives (:func:`~clsafe.support.incremental.learn_support`'s ``negatives``; the
            draws keep ``certain_radius`` boxes away from them) and an accepted formula calls at most
            ``alpha_neg`` of them safe. None: the positive-only learner, bit for bit.
        progress: tqdm bar over the sub-areas (and the hops when ``workers == 1``).
        details: if a list is given, one dict per sub-area is appended (seconds, hops, scores,
            ``n_S``, ``n_V`` and, with ``negatives``, ``n_negatives``).
        overrides: single fields of ``options`` (``hops=8``, ``samples_per_area=100``, ...), applied over it, and
            further :class:`~clsafe.support.SupportOptions` fields of every hop's ``learn_support``
            (``certain_radius=1``, ...).

    With the deterministic budget (``rlimit`` or ``mip_nodes``) the same inputs give the same formula on any
    machine with the same package versions, unless the wall-clock safety net ends a solve:
    :class:`SafetyNetWarning` then says so, and ``meta["solve_ends"]`` records which limit ended each
    solve, per sub-area. Why the defaults differ from the thesis where they do (the budget, ``rule``,
    ``select``, ``decompose``, ``thin``, ``coverage``, the sparse-data rules ``mu_min``, ``gap_rule`` and
    ``hull_grow``): experiments/README.md, sections "Earlier sessions' measurements, moved out of the
    docstrings" and "the three sparse-data rules".
    """
    o, learn_kwargs = _subarea_options(options, overrides)
    X = check_points(X, "X", allow_empty=False)
    extents = check_extents(extents)
    check_inside(X, extents)
    _check_int(workers, "workers", 1)
    hops, timeout, on_failure, validation_factor = o.hops, o.timeout, o.on_failure, o.validation_factor
    if negatives is not None:  # checked (and a contradiction warned of) once, here, not in every sub-area
        negatives = check_negatives(negatives, X, extents)
    areas = create_subsets(extents, o.dimension, o.rule)
    members = _area_members(X, areas, extents)
    neg_members = None if negatives is None else _area_members(negatives, areas, extents)
    margin = None
    if o.event_margin is not None:
        if negatives is None:
            raise ValueError("event_margin measures the margin from the cost events: pass negatives= too")
        margin = events_margin(X, negatives, float(o.event_margin))
        learn_kwargs = dict(learn_kwargs, certain_margin=margin)
    spa = o.samples_per_area
    adaptive = dict(mu0=o.mu0, timeout=timeout, mult=o.mult, hops=hops, mu_min=o.mu_min, **o.support_fields(),
                    **learn_kwargs)
    tasks, empty, sizes = [], [], {}
    for j, (area, idx) in enumerate(zip(areas, members)):
        rng = np.random.default_rng(area_seed(seed, j))
        pool = X[idx]
        if len(pool) < 2:
            empty.append(j)
            warnings.warn(f"sub-area {j} {area} holds {len(pool)} point(s): nothing to learn; it counts as "
                          f"{on_failure}", RuntimeWarning, stacklevel=2)
            continue
        n_s = min(spa, len(pool))
        if o.thin == "split" and len(pool) < spa * (1 + validation_factor):
            n_s = max(2, min(n_s, int(len(pool) // (1 + validation_factor))))
            if n_s < spa:
                warnings.warn(f"sub-area {j} {area} holds {len(pool)} points, fewer than samples_per_area={spa} "
                              f"plus validation: S_j gets {n_s}, V_j the other {len(pool) - n_s}",
                              RuntimeWarning, stacklevel=2)
        elif len(pool) < spa:
            warnings.warn(f"sub-area {j} {area} holds {len(pool)} points, fewer than samples_per_area={spa}: "
                          "using all of them, and validating on the same points", RuntimeWarning, stacklevel=2)
        s_idx = select_sample(pool, n_s, rng, o.select)
        rest = np.setdiff1d(np.arange(len(pool)), s_idx)
        n_v = int(round(validation_factor * len(s_idx)))
        if len(rest) == 0:
            v_idx = s_idx
        else:
            if len(rest) < n_v:
                warnings.warn(f"sub-area {j}: only {len(rest)} points left for validation (wanted {n_v})",
                              RuntimeWarning, stacklevel=2)
            v_idx = rest if len(rest) <= n_v else rng.choice(rest, size=n_v, replace=False)
        sizes[j] = (int(len(s_idx)), int(len(v_idx)))
        task_adaptive = dict(adaptive, progress=bool(progress) and int(workers) == 1)
        if o.coverage != "sample":
            veto = np.setdiff1d(np.arange(len(pool)), s_idx if o.coverage == "all" else np.union1d(s_idx, v_idx))
            task_adaptive["coverage"] = pool[veto]
        if neg_members is not None and (len(neg_members[j]) or margin is not None):  # beyond the thesis: the
            task_adaptive["negatives"] = negatives[neg_members[j]]  # cost events of this sub-area (maybe none)
        tasks.append({"index": j, "area": area, "S": pool[s_idx], "V": pool[v_idx], "seed": area_seed(seed, j),
                      "adaptive": task_adaptive, "n_mc": o.n_mc, "theta_data": o.theta_data,
                      "validation_theta": o.validation_theta})

    results: dict[int, dict] = {}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(tasks), desc="sub-areas")
    try:
        if int(workers) == 1 or len(tasks) <= 1:
            for t in tasks:
                results[t["index"]] = _learn_area(t)
                if bar is not None:
                    bar.update(1)
        else:
            results = _run_parallel(tasks, int(workers), bar, budget=hops * timeout)
    finally:
        if bar is not None:
            bar.close()

    parts: list[Part] = []
    failed = []
    for j, area in enumerate(areas):
        r = results.get(j)
        if r is not None and r["part"] is not None:
            parts.append(Part.from_dict(r["part"]))
            continue
        if r is not None:
            failed.append(j)
            warnings.warn(f"sub-area {j} {area}: no formula found in {hops} hops x {timeout:g} s; "
                          f"it counts as {on_failure}", RuntimeWarning, stacklevel=2)
        if on_failure == "safe":
            parts.append(Part(area, np.zeros((0, 3)), ()))
        # "unsafe": leave the sub-area out of the union, so it is False
    if details is not None:
        for j in range(len(areas)):
            r = results.get(j)
            details.append({"index": j, "area": areas[j], "n_points": int(len(members[j])),
                            "n_S": sizes.get(j, (0, 0))[0], "n_V": sizes.get(j, (0, 0))[1],
                            **({} if neg_members is None else {"n_negatives": int(len(neg_members[j]))}),
                            **({} if r is None else {k: r[k] for k in ("seconds", "history", "n_candidates",
                                                                        "scores", "theta", "meta")})})
    solve_ends = {str(j): results[j].get("ends", {}) for j in sorted(results)}
    wall_limited = [int(j) for j in sorted(results) if results[j].get("wall_limited")]
    if wall_limited and (o.rlimit is not None or o.mip_nodes is not None):
        warnings.warn(
            f"the wall-clock safety net (timeout={float(timeout):g} s per hop) ended {len(wall_limited)} "
            f"sub-area(s)' solves before the deterministic budget did (sub-areas {wall_limited[:10]}"
            f"{', ...' if len(wall_limited) > 10 else ''}): this formula depends on the machine's load. "
            f"Raise timeout (or the profile's support_timeout), or lower rlimit / mip_nodes",
            SafetyNetWarning, stacklevel=2)
    meta = {"method": "learn_support_in_subareas", "seed": int(seed), "dimension": float(o.dimension),
            "rule": o.rule, "samples_per_area": spa, "hops": hops, "timeout": timeout, "rlimit": o.rlimit,
            "mip_nodes": o.mip_nodes, "backend": o.backend, "refine": bool(o.refine), "mu_min": o.mu_min,
            "gap_rule": float(o.gap_rule), "hull_grow": None if o.hull_grow is None else float(o.hull_grow),
            "failed_areas": failed, "empty_areas": empty, "extents": list(extents),
            "solve_ends": solve_ends, "solve_ends_total": _sum_ends(solve_ends.values()),
            "wall_limited_areas": wall_limited}
    if negatives is not None:
        meta["n_negatives"] = int(len(negatives))
    if margin is not None:
        meta["event_margin"] = margin
    return Formula(tuple(parts), meta)


def _subarea_options(options: Any, overrides: dict) -> tuple[SubareaOptions, dict]:
    """``options`` with the overrides that are its fields applied, and the rest (``SupportOptions`` fields)."""
    if options is None:
        options = SubareaOptions()
    elif not isinstance(options, SubareaOptions):
        raise TypeError(f"options must be a SubareaOptions (or None for the defaults), got {type(options).__name__}; "
                        f"pass single fields as keywords (dimension=..., samples_per_area=...)")
    own = {k: v for k, v in overrides.items() if k in SubareaOptions.names()}
    rest = {k: v for k, v in overrides.items() if k not in own}
    unknown = sorted(set(rest) - set(SupportOptions.names()))
    if unknown:
        raise TypeError(f"{unknown} are options of neither learn_support_in_subareas (SubareaOptions: "
                        f"{list(SubareaOptions.names())}) nor learn_support (SupportOptions: "
                        f"{list(SupportOptions.names())})")
    return options.replace(**own), rest


def events_margin(X: np.ndarray, negatives: np.ndarray, q: float) -> float:
    """The margin the robot kept from the hazards, read from its cost events: the ``q``-quantile of the events'
    distances to the nearest clean position (0 without events). An event on a hazard's edge lies the margin
    away from the clean data; the deeper ones lie farther, so a low quantile reads the edge."""
    from scipy.spatial import cKDTree

    if len(negatives) == 0:
        return 0.0
    dist, _ = cKDTree(X).query(negatives, k=1)
    return float(np.quantile(dist, q))


class SafetyNetWarning(RuntimeWarning):
    """The wall-clock safety net, not the deterministic budget, ended a solve: the formula depends on the load."""


def _sum_ends(all_ends) -> dict:
    total: dict = {}
    for e in all_ends:
        merge_ends(total, e)
    return dict(sorted(total.items()))


@contextlib.contextmanager
def _without_main_reimport():
    """While worker processes start, hide the main module's file and spec from ``spawn``.

    ``spawn`` re-runs the parent's main module in every child (as ``__mp_main__``) so that
    functions defined there can be unpickled; a plain script that calls the learner at top level,
    without ``if __name__ == "__main__":``, would then call it again in every child, which dies.
    The workers run only :func:`_learn_area` and receive plain data (arrays, numbers, strings),
    so they never need the main module: without a file or spec to point at, the child skips it.
    Both are restored at once, before the first result is read.
    """
    main = sys.modules.get("__main__")
    saved = {}
    if main is not None:
        for attr in ("__file__", "__spec__"):
            if getattr(main, attr, None) is not None:
                saved[attr] = getattr(main, attr)
        for attr in saved:
            setattr(main, attr, None) if attr == "__spec__" else delattr(main, attr)
    try:
        yield
    finally:
        for attr, value in saved.items():
            setattr(main, attr, value)


def _main_is_script() -> bool:
    main = sys.modules.get("__main__")
    return bool(getattr(main, "__file__", None))


def _check_not_bootstrapping() -> None:
    """Refuse to start workers from a spawned child that is still importing the main module: that is
    a script calling the learner without the main-module guard."""
    import multiprocessing as mp

    if getattr(mp.current_process(), "_inheriting", False):
        raise RuntimeError(
            "learn_support_in_subareas was called while a worker process was importing the main script: the "
            "script calls it at top level without 'if __name__ == \"__main__\":', and worker processes started "
            "with 'spawn' re-import the main module. Put the call under that guard, or pass workers=1")


def _run_parallel(tasks: list, workers: int, bar, budget: float) -> dict[int, dict]:
    _check_not_bootstrapping()
    method = "spawn"
    ctx = get_context(method)
    results: dict[int, dict] = {}
    # generous wall limit: every sub-area's hop budget, in waves of `workers`, plus process start-up
    limit = budget * math.ceil(len(tasks) / workers) * 1.5 + 120.0
    ex = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx)
    futs = {}
    try:
        with _without_main_reimport():  # the workers start in submit; they need no main module
            futs = {ex.submit(_learn_area, t): t["index"] for t in tasks}
        for fut in as_completed(futs, timeout=limit):
            j = futs[fut]
            try:
                results[j] = fut.result()
            except BrokenProcessPool:
                hint = ""
                if method == "spawn" and _main_is_script():
                    hint = (" If this runs from a script, the likely cause is that the 'spawn' workers re-import "
                            "the main module: put the call under 'if __name__ == \"__main__\":'.")
                raise RuntimeError(
                    f"a support-learning worker process died (killed or out of memory); sub-area {j} and the "
                    f"{len(tasks) - len(results) - 1} other unfinished sub-areas were lost. Rerun, or use "
                    f"workers=1 to learn in this process.{hint}") from None
            if bar is not None:
                bar.update(1)
    except TimeoutError:
        raise TimeoutError(f"sub-area learning did not finish within {limit:.0f} s; a worker is stuck") from None
    finally:
        for p in list(getattr(ex, "_processes", {}).values()):  # our own workers: stop them if anything failed
            if len(results) < len(tasks) and p.is_alive():
                p.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
    return results
