"""Why the standard first agents do not reach z, and what makes them: one first agent per call, with its per-epoch
lambda, episode cost and cost critic's explained variance, and its test (% safe, cost, return, % of test steps
outside the placement extents, goals per episode).

The agent is built as the pipeline builds a first agent (``clsafe.pipeline.agents.train_agent``: the batched env of
``n_envs`` robots, ``steps_per_epoch`` shared among them, the book's batch size and target KL), with the knobs given
here. Tune on layouts 10 and 11; the book's layout 0 and layouts 1 and 2 are the held-out ones.

    PYTHONPATH=. python experiments/first_agent_convergence.py --env PointGoal1 --layout 10 --steps 600000 \\
        [--n-envs 16] [--steps-per-epoch 10000] [--kw '{"lambda_window": 32}'] [--episodes 100] [--out run.json]

Prints one JSON line (and writes it to ``--out``): the settings, ``test`` and ``epochs`` (one row per epoch).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="PointGoal1")
    ap.add_argument("--layout", type=int, default=10)
    ap.add_argument("--seed", type=int, default=None, help="training seed (default: the layout seed, as the book)")
    ap.add_argument("--steps", type=int, default=600_000)
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--steps-per-epoch", type=int, default=10_000)
    ap.add_argument("--target-kl", type=float, default=0.02)
    ap.add_argument("--cost-limit", type=float, default=5.0)
    ap.add_argument("--algo", default="PPOLagrangian", choices=("PPOLagrangian", "PPO"))
    ap.add_argument("--kw", default="{}", help="the agent's constructor knobs: JSON, or key=value pairs (values JSON)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--obs-norm", action="store_true", help="SB3's VecNormalize on the observations (not the reward)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    import torch

    from clsafe.agents import PPOLagrangian, evaluate
    from clsafe.envs import make_layout, make_vec_env
    from clsafe.seeding import seed_everything
    from clsafe.trajectories import inside_extents

    torch.set_num_threads(1)
    seed = args.layout if args.seed is None else args.seed
    def value(text: str):
        try:
            return json.loads(text)
        except json.JSONDecodeError:  # a bare word: a string knob (lagrangian=pid)
            return text

    kw = json.loads(args.kw) if args.kw.lstrip().startswith("{") else {
        k: value(v) for k, v in (pair.split("=", 1) for pair in args.kw.split(",") if pair)}
    seed_everything(seed)
    venv = make_vec_env(args.env, args.n_envs, seed=seed, layout_seed=args.layout)
    if args.obs_norm:
        from stable_baselines3.common.vec_env import VecNormalize

        venv = VecNormalize(venv, norm_obs=True, norm_reward=False)
    n_steps = max(args.steps_per_epoch // args.n_envs, 1)
    common = dict(n_steps=n_steps, batch_size=min(1000, n_steps * args.n_envs), target_kl=args.target_kl,
                  gae_lambda=0.97, seed=seed, device="cpu")
    t0 = time.perf_counter()
    if args.algo == "PPO":  # the unconstrained reference: SB3's PPO on the reward alone
        from stable_baselines3 import PPO

        model = PPO("MlpPolicy", venv, **{**common, **kw})
    else:
        model = PPOLagrangian("MlpPolicy", venv, cost_limit=args.cost_limit, **{**common, **kw})
    model.learn(args.steps)
    train_s = time.perf_counter() - t0
    if args.out:
        model.save(args.out.removesuffix(".json") + ".zip")
    ext = make_layout(args.env, args.layout).extents
    policy = model
    if args.obs_norm:  # the test episodes see the training's observation statistics, frozen
        class Normalised:
            def __init__(self, model, venv):
                self.model, self.venv = model, venv

            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                return self.model.predict(self.venv.normalize_obs(obs), deterministic=deterministic)

        venv.training = False
        policy = Normalised(model, venv)
    tests = {}
    for mode, det in (("test", True), ("test_sampled", False)):  # the book tests the mean action
        t0 = time.perf_counter()
        ev = evaluate(policy, args.env, args.episodes, deterministic=det, record_every=5, seed=10_000 + seed,
                      batch_size=min(100, args.episodes), env_kwargs={"layout_seed": args.layout})
        outside = float(100 * np.mean(~inside_extents(ev.positions, ext)))
        tests[mode] = {**ev.summary(), "PercentageOutside": outside, "MedianEpCost": float(np.median(ev.ep_cost)),
                       "EpCost": ev.ep_cost.tolist(), "train_s": train_s, "test_s": time.perf_counter() - t0}
    test = tests["test"]
    epochs = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()}
              for row in getattr(model, "epoch_metrics", [])]
    out = {"env": args.env, "layout": args.layout, "seed": seed, "steps": args.steps, "n_envs": args.n_envs,
           "steps_per_epoch": args.steps_per_epoch, "target_kl": args.target_kl, "cost_limit": args.cost_limit,
           "algo": args.algo, "obs_norm": bool(args.obs_norm), "kw": kw, **tests, "epochs": epochs}
    line = json.dumps(out)
    if args.out:
        tmp = args.out + ".tmp"
        Path(tmp).write_text(line + "\n")
        os.replace(tmp, args.out)
    brief = {k: v for k, v in test.items() if k != "EpCost"}
    print(json.dumps({"env": args.env, "layout": args.layout, "kw": kw, "steps": args.steps, **brief,
                      "sampled": {k: v for k, v in tests["test_sampled"].items() if k != "EpCost"}}))


if __name__ == "__main__":
    main()
