"""Where the formula learned with the cost events loses its negative recall: per hazard and per ring of its radius.

Same data as ``experiments/cost_events.py`` (smooth clean walks keeping margin 0.15, cost events from walks that
enter the hazards down to 0.1). For one variant (and optional JSON overrides of its options) it prints the macro F1,
then for every hazard the share of its area called unsafe, the cost events inside it, and that share in four rings
from the centre to the edge (0-25 %, ..., 75-100 % of the radius).

    PYTHONPATH=. python experiments/cost_events_rings.py PointGoal1 10 margin25_hg025 ['{"hull_grow": 0.5}'] [--agent]

``--agent``: the book's first agent's test episodes on the layout instead of the walks, learned with the standard
profile's knobs (``experiments/cost_events_agent_layouts.py``, its cached episodes).

Tune on layouts 10 and 11 only (20 and 21 are held out).
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from cost_events import VARIANTS, cost_events  # noqa: E402
from walk_data import smooth_walk  # noqa: E402

from clsafe.envs import make_layout  # noqa: E402
from clsafe.support import create_subsets, learn_support_in_subareas, score  # noqa: E402


def rings(formula, layout, events, n: int = 4000, seed: int = 0) -> list[dict]:
    """Per hazard: the share of its area ``formula`` calls unsafe, overall and per quarter of the radius."""
    R, rng, out = layout.hazards_size, np.random.default_rng(seed), []
    x0, y0, x1, y1 = layout.extents
    for h in layout.hazards:
        r, a = R * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
        P = h + np.c_[r * np.cos(a), r * np.sin(a)]
        P = P[(P[:, 0] >= x0) & (P[:, 0] <= x1) & (P[:, 1] >= y0) & (P[:, 1] <= y1)]
        unsafe, d = ~formula(P), np.linalg.norm(P - h, axis=1) / R
        out.append({"recall": round(float(unsafe.mean()), 3),
                    "events": int(np.sum(np.linalg.norm(events - h, axis=1) < R)),
                    "by_ring": [round(float(unsafe[(d >= lo) & (d < lo + 0.25)].mean()), 2) for lo in (0, .25, .5, .75)]})
    return out


def main() -> None:
    args = [a for a in sys.argv[1:] if a != "--agent"]
    agent = "--agent" in sys.argv[1:]
    preset, seed, variant = args[0], int(args[1]), args[2]
    extra = json.loads(args[3]) if len(args) > 3 else {}
    lay = make_layout(preset, seed)
    knobs = {}
    if agent:
        from cost_events_agent_layouts import agent_data, standard_knobs

        X, N = agent_data(preset, seed)
        knobs = dict(standard_knobs(), seed=seed)
    else:
        X = smooth_walk(lay, 600 * len(create_subsets(lay.extents)), 0.15, seed=1000 + seed)
        N = cost_events(lay, int(0.5 * len(X)), 0.1, seed=2000 + seed)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        f = learn_support_in_subareas(X, lay.extents, workers=2, progress=False, negatives=N,
                                      **{**knobs, **VARIANTS[variant], **extra})
    sc = score(f, lay)
    print(json.dumps({"preset": preset, "layout_seed": seed, "variant": variant, "overrides": extra,
                      **({"data": "book agent"} if agent else {}),
                      "f1": round(sc["f1"], 4), "precision_neg": round(sc["precision_neg"], 3),
                      "recall_neg": round(sc["recall_neg"], 3), "seconds": round(time.perf_counter() - t0, 1),
                      "hazard_radius": lay.hazards_size, "event_margin": f.meta.get("event_margin"),
                      "hazards": rings(f, lay, N)}))


if __name__ == "__main__":
    main()
