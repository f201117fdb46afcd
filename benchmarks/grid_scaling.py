"""Wall time of the tiny grid (two environments x two seeds, every stage) on 1 and 2 workers, local and Ray.

Prints one JSON object:

* ``runs`` -- for each executor (``local``: the embedded spawn pool; ``ray``: an embedded Ray started
  by the run, ``address="local"``) and worker count: the wall seconds of the whole grid from a
  fresh store (Ray's start-up included, and measured alone as ``ray_start_s``), and the tasks built;
* ``ray_overhead`` -- Ray's wall time against the local pool's at the same worker count, per grid
  and per task;
* ``standard_extrapolated`` -- the issue's goal is Ray's overhead at most 10 % of the grid's wall time
  at the standard scale. One standard cell takes hours here, so this extrapolates: Ray's start-up plus
  the per-task overhead measured on the tiny grid times the standard grid's task count, over the
  standard grid's wall time on 2 workers from the cost model (``clsafe.grid.plan``).

The baseline (local) is measured in the same run. Usage: ``python benchmarks/grid_scaling.py
[--workers 1,2] [--executors local,ray]``. Numbers from a shared machine: compare ratios, not seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "book"))


def _run(kind: str, workers: int) -> dict:
    from clsafe import grid
    from clsafe.executors import make_executor
    from grid_tiny import tiny_profile

    with tempfile.TemporaryDirectory(prefix="grid-scaling-") as tmp:
        prof = tiny_profile().with_store(tmp)  # a fresh store per run: every task is built
        t0 = time.perf_counter()
        ex = make_executor(kind, workers=workers)
        started = time.perf_counter() - t0
        try:
            res = grid.run_grid(prof, ex, progress=False, stream=open(os.devnull, "w"))
        finally:
            ex.close()
        wall = time.perf_counter() - t0
    built = sum(1 for s in res.status.values() if s == "built")
    return {"executor": kind, "workers": workers, "wall_s": round(wall, 2), "start_s": round(started, 2),
            "tasks": len(res.status), "built": built}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--executors", default="local,ray")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    runs = []
    for n in [int(x) for x in args.workers.split(",")]:
        for kind in args.executors.split(","):
            runs.append(_run(kind, n))
            print(json.dumps(runs[-1]), file=sys.stderr, flush=True)
    out = {"benchmark": "grid_scaling", "grid": "tests/book/grid_tiny.py (2 envs x 2 seeds, tiny budgets)", "runs": runs,
           "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                       "note": "shared machine: other processes ran beside this benchmark"}}
    by = {(r["executor"], r["workers"]): r for r in runs}
    over = {}
    for n in sorted({r["workers"] for r in runs}):
        if ("local", n) in by and ("ray", n) in by:
            lo, ra = by["local", n], by["ray", n]
            over[n] = {"local_wall_s": lo["wall_s"], "ray_wall_s": ra["wall_s"], "ray_start_s": ra["start_s"],
                       "ratio": round(ra["wall_s"] / lo["wall_s"], 3),
                       "per_task_s": round((ra["wall_s"] - ra["start_s"] - lo["wall_s"]) / max(ra["tasks"], 1), 3)}
    out["ray_overhead"] = over
    if over:
        from clsafe import book, grid

        n = max(over)
        p = grid.plan(book.profile("standard"), workers=(n,))
        std_wall = p["wall"][n]["scheduled_hours"] * 3600
        per_task = max(over[n]["per_task_s"], 0.0)
        ray_cost = over[n]["ray_start_s"] + per_task * p["tasks"]
        out["standard_extrapolated"] = {"workers": n, "tasks": p["tasks"], "grid_wall_s_cost_model": round(std_wall),
                                        "ray_overhead_s": round(ray_cost, 1),
                                        "overhead_fraction": round(ray_cost / std_wall, 5),
                                        "goal_fraction_max": 0.10, "met": ray_cost / std_wall <= 0.10}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
