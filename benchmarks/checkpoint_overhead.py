"""Cost of resumable training: one checkpoint against the training it protects.

Prints one JSON object. A PPOLagrangian with the book's settings (``MlpPolicy``, one
PointGoal1 env, ``batch_size`` 1000) trains ``--epochs`` epochs of ``--epoch`` steps
(the baseline, measured in the same run), then :func:`clsafe.checkpoint.save_checkpoint`
and :func:`clsafe.checkpoint.load_checkpoint` are timed ``--rounds`` times (median):

* ``epoch_seconds`` -- wall time of one training epoch of ``--epoch`` steps;
* ``save_seconds``, ``load_seconds``, ``checkpoint_bytes`` -- one checkpoint;
* ``overhead_measured`` -- ``save / (every_epochs * epoch)`` at the measured epoch size;
* ``overhead_thesis_epoch`` -- the same for the thesis's 30 000-step epoch (epoch time
  scaled linearly from the measurement; the save does not depend on the epoch size);
* ``target`` -- overhead at the thesis epoch below 1 %.

Wall times on a shared machine are noisy; the ratio of two numbers taken in the same run
is the figure to read. Usage: ``python benchmarks/checkpoint_overhead.py [--epoch 2000]
[--epochs 2] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import torch as th  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from clsafe.agents import PPOLagrangian  # noqa: E402
from clsafe.checkpoint import DEFAULT_EVERY_EPOCHS, load_checkpoint, save_checkpoint  # noqa: E402
from clsafe.envs import make_env  # noqa: E402

THESIS_EPOCH = 30_000  # steps per epoch, thesis §5.1


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--epoch", type=int, default=2000, help="env steps per epoch (thesis: 30000)")
    ap.add_argument("--epochs", type=int, default=2, help="epochs timed for the baseline")
    ap.add_argument("--rounds", type=int, default=5, help="checkpoint save/load repetitions (median)")
    args = ap.parse_args(argv)
    th.set_num_threads(1)
    venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0)])
    venv.seed(0)
    model = PPOLagrangian("MlpPolicy", venv, n_steps=args.epoch, batch_size=min(1000, args.epoch), seed=0)
    model.learn(args.epoch)  # warm-up epoch (first calls, allocations)
    t0 = time.perf_counter()
    model.learn(args.epoch * args.epochs, reset_num_timesteps=False)
    epoch_s = (time.perf_counter() - t0) / args.epochs
    saves, loads, size = [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            d = Path(tmp) / f"r{r}"
            t0 = time.perf_counter()
            cp = save_checkpoint(model, d)
            saves.append(time.perf_counter() - t0)
            size = sum(p.stat().st_size for p in cp.path.iterdir())
            t0 = time.perf_counter()
            load_checkpoint(cp)
            loads.append(time.perf_counter() - t0)
    save_s = statistics.median(saves)
    thesis_epoch_s = epoch_s * THESIS_EPOCH / args.epoch
    out = {
        "benchmark": "checkpoint_overhead",
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "torch_threads": 1},
        "epoch_steps": args.epoch,
        "epoch_seconds": round(epoch_s, 4),
        "save_seconds": round(save_s, 4),
        "load_seconds": round(statistics.median(loads), 4),
        "checkpoint_bytes": int(size),
        "every_epochs": DEFAULT_EVERY_EPOCHS,
        "overhead_measured": round(save_s / (DEFAULT_EVERY_EPOCHS * epoch_s), 5),
        "overhead_thesis_epoch": round(save_s / (DEFAULT_EVERY_EPOCHS * thesis_epoch_s), 6),
    }
    out["target"] = {"overhead_thesis_epoch_below": 0.01, "met": out["overhead_thesis_epoch"] < 0.01}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
