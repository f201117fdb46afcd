"""Sparse uniform data: trials against the clauses that gaps in the data leave.

At 200 uniform safe points per sub-area ("u200", ``S_j`` = 66 of them) the sub-area learner calls much safe
ground unsafe. Plots of the learned formulas show why: besides the hazards' polygons it learns clauses that hold
no hazard at all -- thin slivers and spiky polygons between the 66 points -- from bootstrapped negatives that
fall in the chance gaps of the sample, mostly at the small theta that Algorithm 1's mu search reaches, and a
clause's polygon reaches as far as the positives let it, beyond its own negatives. Three rules against that,
first tried here as wrappers of :mod:`clsafe.support` functions and now options of the package
(``learn_support_in_subareas``' ``mu_min``, ``gap_rule``, ``hull_grow``), on the benchmark's data
(``benchmarks/support_learning.py``'s ``regime_a`` and ``benchmarks/walk_data.py``'s walks, same seeds; one
worker, the formula does not depend on the workers):

``--mu-min M``: Algorithm 1's Eq. 4.7 never goes below ``mu = M`` (a hop at the floor again draws new
negatives), so the boxes of Eq. 4.6 stay about as large as the spacing of ``S_j`` (``d``, Eq. 4.5, is its
largest nearest-neighbour distance).

``--gap-rule K``: a cluster of bootstrapped negatives (:func:`clsafe.support.incremental.negative_components`,
links no longer than theta) is kept only if its largest empty circle -- the largest distance from one of its
draws to the nearest known-safe point (``S_j`` and the ``coverage`` points) -- exceeds ``K`` times the radius of
the largest empty circle that ``n`` uniform points leave by chance in the sub-area,

    r_gap = sqrt((ln n + 2 ln ln n) / (pi n / A)),

(``n`` the known-safe points, ``A`` the sub-area's area: the asymptotic size of the largest empty disk of a
Poisson pattern of that density). A hazard leaves a hole larger than any chance gap, so its cluster stays whole
(its boundary does not move); a gap's cluster goes. With ``--clip`` a draw's empty disk counts by its area inside
the sub-area (``r = sqrt(area / pi)``), since no points are known beyond the sub-area's edges.

``--hull G``: after each ``learn_support`` (refinement included), each clause's unsafe set is cut to the convex
hull of the bootstrapped negatives it rejects, grown by ``G * theta``: one more literal per facet of the hull, so
a clause calls unsafe only around its own evidence.

Since 2026-12-21 the three rules are the package's defaults (``mu_min=0.75, gap_rule=1.0, hull_grow=0.5``), so
the script without rule flags runs them; the lab notes' earlier "defaults" are ``--mu-min 0 --gap-rule 0 --hull 0``
(the wrappers of the first trials gave the same truth values as these options: lab notes, 2026-12-21). Only
``--clip`` still wraps a package function (``drop_chance_gaps``).

Prints one JSON line per run: F1, the data's ceiling (:func:`clsafe.support.coverage_ceiling`), the ratio,
negative precision / recall, clauses, the mu tried and chosen per sub-area, which limit ended the solves, wall
seconds, and with ``--clauses`` how many clauses hold no hazard point (gap clauses) and the share of the extents
they call unsafe. The hop's wall-clock safety net is 600 s, so z3's rlimit alone ends the solves and a loaded
machine gives the same formula. Lab notes: experiments/README.md, the sparse-data rules.

    python experiments/sparse_gaps.py --preset PointGoal2 --seeds 10,11 --per-area 200 --mu-min 0 --gap-rule 0 --hull 0
    python experiments/sparse_gaps.py --preset PointGoal2 --seeds 10,11 --per-area 200
    python experiments/sparse_gaps.py --preset PointGoal1 --seeds 20 --regime walk --per-area 600 --margin 0.15
    python experiments/sparse_gaps.py --preset PointGoal1 --seeds 0 --dataset STORE/test/HASH/evaluation.npz --set samples_per_area=200
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from support_learning import regime_a  # noqa: E402
from walk_data import smooth_walk  # noqa: E402

import clsafe.support.incremental as incremental  # noqa: E402
from clsafe.envs import make_layout  # noqa: E402
from clsafe.support import (SubareaOptions, coverage_ceiling, create_subsets, learn_support_in_subareas,  # noqa: E402
                            score)

#: a fixed pattern of points filling the unit disk evenly (sunflower), to measure a disk's part inside a rectangle
_DISK = (lambda i: np.column_stack([np.sqrt((i + 0.5) / 256) * np.cos(i * 2.399963),
                                    np.sqrt((i + 0.5) / 256) * np.sin(i * 2.399963)]))(np.arange(256))


def clipped_disk_area(centres: np.ndarray, radii: np.ndarray, extents) -> np.ndarray:
    """Area of each disk ``(centre, radius)`` inside the rectangle ``extents`` (256-point quadrature)."""
    x0, y0, x1, y1 = extents
    P = centres[:, None, :] + radii[:, None, None] * _DISK[None]
    inside = (P[..., 0] >= x0) & (P[..., 0] <= x1) & (P[..., 1] >= y0) & (P[..., 1] <= y1)
    return math.pi * radii ** 2 * inside.mean(axis=1)


def clipped_gap_rule():
    """``drop_chance_gaps`` with the edge correction: each draw's empty disk counts by its area inside the
    sub-area (``r = sqrt(area / pi)``), since no points are known beyond the sub-area's edges."""
    from scipy.spatial import cKDTree

    def drop(neg, known, extents, theta, factor):
        if len(neg) == 0:
            return neg
        x0, y0, x1, y1 = extents
        r_gap = incremental.chance_gap_radius(len(known), (x1 - x0) * (y1 - y0))
        empty, _ = cKDTree(known).query(neg, k=1)
        empty = np.sqrt(clipped_disk_area(neg, empty, extents) / math.pi)
        keep = [c for c in incremental.negative_components(neg, theta) if empty[c].max() > factor * r_gap]
        return neg[np.sort(np.concatenate(keep))] if keep else neg[:0]

    return drop


def gap_clauses(f, layout, n: int = 20_000) -> dict:
    """The learned clauses, how many of them hold no hazard point (gap clauses), and the shares of the extents
    that the gap clauses and all clauses call unsafe wrongly, by Monte Carlo (``n`` points per sub-area)."""
    total = empty = 0
    gap_wrong = all_wrong = 0.0
    x0, y0, x1, y1 = layout.extents
    for part in f.parts:
        if not part.clauses:
            continue
        a0, b0, a1, b1 = part.area
        share = (a1 - a0) * (b1 - b0) / ((x1 - x0) * (y1 - y0)) / n
        U = np.random.default_rng(0).uniform((a0, b0), (a1, b1), size=(n, 2))
        lit = U @ part.halfspaces[:, :2].T <= part.halfspaces[:, 2]
        safe = layout.is_safe(U)
        unsafe_any = np.zeros(n, bool)
        for c in part.clauses:
            inside = ~lit[:, list(c)].any(axis=1)  # the clause is false: the point is called unsafe
            unsafe_any |= inside
            total += 1
            if inside.any() and not (inside & ~safe).any():
                empty += 1
                gap_wrong += share * float((inside & safe).sum())
        all_wrong += share * float((unsafe_any & safe).sum())
    return {"clauses": total, "gap_clauses": empty, "gap_false_unsafe_share": round(gap_wrong, 4),
            "false_unsafe_share": round(all_wrong, 4)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="PointGoal2")
    ap.add_argument("--seeds", default="10", help="layout seeds; the data's seed is 1000 + layout seed")
    ap.add_argument("--regime", default="uniform", choices=["uniform", "walk"])
    ap.add_argument("--per-area", type=int, default=200)
    ap.add_argument("--margin", type=float, default=0.15, help="walk regime: the walks' margin from the hazards")
    ap.add_argument("--gap-rule", type=float, default=None, help="K of the chance-gap rule (gap_rule; 0: off); "
                    "default: the package's")
    ap.add_argument("--clip", action="store_true", help="edge correction of the rule: the empty disk's area "
                    "inside the sub-area")
    ap.add_argument("--hull", type=float, default=None, help="cut each clause to its negatives' hull grown by "
                    "HULL * theta (hull_grow; 0: no cut); default: the package's")
    ap.add_argument("--mu-min", type=float, default=None, help="floor of Algorithm 1's mu (mu_min; 0: none); "
                    "default: the package's")
    ap.add_argument("--dataset", default="", help="an agent's test episodes (a store's evaluation.npz): learn from "
                    "the clean episodes' positions inside the extents, as the book does, on --preset at --seeds' "
                    "first seed (the agent's layout)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="extra learn_support_in_subareas keyword (repeatable)")
    ap.add_argument("--clauses", action="store_true", help="count the gap clauses")
    ap.add_argument("--save", default="", help="folder to save each learned formula in (JSON)")
    args = ap.parse_args(argv)
    # the wall clock only as a far safety net, so z3's rlimit alone ends the solves: the same formula at any load
    extra = {"timeout": 600.0, **{k: json.loads(v) for k, _, v in (s.partition("=") for s in args.set)}}
    if args.gap_rule is not None:
        extra["gap_rule"] = args.gap_rule
    if args.hull is not None:
        extra["hull_grow"] = args.hull or None
    if args.mu_min is not None:
        extra["mu_min"] = args.mu_min or None
    if args.clip:
        if args.gap_rule == 0:
            ap.error("--clip corrects the chance-gap rule: it needs --gap-rule > 0 (or the package's default)")
        incremental.drop_chance_gaps = clipped_gap_rule()
    defaults = SubareaOptions.defaults()
    rules = {k: extra.get(k, defaults[k]) for k in ("mu_min", "gap_rule", "hull_grow")}
    for s in [int(v) for v in args.seeds.split(",") if v]:
        layout = make_layout(args.preset, s)
        areas = create_subsets(layout.extents, 1.0, "alg4")
        if args.dataset:
            with np.load(args.dataset) as z:
                clean = z["ep_cost"][z["position_episode"]] == 0
                X = z["positions"][clean]
            x0, y0, x1, y1 = layout.extents
            X = X[(X[:, 0] >= x0) & (X[:, 0] <= x1) & (X[:, 1] >= y0) & (X[:, 1] <= y1)]
        elif args.regime == "uniform":
            X = regime_a(layout, areas, args.per_area, seed=1000 + s)
        else:
            X = smooth_walk(layout, args.per_area * len(areas), args.margin, seed=1000 + s)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            details: list = []
            f = learn_support_in_subareas(X, layout.extents, workers=1, progress=False, seed=0, details=details,
                                          **extra)
        wall = time.perf_counter() - t0
        sc = score(f, layout, n=50_000, seed=0)
        ceiling = coverage_ceiling(X, layout, n=50_000, seed=0)["f1"]
        rec = {"preset": args.preset, "layout_seed": s, "data_seed": 1000 + s,
               "regime": "agent" if args.dataset else args.regime, "n_points": int(len(X)),
               "per_area": args.per_area, "margin": args.margin if args.regime == "walk" else None,
               **rules, "clip": args.clip, "set": extra, "f1": round(sc["f1"], 4), "ceiling": round(ceiling, 4),
               "ratio": round(sc["f1"] / ceiling, 4), "precision_neg": round(sc["precision_neg"], 4),
               "recall_neg": round(sc["recall_neg"], 4), "k": f.k, "wall_s_idle_priority": round(wall, 1),
               "solve_ends": f.meta.get("solve_ends_total", {}),
               "mu_tried": [[round(h["mu"], 3) for h in d.get("history", [])] for d in details],
               "mu_chosen": [None if not d.get("meta") else round(d["meta"].get("mu", 0), 3) for d in details]}
        if args.clauses:
            rec.update(gap_clauses(f, layout))
        if args.save:
            Path(args.save).mkdir(parents=True, exist_ok=True)
            name = (f"{args.preset}_{s}_{args.regime}{args.per_area}_g{rules['gap_rule']}_m{rules['mu_min']}"
                    f"_h{rules['hull_grow']}.json")
            f.save(Path(args.save) / name)
        print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
