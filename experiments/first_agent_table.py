"""The lab notes' table of ``first_agent_convergence.py`` runs: one row per run, from their JSON files.

    python experiments/first_agent_table.py RUN.json ... [--compact OUT.jsonl]

``--compact`` also writes every run without its per-episode costs and with every 5th epoch, the record kept in
``experiments/results/``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path


def _f(v, fmt: str) -> str:
    return "–" if v is None else fmt.format(v)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--compact", default=None)
    args = ap.parse_args()
    runs = [dict(json.loads(Path(p).read_text()), name=Path(p).stem) for p in args.runs]
    print("| run | env | layout | seed | steps | knobs | det. AvgTestCost | median | % safe | AvgEpRet | goals/ep "
          "| % outside | sampled AvgTestCost | final λ | final CostEV |")
    print("|" + "---|" * 15)
    for r in runs:
        t, s, ep = r["test"], r.get("test_sampled") or {}, r["epochs"]
        last = ep[-1] if ep else {}
        parts = [f"{k}={v}" for k, v in r["kw"].items()]
        if r.get("obs_norm"):
            parts.append("VecNormalize(obs)")
        if r["n_envs"] != 16 or r["steps_per_epoch"] != 10_000:
            parts.append(f"{r['n_envs']} robots, {r['steps_per_epoch']:,} steps an epoch")
        if r.get("algo") == "PPO":
            parts.insert(0, "SB3 PPO (no cost)")
        knobs = ", ".join(parts) or "defaults"
        print(f"| {r['name']} | {r['env']} | {r['layout']} | {r['seed']} | {r['steps']:,} | {knobs} "
              f"| {t['AverageEpCost']:.1f} | {_f(t.get('MedianEpCost'), '{:.1f}')} | {t['PercentageSafe']:.0f} "
              f"| {t['AverageEpRet']:.1f} | {_f(t.get('AverageEpGoals'), '{:.1f}')} | {t['PercentageOutside']:.1f} "
              f"| {_f(s.get('AverageEpCost'), '{:.1f}')} | {_f(last.get('Lambda'), '{:.1f}')} "
              f"| {_f(last.get('CostEV'), '{:.2f}')} |")
    if args.compact:
        tmp = args.compact + ".tmp"
        with open(tmp, "w") as fh:
            for r in runs:
                keep = {k: v for k, v in r.items() if k not in ("test", "test_sampled", "epochs")}
                for mode in ("test", "test_sampled"):
                    if mode in r:
                        keep[mode] = {k: v for k, v in r[mode].items() if k != "EpCost"}
                keep["epochs"] = [{k: row.get(k) for k in ("Epoch", "TotalEnvInteracts", "AverageEpCost", "AverageEpRet",
                                                           "Lambda", "CostEV", "RewardEV")}
                                  for i, row in enumerate(r["epochs"]) if i % 5 == 0 or i == len(r["epochs"]) - 1]
                fh.write(json.dumps(keep) + "\n")
        os.replace(tmp, args.compact)


if __name__ == "__main__":
    main()
