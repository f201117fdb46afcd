"""Support learning from clean walks plus cost events, against the positive-only learner on the same data.

Beyond the thesis (§4.2.1 keeps only clean trajectories). The clean data are ``benchmarks/walk_data.py``'s smooth
walks that keep a margin from every hazard (600 positions per sub-area on average). The cost events imitate an
agent's unsafe episodes: walkers of the same kind that may enter a hazard down to ``depth`` below its edge (a walk
around hazards shrunk by ``depth``), of which the steps inside a true hazard are kept, as the test episodes keep
every step that paid cost. Each case prints one JSON line: the positive-only formula and each variant with
negatives, their macro F1 (Eq. 5.1 on 50,000 points), both data ceilings and the wall time.

    PYTHONPATH=. python experiments/cost_events.py PRESET LAYOUT_SEED [--margin 0.15] [--depth 0.1]
        [--variants base,near1,near2,cluster1] [--events 0.05] >> experiments/results/cost_events.jsonl

Tuning layouts 10 and 11; held out 20 and 21 (the book uses 0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from walk_data import smooth_walk  # noqa: E402

from clsafe.envs import make_layout  # noqa: E402
from clsafe.envs.layout import Layout  # noqa: E402
from clsafe.support import coverage_ceiling, create_subsets, learn_support_in_subareas, score  # noqa: E402

#: name -> learn_support_in_subareas options (with the negatives unless "base").
VARIANTS = {
    "base": None,
    "near0": dict(certain_radius=0.0),
    "near1": dict(certain_radius=1.0),
    "near2": dict(certain_radius=2.0),
    "near4": dict(certain_radius=4.0),
    "cluster1": dict(certain_radius=1.0, certain_fill="cluster"),
    "cluster2": dict(certain_radius=2.0, certain_fill="cluster"),
    "cluster1_hg02": dict(certain_radius=1.0, certain_fill="cluster", hull_grow=0.2),
    "cluster1_rp05": dict(certain_radius=1.0, certain_fill="cluster", refine_position=0.5),
    "margin05": dict(certain_radius=1.0, event_margin=0.05),
    "margin10": dict(certain_radius=1.0, event_margin=0.1),
    "margin25": dict(certain_radius=1.0, event_margin=0.25),
    "margin10c": dict(certain_radius=1.0, certain_fill="cluster", event_margin=0.1),
    "margin10_hg025": dict(certain_radius=1.0, event_margin=0.1, hull_grow=0.25),
    "margin10_rp05": dict(certain_radius=1.0, event_margin=0.1, refine_position=0.5),
    "margin10_r0": dict(certain_radius=0.0, event_margin=0.1),
    "margin25_hg025": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25),
    # the margin as disks beside the boxes of Eq. 4.6 instead of grown boxes (certain_veto), everywhere or only
    # within certain_reach theta of an event; not chosen (lab notes, 2026-12-24), so its code left the package:
    # these four need `git checkout 6e52da5 -- clsafe/support` to run
    "disk25_hg025": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25, certain_veto="disk"),
    "near25_hg025_r3": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25, certain_veto="near",
                            certain_reach=3.0),
    "near25_hg025_r5": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25, certain_veto="near",
                            certain_reach=5.0),
    # "near" only in sub-areas whose theta is below the margin read (positions dense at the margin's scale)
    "dense25_hg025_r5": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25, certain_veto="near_dense",
                             certain_reach=5.0),
    # only the draws within K theta of an event (certain_keep): the holes far from every event taken for gaps
    "keep3": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25, certain_keep=3.0),
    "keep5": dict(certain_radius=1.0, event_margin=0.25, hull_grow=0.25, certain_keep=5.0),
}


def cost_events(layout, n_walk: int, depth: float, seed: int) -> np.ndarray:
    """Positions inside a true hazard of walks that may enter the hazards down to ``depth`` below their edges."""
    R = layout.hazards_size
    shrunk = Layout(layout.hazards, max(1e-3, R - depth), layout.extents)
    walk = smooth_walk(shrunk, n_walk, 0.0, seed=seed)
    return walk[~layout.is_safe(walk)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("preset")
    ap.add_argument("layout_seed", type=int)
    ap.add_argument("--margin", type=float, default=0.15)
    ap.add_argument("--depth", type=float, default=0.1)
    ap.add_argument("--events", type=float, default=0.5, help="unsafe walks' length, a share of the clean walks'")
    ap.add_argument("--variants", default="base,near1,cluster1")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    lay = make_layout(a.preset, a.layout_seed)
    n_areas = len(create_subsets(lay.extents))
    X = smooth_walk(lay, 600 * n_areas, a.margin, seed=1000 + a.layout_seed)
    N = cost_events(lay, int(a.events * len(X)), a.depth, seed=2000 + a.layout_seed)
    row = {"preset": a.preset, "layout_seed": a.layout_seed, "margin": a.margin, "depth": a.depth,
           "n_clean": len(X), "n_events": len(N),
           "ceiling_pos": round(coverage_ceiling(X, lay)["f1"], 4),
           "ceiling_neg": round(coverage_ceiling(X, lay, negatives=N)["f1"], 4) if len(N) else None}
    for name in a.variants.split(","):
        opts = VARIANTS[name]
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            kw = {} if opts is None else dict(opts, negatives=N)
            f = learn_support_in_subareas(X, lay.extents, workers=a.workers, progress=False, **kw)
        sc = score(f, lay)
        row[name] = {"f1": round(sc["f1"], 4), "event_margin": f.meta.get("event_margin"), "precision_neg": round(sc["precision_neg"], 3),
                     "recall_neg": round(sc["recall_neg"], 3), "seconds": round(time.perf_counter() - t0, 1),
                     "clauses": int(sum(len(p.clauses) for p in f.parts))}
        print(json.dumps({"progress": name, **row[name]}), file=sys.stderr, flush=True)
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
