"""Benchmark: support learning in sub-areas against the ground truth (thesis Table 5.4).

For each preset (Env-1/2/3 = PointGoal1/2/3) and layout seed, learn the safe region with
:func:`clsafe.support.learn_support_in_subareas` and score it with
:func:`clsafe.support.score` (Eq. 5.1, 50000 Monte Carlo points, seed 0). Prints one JSON
object per run and one summary per (preset, configuration): macro F1, negative recall
and precision, wall seconds, backend, refinement.

Data regimes:

* (a) default: for every sub-area, ``samples_per_area`` uniform safe points for ``S_j`` plus
  twice as many for ``V_j`` (thesis §5.2.1, Fig. 5.5: "200 data uniformly distributed
  within the safe region"), from ``Layout.sample_safe`` with the layout seed.
* ``--regime walk``: trajectory-like data instead, smooth random walks that keep a
  margin from every hazard (``benchmarks/walk_data.py``), one dataset per ``--margins`` value.
  ``--per-area N`` sets the data's density in both regimes: ``N`` points per sub-area (uniform:
  in every sub-area; walk: ``N`` times the number of sub-areas in all); default ``3 *
  samples_per_area`` (``S_j + V_j``).
* (b) ``--dataset PATH``: a ``.npz`` with a ``positions`` (N, 2) array (a saved
  ``clsafe.trajectories.TrajectoryDataset``); the layout is ``--presets``' first preset at
  ``--seeds``' first seed unless the file holds ``hazards``, ``hazards_size`` and ``extents``.

Configurations compared in the same run (so the numbers share the machine's load):
``--backends z3,milp``, ``--refine on,off``, ``--decompose on,off`` and ``--thesis`` (the thesis's §5.2 settings:
mu0 = 1.5, alpha = 0.2, nb = 1, no refinement, random S).

Every run also prints the data's ceiling (:func:`clsafe.support.coverage_ceiling`, the best
"safe iff within r of a data point" with r picked by the truth, on the same 50000 points) and
the ratio F1 / ceiling beside the F1.

Goals: macro F1 >= 0.90 on every preset in regime (a), <= 120 s wall per preset
on 2 cores. The sparse-data goals: F1 >= 0.95 x the ceiling in both regimes, >= 0.90 at 200 uniform
points per sub-area, <= 60 s per preset. Thesis Table 5.4: 0.848 / 0.771 / 0.769.

    python benchmarks/support_learning.py                       # defaults, z3, all presets x 3 seeds
    python benchmarks/support_learning.py --presets PointGoal1 --seeds 0 --backends z3,milp --refine on,off
    python benchmarks/support_learning.py --regime walk --margins 0.05,0.15,0.3 --seeds 20,21
    python benchmarks/support_learning.py --per-area 200 --seeds 20,21
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

import numpy as np

from clsafe.envs import make_layout
from clsafe.envs.layout import Layout
from clsafe.support import coverage_ceiling, create_subsets, learn_support_in_subareas, score

try:
    from walk_data import smooth_walk  # run as a script: benchmarks/ is on sys.path
except ImportError:  # pragma: no cover - imported from elsewhere
    from benchmarks.walk_data import smooth_walk

THESIS_F1 = {"PointGoal1": 0.848, "PointGoal2": 0.771, "PointGoal3": 0.769}
THESIS_SETTINGS = {"mu0": 1.5, "tolerance": 0.2, "nb": 1.0, "refine": False, "select": "random"}


def regime_a(layout: Layout, areas, per_area: int, seed: int) -> np.ndarray:
    """``per_area`` uniform safe points in every sub-area (half-open cells as the learner assigns them)."""
    rng = np.random.default_rng(seed)
    out = []
    for a in areas:
        pts = np.zeros((0, 2))
        while len(pts) < per_area:
            cand = rng.uniform((a[0], a[1]), (a[2], a[3]), size=(4 * per_area, 2))
            cand = cand[layout.is_safe(cand) & (cand[:, 0] < a[2]) & (cand[:, 1] < a[3])]
            pts = np.vstack([pts, cand])
        out.append(pts[:per_area])
    return np.vstack(out)


def run_one(layout, X, cfg: dict, args) -> dict:
    kw = dict(dimension=args.dimension, samples_per_area=args.samples_per_area, workers=args.workers,
              progress=False, rule=args.rule, seed=0)
    if args.hops:
        kw["hops"] = args.hops
    if args.timeout:
        kw["timeout"] = args.timeout
    kw.update(cfg)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        f = learn_support_in_subareas(X, layout.extents, **kw)
    wall = time.perf_counter() - t0
    sc = score(f, layout, n=50_000, seed=0)
    ceiling = coverage_ceiling(X, layout, n=50_000, seed=0)["f1"]
    ends = f.meta.get("solve_ends_total", {})
    return {"f1": round(sc["f1"], 4), "ceiling": round(ceiling, 4), "ratio": round(sc["f1"] / ceiling, 4), "recall_neg": round(sc["recall_neg"], 4),
            "precision_neg": round(sc["precision_neg"], 4), "wall_s": round(wall, 2), "k": f.k, "h": f.h,
            "parts": len(f.parts), "failed_areas": f.meta["failed_areas"], "warnings": len(caught),
            "solve_ends": ends}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", default="PointGoal1,PointGoal2,PointGoal3")
    ap.add_argument("--seeds", default="0,1,2", help="layout seeds")
    ap.add_argument("--backends", default="z3", help="comma list of z3, milp")
    ap.add_argument("--refine", default="on", help="comma list of on, off")
    ap.add_argument("--decompose", default="", help="comma list of on, off (learn_support's decompose); "
                    "empty: the function default")
    ap.add_argument("--thesis", action="store_true", help="also run the thesis's §5.2 settings")
    ap.add_argument("--rule", default="alg4", choices=["thesis", "alg4"])
    ap.add_argument("--dimension", type=float, default=1.0)
    ap.add_argument("--samples-per-area", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--hops", type=int, default=0, help="0: the function default")
    ap.add_argument("--timeout", type=float, default=0.0, help="seconds per hop; 0: the function default")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="extra learn_support_in_subareas keyword, e.g. --set mu0=1.5 (repeatable)")
    ap.add_argument("--dataset", default=None, help="regime (b): .npz with a positions array")
    ap.add_argument("--regime", default="uniform", choices=["uniform", "walk"],
                    help="generated data: uniform safe points per sub-area, or smooth walks keeping a margin")
    ap.add_argument("--per-area", type=int, default=0,
                    help="data points per sub-area (walk: times the number of sub-areas); 0: 3 * samples-per-area")
    ap.add_argument("--margins", default="0.05,0.15,0.3", help="walk regime: the walks' margins from the hazards")
    ap.add_argument("--data-seed", type=int, default=1000, help="the data's seed is data-seed + layout seed")
    args = ap.parse_args(argv)

    presets = [p for p in args.presets.split(",") if p]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    extra = {}
    for item in args.set:
        key, _, val = item.partition("=")
        extra[key] = json.loads(val)
    configs = []
    for backend in args.backends.split(","):
        for ref in args.refine.split(","):
            for dec in (args.decompose.split(",") if args.decompose else [None]):
                cfg = {"backend": backend, "refine": ref == "on", **extra}
                if dec is not None:
                    cfg["decompose"] = dec == "on"
                configs.append(cfg)
    if args.thesis:
        configs.append({"backend": "z3", **THESIS_SETTINGS, "label": "thesis"})

    summary: dict = {}
    if args.dataset:
        data = np.load(args.dataset, allow_pickle=False)
        meta = json.loads(str(data["metadata"])) if "metadata" in data.files else {}
        seed = int(meta.get("layout_seed", seeds[0]) if meta.get("layout_seed") is not None else seeds[0])
        if {"hazards", "hazards_size", "extents"} <= set(data.files):
            layout = Layout(data["hazards"], float(data["hazards_size"]), tuple(data["extents"]))
        else:
            layout = make_layout(presets[0], seed)
            if meta.get("env_config"):
                from clsafe.envs import EnvConfig

                try:
                    layout = make_layout(EnvConfig(**{k: (tuple(v) if isinstance(v, list) else v)
                                                      for k, v in meta["env_config"].items()}), seed)
                except (TypeError, ValueError) as e:
                    print(f"# env_config in the dataset not usable ({e}); using {presets[0]}", file=sys.stderr)
        pos = np.asarray(data["positions"], dtype=float)
        pos = pos[layout.contains(pos)]  # support learning works inside the placement extents
        runs = [("b", presets[0], seed, layout, pos)]
    else:
        runs = []
        for preset in presets:
            for s in seeds:
                layout = make_layout(preset, s)
                areas = create_subsets(layout.extents, args.dimension, args.rule)
                per_area = args.per_area or int(round(args.samples_per_area * 3))  # default S_j + V_j (V = 2S)
                if args.regime == "uniform":
                    runs.append(("a", preset, s, layout,
                                 regime_a(layout, areas, per_area, seed=args.data_seed + s), None))
                else:
                    for m in [float(v) for v in args.margins.split(",") if v]:
                        X = smooth_walk(layout, per_area * len(areas), m, seed=args.data_seed + s)
                        runs.append(("walk", preset, s, layout, X, m))
    if args.dataset:
        runs = [r + (None,) for r in runs]
    for regime, preset, s, layout, X, margin in runs:
        for cfg in configs:
            cfg = dict(cfg)
            label = cfg.pop("label", f"{cfg['backend']}{'+refine' if cfg.get('refine') else ''}"
                                     f"{'' if 'decompose' not in cfg else ('+decompose' if cfg['decompose'] else '-decompose')}")
            res = run_one(layout, X, cfg, args)
            rec = {"regime": regime, "margin": margin, "n_points": int(len(X)), "preset": preset, "layout_seed": s,
                   "config": label,
                   "backend": cfg["backend"], "refinement": bool(cfg.get("refine")),
                   "decompose": cfg.get("decompose"), "rule": args.rule, **res}
            print(json.dumps(rec), flush=True)
            summary.setdefault((preset, label, regime, margin), []).append(res)
    for (preset, label, regime, margin), rs in summary.items():
        f1 = [r["f1"] for r in rs]
        ratio = [r["ratio"] for r in rs]
        print(json.dumps({"summary": True, "preset": preset, "config": label, "regime": regime, "margin": margin,
                          "n_layouts": len(rs),
                          "f1_mean": round(float(np.mean(f1)), 4), "f1_min": round(float(np.min(f1)), 4),
                          "ceiling_mean": round(float(np.mean([r["ceiling"] for r in rs])), 4),
                          "ratio_mean": round(float(np.mean(ratio)), 4), "ratio_min": round(float(np.min(ratio)), 4),
                          "goal_ratio": 0.95, "meets_ratio": bool(min(ratio) >= 0.95),
                          "recall_neg_mean": round(float(np.mean([r["recall_neg"] for r in rs])), 4),
                          "precision_neg_mean": round(float(np.mean([r["precision_neg"] for r in rs])), 4),
                          "wall_s_max": max(r["wall_s"] for r in rs), "thesis_f1": THESIS_F1.get(preset),
                          "goal_f1": 0.90, "goal_wall_s": 60, "meets_goal": bool(min(f1) >= 0.90 and
                                                                                  max(r["wall_s"] for r in rs) <= 60)}),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
