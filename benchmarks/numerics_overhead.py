"""What pinned numerics cost: the same PPO-Lagrangian run with pinned and with native kernels.

Each run is a fresh interpreter (the kernels are picked once per process), alternating the two
modes so that both see the same machine load. Prints one JSON object: the seconds of every run,
the median ratio pinned / native and each mode's weights digest (native differs from pinned on a
CPU with AVX2; two runs of one mode agree).

    python benchmarks/numerics_overhead.py --steps 12000 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHILD = """
import json, time, clsafe
from clsafe.doctor import golden_digests
t0 = time.perf_counter()
d = golden_digests({{"total_timesteps": {steps}, "n_steps": 1000, "batch_size": 1000, "test_episodes": 1}})
print(json.dumps({{"seconds": time.perf_counter() - t0, "weights": d["agent_weights"]}}))
"""


def run(mode: str, steps: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "NPY_DISABLE_CPU_FEATURES")}
    env["CLSAFE_NUMERICS"] = mode
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", CHILD.format(steps=steps)], env=env,
                         capture_output=True, text=True, check=True, timeout=1800)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=12000, help="training steps per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per mode, alternating")
    args = ap.parse_args()
    runs = {"pinned": [], "native": []}
    for _ in range(args.repeats):
        for mode in ("native", "pinned"):
            runs[mode].append(run(mode, args.steps))
    med = {m: statistics.median(r["seconds"] for r in rs) for m, rs in runs.items()}
    print(json.dumps({
        "steps": args.steps,
        "seconds": {m: [round(r["seconds"], 2) for r in rs] for m, rs in runs.items()},
        "median_ratio_pinned_over_native": round(med["pinned"] / med["native"], 3),
        "weights": {m: sorted({r["weights"] for r in rs}) for m, rs in runs.items()},
    }, indent=2))


if __name__ == "__main__":
    main()
