"""LEARN SUPPORTS ADAPTIVE: the adaptive search over the threshold multiplier mu (thesis Algorithm 1, Eq. 4.7).

Each hop runs LEARN SUPPORT (:func:`clsafe.support.incremental.learn_support`) with its own
time limit. After a hop that found a formula, mu *decreases* (finer boxes, a more
detailed support); after a hop that found none, it *increases* (Eq. 4.7)::

    decrease(mu) = mu / mult             if mu is the smallest multiplier tried so far
                   (mu + M_s) / 2        otherwise, M_s = largest tried multiplier below mu
    increase(mu) = mu * mult             if mu is the largest multiplier tried so far
                   (mu + m_l) / 2        otherwise, m_l = smallest tried multiplier above mu

Defaults: ``mu0 = 1.5`` and ``mult = 2`` (thesis §5.2, "Parameters Setting"); the
thesis's hops and per-hop timeout (8 x 180 s in §5.2.2) live in the ``paper`` profile of
``book.toml`` (``support_hops``, ``support_timeout``); the defaults here (4 hops x 5 s)
are a small budget (see :mod:`clsafe.support.subareas` for the measured one).
"""

from __future__ import annotations

import time
import warnings
from typing import Any, Sequence

import numpy as np

from .formula import Formula, check_extents, check_points
from .incremental import ContradictingNegativesWarning, check_inside, check_negatives, learn_support, nn_distance
from .options import check_mu_min, check_timeout

__all__ = ["learn_supports_adaptive", "next_mu", "hop_seed"]


def next_mu(mu: float, found: bool, history: Sequence[float], mult: float = 2.0) -> float:
    """Eq. 4.7: the multiplier of the next hop given this hop's ``mu``, its outcome and all tried ``mu``."""
    if found:
        smaller = [m for m in history if m < mu]
        return mu / mult if not smaller else (mu + max(smaller)) / 2
    larger = [m for m in history if m > mu]
    return mu * mult if not larger else (mu + min(larger)) / 2


def hop_seed(seed: int, hop: int) -> int:
    """Seed of one hop, derived from the call's seed and the hop index (NumPy SeedSequence)."""
    return int(np.random.SeedSequence([int(seed), 1, int(hop)]).generate_state(1)[0])


def learn_supports_adaptive(X: Any, extents: Sequence[float], mu0: float = 1.5, timeout: float = 5.0,
                            mult: float = 2.0, hops: int = 4, tolerance: Any = 0.2, nb: float = 1.0,
                            backend: str = "z3", seed: int = 0, progress: bool = False,
                            history: list | None = None, d: float | None = None, mu_min: float | None = None,
                            **learn_kwargs) -> list[tuple[Formula, tuple[float, float]]]:
    """LEARN SUPPORTS ADAPTIVE (Algorithm 1): every formula found, each with its theta.

    Args:
        X: ``(N, 2)`` positive positions inside ``extents``.
        extents: ``(xmin, ymin, xmax, ymax)``.
        mu0: first multiplier (thesis 1.5).
        timeout: seconds per hop (thesis 180 in §5.2.2; a hop never runs much longer).
        mult: Eq. 4.7 constant (thesis 2).
        hops: number of iterations N (thesis 8 in §5.2.2).
        tolerance, nb, backend: fields of every hop's :class:`~clsafe.support.SupportOptions`.
        seed: the hop seeds are derived from it (:func:`hop_seed`).
        progress: show a tqdm bar over the hops.
        history: if a list is given, one dict per hop is appended (``mu``, ``found``, ``seconds``, ``stats``).
        d: Eq. 4.5's distance (normalised, :func:`~clsafe.support.incremental.nn_distance`); None
            computes it from ``X`` (the thesis).
        mu_min: beyond the thesis: Eq. 4.7's next multiplier is never below it (a hop at the floor again draws
            new negatives, from its own seed), so the boxes of Eq. 4.6 stay about as large as the spacing of
            ``X``; the first hop keeps ``mu0`` even below it. None: no floor (the thesis).
        learn_kwargs: further keyword arguments of :func:`~clsafe.support.incremental.learn_support`:
            :class:`~clsafe.support.SupportOptions` fields (``refine``, ``polish``, ...), ``options`` (the hops
            set ``mu``, ``timeout``, ``tolerance``, ``nb``, ``backend`` and ``seed`` over it), ``coverage`` or,
            beyond the thesis, ``negatives`` (certain negatives, checked once for every hop).

    Returns:
        ``[(formula, theta), ...]`` in hop order; ``[]`` if no hop found a formula.
    """
    X = check_points(X, "X", allow_empty=False)
    extents = check_extents(extents)
    check_inside(X, extents)
    timeout = check_timeout(timeout)
    if int(hops) < 1:
        raise ValueError(f"hops must be >= 1, got {hops!r}")
    if not mult > 1:
        raise ValueError(f"mult must be > 1 (Eq. 4.7), got {mult!r}")
    if not mu0 > 0:
        raise ValueError(f"mu0 must be > 0, got {mu0!r}")
    mu_min = check_mu_min(mu_min)
    if learn_kwargs.get("negatives") is not None:  # checked (and a contradiction warned of) once, not per hop
        learn_kwargs["negatives"] = check_negatives(learn_kwargs["negatives"], X, extents)
    if d is None:
        d = nn_distance(X, extents)
    elif not (isinstance(d, (int, float, np.floating)) and d > 0):
        raise ValueError(f"d must be None or a positive number (Eq. 4.5's distance), got {d!r}")
    results: list[tuple[Formula, tuple[float, float]]] = []
    tried: list[float] = []
    mu = float(mu0)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(hops), desc="hops", leave=False)
    try:
        for hop in range(int(hops)):
            t0 = time.monotonic()
            st: dict = {}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ContradictingNegativesWarning)
                f = learn_support(X, extents, mu=mu, timeout=timeout, tolerance=tolerance, nb=nb, backend=backend,
                                  seed=hop_seed(seed, hop), d=d, stats=st, **learn_kwargs)
            tried.append(mu)
            if history is not None:
                history.append({"hop": hop, "mu": mu, "found": f is not None, "seconds": time.monotonic() - t0,
                                "status": st.get("status"), "k": st.get("k"), "h": st.get("h"),
                                "levels": st.get("levels"), "work": st.get("work", 0), "ends": st.get("ends", {}),
                                "limit": st.get("limit")})
            if f is not None:
                theta = tuple(float(t) for t in f.meta["theta"])
                f.meta["hop"] = hop
                results.append((f, theta))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(mu=f"{mu:.3g}", found=len(results))
            mu = next_mu(mu, f is not None, tried, mult)
            if mu_min is not None:  # beyond the thesis: the floor
                mu = max(mu, mu_min)
    finally:
        if bar is not None:
            bar.close()
    return results
