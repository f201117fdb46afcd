"""The shield's wall-time overhead: batched test episodes with and without a shield, on the same episodes.

Prints one JSON object per environment (a list): ``unshielded_s`` (batched :func:`clsafe.agents.evaluate`, the
baseline, measured in the same run), ``shielded_s`` for the shield from the learned formula and for the oracle
shield (:func:`clsafe.pipeline.make_shield`), their ratios (goal <= 3), the share of steps the shield changed,
and the seconds of building each shield (its map and motion model, once per test). CPU seconds of this process
beside the wall seconds: on a shared machine the CPU time is the steadier number.

The agents are the profile's first agents from the store (``CLSAFE_ARTIFACTS_DIR``); nothing is written to it.

Usage: ``python benchmarks/shield_overhead.py [--profile standard] [--envs PointGoal1,PointGoal2,PointGoal3]
[--episodes 250] [--rounds 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import torch as th  # noqa: E402


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    th.set_num_threads(1)
    from clsafe import book, pipeline
    from clsafe.agents import evaluate
    from clsafe.pipeline.episodes import TEST_SEED_OFFSET

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="standard")
    ap.add_argument("--envs", default="PointGoal1,PointGoal2,PointGoal3")
    ap.add_argument("--episodes", type=int, default=250)
    ap.add_argument("--rounds", type=int, default=2, help="timings per setting; the smallest is kept")
    a = ap.parse_args(argv)
    prof = book.profile(a.profile)
    batch = min(int(prof["test_batch"]), a.episodes)
    out = []
    for env in a.envs.split(","):
        run = pipeline.first_agent(prof, env, 0)
        model, seed = run.model, TEST_SEED_OFFSET + int(run.config["seed"])
        shields = {}
        for regime in pipeline.SHIELD_REGIMES:
            (sh, _), wall, cpu = _timed(lambda: pipeline.make_shield(prof, env, 0, regime))
            shields[regime] = (sh, wall)
        row = {"env": env, "episodes": a.episodes, "batch": batch}
        for name, sh in [("unshielded", None)] + [(r, s) for r, (s, _) in shields.items()]:
            best = None
            for _ in range(a.rounds):
                venv = run.make_vec_env(batch)
                ev, wall, cpu = _timed(lambda: evaluate(model, venv, a.episodes, seed=seed, shield=sh))
                venv.close()
                best = (wall, cpu, ev) if best is None or cpu < best[1] else best
            wall, cpu, ev = best
            row[f"{name}_wall_s"], row[f"{name}_cpu_s"] = wall, cpu
            row[f"{name}_safe"] = ev.percentage_safe
            if sh is not None:
                row[f"{name}_changed_share"] = ev.summary()["ShieldedStepShare"]
                row[f"{name}_build_s"] = shields[name][1]
        for r in shields:
            row[f"{r}_ratio_wall"] = row[f"{r}_wall_s"] / row["unshielded_wall_s"]
            row[f"{r}_ratio_cpu"] = row[f"{r}_cpu_s"] / row["unshielded_cpu_s"]
            row[f"{r}_ratio_cpu_with_build"] = (row[f"{r}_cpu_s"] + row[f"{r}_build_s"]) / row["unshielded_cpu_s"]
        out.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
