"""The identifiability bound of positive-only data: the best any single boundary offset can do in both data
regimes (an idealised upper bound).

Positive-only data leave a hole of radius R + m around a hazard of radius R that the robot kept a margin m from.
This script scores the idealised learner that knows the hazards are disks at the true centres and places every
boundary a fixed distance ``delta`` inside the hole's edge: radius ``R - delta`` on uniform safe points (m = 0)
and ``R + m - delta`` on walks with margin m. For each preset it prints the ``delta`` with the best worst-case
F1 / coverage ceiling over uniform data (200 points per sub-area) and walks with the given margins.

    PYTHONPATH=. python experiments/identifiability_bound.py 0.05,0.15,0.3 [LAYOUT_SEED]
"""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from support_learning import regime_a  # noqa: E402
from walk_data import smooth_walk  # noqa: E402

from clsafe.envs import make_layout  # noqa: E402
from clsafe.envs.layout import Layout  # noqa: E402
from clsafe.support import coverage_ceiling, create_subsets  # noqa: E402
from clsafe.support.scoring import f1_scores  # noqa: E402


def main() -> None:
    margins = tuple(float(v) for v in sys.argv[1].split(","))
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    for preset in ("PointGoal1", "PointGoal2", "PointGoal3"):
        lay = make_layout(preset, seed)
        x0, y0, x1, y1 = lay.extents
        P = np.random.default_rng(0).uniform((x0, y0), (x1, y1), (50_000, 2))
        truth = lay.is_safe(P)
        areas = create_subsets(lay.extents)
        R = lay.hazards_size

        def f1_radius(rad: float) -> float:
            return f1_scores(Layout(lay.hazards, max(1e-3, rad), lay.extents).is_safe(P), truth)["f1"]

        ceil = {"u200": coverage_ceiling(regime_a(lay, areas, 200, 1000 + seed), lay)["f1"]}
        for m in margins:
            ceil[f"walk{m}"] = coverage_ceiling(smooth_walk(lay, 600 * len(areas), m, seed=1000 + seed), lay)["f1"]
        best = None
        for delta in np.linspace(0, 0.3, 31):
            ratios = {"u200": f1_radius(R - delta) / ceil["u200"]}
            ratios.update({f"walk{m}": f1_radius(R + m - delta) / ceil[f"walk{m}"] for m in margins})
            if best is None or min(ratios.values()) > best[0]:
                best = (min(ratios.values()), float(delta), ratios)
        print(json.dumps({"preset": preset, "layout_seed": seed, "R": R,
                          "ceilings": {k: round(v, 3) for k, v in ceil.items()},
                          "best_worst_ratio": round(best[0], 3), "delta": round(best[1], 3),
                          "ratios": {k: round(v, 3) for k, v in best[2].items()}}), flush=True)


if __name__ == "__main__":
    main()
