"""Second agents penalised with the formula learned from the clean trajectories and the cost events (Eq. 4.10, P = 0.1).

Beyond the thesis. The standard profile's first agents, formulas and controls come from the store (the book's grid
builds them); this trains ``second_agent(prof, env, 0, P=0.1, formula_regime="cost_events", repeat=k)`` for each
environment and repeat, on a local pool, tests them, and prints one JSON line per run beside the P = 0.1 agents
(the thesis's formula), the oracle agents and the control of the same book. The agents land in the store, keyed
as a `second_agents` entry with `formula_regime = "cost_events"` would be.

    PYTHONPATH=. python experiments/cost_event_agents.py [--profile standard] [--workers 2] >> experiments/results/cost_event_agents.jsonl
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor


def _train(args: tuple) -> dict:
    profile_name, env, k = args
    import torch

    torch.set_num_threads(1)
    from clsafe import pipeline
    from clsafe.book import profile

    prof = profile(profile_name)
    run = pipeline.second_agent(prof, env, 0, P=0.1, formula_regime="cost_events", repeat=k)
    t = pipeline.test_agent(prof, run, progress=False)
    return {"env": env, "repeat": k, "agent": "P = 0.1, formula with the cost events", "hash": run.hash,
            **{m: t[m] for m in ("AverageEpCost", "PercentageSafe", "AverageEpRet", "PercentageOutside")}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="standard")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    from clsafe import pipeline
    from clsafe.book import profile

    prof = profile(a.profile)
    jobs = [(a.profile, env, k) for env in prof["envs"] for k in range(int(prof["second_agent_repeats"]))]
    with ProcessPoolExecutor(a.workers) as ex:
        for row in ex.map(_train, jobs):
            print(json.dumps(row), flush=True)
    variants = pipeline.second_agent_variants(prof)
    for env in prof["envs"]:
        for label in ("P = 0.1", "oracle P = 0.1 (true hazards)", pipeline.CONTROL_LABEL):
            if label not in variants:
                continue
            for k in range(int(prof["second_agent_repeats"])):
                run = pipeline.second_agent(prof, env, 0, repeat=k, **variants[label])
                t = pipeline.test_agent(prof, run, progress=False)
                print(json.dumps({"env": env, "repeat": k, "agent": label, "hash": run.hash,
                                  **{m: t[m] for m in ("AverageEpCost", "PercentageSafe", "AverageEpRet",
                                                       "PercentageOutside")}}), flush=True)


if __name__ == "__main__":
    main()
