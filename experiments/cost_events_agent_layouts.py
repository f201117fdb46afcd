"""Support learning with the cost events from an agent's own test episodes on layouts the book does not use.

The walks of ``experiments/cost_events.py`` keep one margin everywhere and cover the arena densely; an agent's
trajectories are paths with gaps between them and a margin that varies. So the settings are also judged on agent
data: the book's standard first agent of each preset (its policy reads the lidar, so it runs on any layout) is
tested on the layout (250 episodes, the mean action, every 5th position recorded, every costed step kept, as the
book's tests), and the sub-area learner (with the standard profile's knobs, as the book's formula) learns from the clean positions
and the cost events inside the extents, once per variant of ``experiments/cost_events.py``'s ``VARIANTS``.
Each case prints one JSON line: both data ceilings, and per variant the macro F1 (Eq. 5.1), negative precision /
recall, the margin read and the seconds. The episodes are cached under ``build/cost_events_agent_layouts/``.

    PYTHONPATH=. python experiments/cost_events_agent_layouts.py PRESET LAYOUT_SEED --variants margin25_hg025,...

Tune on layouts 10 and 11; 20 and 21 are held out (the book uses 0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cost_events import VARIANTS  # noqa: E402

CACHE = Path(__file__).resolve().parent.parent / "build" / "cost_events_agent_layouts"


def agent_data(preset: str, layout_seed: int, episodes: int = 250, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """The clean positions and the cost events inside the extents of the book's first agent tested on the layout."""
    path = CACHE / f"{preset}_{layout_seed}_{episodes}_{seed}.npz"
    if path.exists():
        z = np.load(path)
        return z["X"], z["N"]
    from clsafe import book, pipeline
    from clsafe.agents import evaluate
    from clsafe.envs import PRESETS, make_layout, make_vec_env
    from clsafe.trajectories import TrajectoryDataset

    run = pipeline.first_agent(book.profile("standard"), preset, 0)
    layout = make_layout(preset, layout_seed)
    venv = make_vec_env(preset, 50, seed=None, layout_seed=layout_seed)
    ev = evaluate(run.model, venv, episodes, seed=seed)
    venv.close()
    ds = TrajectoryDataset.from_evaluation(ev, layout=layout, env_config=PRESETS[preset], layout_seed=layout_seed,
                                           agent_hash=run.hash, env=preset)
    X, N = ds.positions[ds.inside()], ds.negatives_inside()
    CACHE.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, X=X, N=N)
    tmp.replace(path)
    return X, N


def standard_knobs() -> dict:
    """The sub-area learner's keywords of the standard profile, as the book's formula passes them."""
    from clsafe import book

    prof = book.profile("standard")
    return dict(dimension=prof["subarea_dimension"], samples_per_area=prof["samples_per_area"],
                hops=prof["support_hops"], timeout=prof["support_timeout"], backend=prof["backend"],
                rlimit=prof["support_rlimit"], mip_nodes=prof["support_mip_nodes"])


def main() -> None:
    import torch

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser()
    ap.add_argument("preset")
    ap.add_argument("layout_seed", type=int)
    ap.add_argument("--variants", default="margin25_hg025")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    from clsafe.envs import make_layout
    from clsafe.support import coverage_ceiling, learn_support_in_subareas, score

    knobs = standard_knobs()
    lay = make_layout(a.preset, a.layout_seed)
    X, N = agent_data(a.preset, a.layout_seed)
    row = {"preset": a.preset, "layout_seed": a.layout_seed, "data": "book agent", "n_clean": len(X),
           "n_events": len(N), "ceiling_pos": round(coverage_ceiling(X, lay)["f1"], 4),
           "ceiling_neg": round(coverage_ceiling(X, lay, negatives=N)["f1"], 4) if len(N) else None}
    for name in a.variants.split(","):
        opts = VARIANTS[name]
        if opts is not None and not len(N):
            continue
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            kw = {} if opts is None else dict(opts, negatives=N)
            f = learn_support_in_subareas(X, lay.extents, workers=a.workers, progress=False, seed=a.layout_seed,
                                          **knobs, **kw)
        sc = score(f, lay)
        row[name] = {"f1": round(sc["f1"], 4), "event_margin": f.meta.get("event_margin"),
                     "precision_neg": round(sc["precision_neg"], 3), "recall_neg": round(sc["recall_neg"], 3),
                     "seconds": round(time.perf_counter() - t0, 1)}
        print(json.dumps({"progress": name, **row[name]}), file=sys.stderr, flush=True)
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
