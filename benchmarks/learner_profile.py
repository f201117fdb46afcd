"""Where the learner's time goes: one PPO-Lagrangian training run at the book's settings, broken down.

Prints one JSON object: CPU microseconds per env step spent in each part of training, measured by
timing the methods that do each job (wall clock of a quiet process on one torch thread):

* ``env`` -- the batched env's ``step_wait`` and ``reset`` (physics, lidar, cost);
* ``rollout_forward`` -- the policy's forward on each rollout step (actions, values, log-probs);
* ``buffer`` -- ``rollout_buffer.add`` and the minibatch slicing of ``get`` (numpy to torch);
* ``gae`` -- reward and cost GAE (``compute_returns_and_advantage``), the rollout's batched V_C pass and
  the combined advantage of Eq. 4.4;
* ``lambda_update`` -- the Lagrange multiplier's step (Eq. 4.4);
* ``ppo_forward`` -- the minibatch forward of the update and its losses (actor, critic, and the cost critic
  where it is fused);
* ``ppo_backward``, ``optimizer``, ``grad_clip`` -- the update's backward pass (autograd's, or the fused
  learner's hand-written one), Adam step and clipping;
* ``cost_critic`` -- the separate regression of the cost critic (forward, backward, Adam, clip), for the
  learner that has one (``cost_critic_update="separate"``, the learner before the fused update);
* ``rest`` -- everything else (losses, the KL check, logging, SB3's loop).

Usage: ``python benchmarks/learner_profile.py [--epochs 3] [--n-envs 16] [--numerics pinned,native]
[--update fused,separate]``. Each (numerics, update) pair runs in its own process, since the kernels are
chosen when torch loads.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import defaultdict

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def _profile(epochs: int, n_envs: int, update: str) -> dict:
    sys.path.insert(0, ROOT)
    from clsafe import numerics  # first: it pins the kernels before torch and numpy load theirs

    import torch as th
    from clsafe.agents import PPOLagrangian
    from clsafe.envs import make_vec_env

    th.set_num_threads(1)
    spent: dict[str, float] = defaultdict(float)
    depth = {"cost": 0}

    def timed(name, fn, *, inner=False):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = time.perf_counter() - t0
                if not (inner and depth["cost"]):
                    spent[name] += dt
        return wrapper

    env = make_vec_env("PointGoal1", n_envs, seed=0, layout_seed=0)
    env.step_wait = timed("env", env.step_wait)
    env.reset = timed("env", env.reset)
    kwargs = {"cost_critic_update": update}
    model = PPOLagrangian("MlpPolicy", env, n_steps=10_000 // n_envs, batch_size=1000, n_epochs=10, target_kl=0.02,
                          seed=0, device="cpu", **kwargs)
    policy = model.policy
    model._rollout_policy = timed("rollout_forward", model._rollout_policy)
    if model.cost_critic_update == "fused":
        minibatch = model._kernel_minibatch

        def kernel_minibatch(*args, **kwargs):  # the forward and the losses, then the hand-written backward
            t0 = time.perf_counter()
            stats, step = minibatch(*args, **kwargs)
            spent["ppo_forward"] += time.perf_counter() - t0
            return stats, timed("ppo_backward", step)
        model._kernel_minibatch = kernel_minibatch
    else:
        policy.evaluate_actions = timed("ppo_forward", policy.evaluate_actions, inner=True)
    buf = model.rollout_buffer
    buf.add = timed("buffer", buf.add)
    buf._get_samples = timed("buffer", buf._get_samples)
    buf.compute_returns_and_advantage = timed("gae", buf.compute_returns_and_advantage)
    buf.combine_advantages = timed("gae", buf.combine_advantages)
    model._batched_cost_values = timed("gae", model._batched_cost_values)
    model.lagrange.update = timed("lambda_update", model.lagrange.update)
    policy.optimizer.step = timed("optimizer", policy.optimizer.step, inner=True)
    backward = th.Tensor.backward
    th.Tensor.backward = timed("ppo_backward", backward, inner=True)
    clip = th.nn.utils.clip_grad_norm_
    th.nn.utils.clip_grad_norm_ = timed("grad_clip", clip, inner=True)
    if hasattr(model, "_regress_critic"):
        regress = model._regress_critic

        def regress_wrapper(*args, **kwargs):
            depth["cost"] += 1
            t0 = time.perf_counter()
            try:
                return regress(*args, **kwargs)
            finally:
                depth["cost"] -= 1
                spent["cost_critic"] += time.perf_counter() - t0
        model._regress_critic = regress_wrapper
    train = model.train
    model.train = timed("train", train)
    t0 = time.perf_counter()
    model.learn(epochs * 10_000)
    total = time.perf_counter() - t0
    th.Tensor.backward, th.nn.utils.clip_grad_norm_ = backward, clip
    steps = model.num_timesteps
    us = {k: v / steps * 1e6 for k, v in spent.items()}
    parts = ("env", "rollout_forward", "buffer", "gae", "lambda_update", "ppo_forward", "ppo_backward", "optimizer",
             "grad_clip", "cost_critic")
    out = {k: round(us.get(k, 0.0), 2) for k in parts}
    out["rest"] = round(total / steps * 1e6 - sum(out.values()), 2)
    out["total"] = round(total / steps * 1e6, 2)
    out["learner"] = round(out["total"] - out["env"], 2)
    return {"update": update, "numerics": numerics.facts()["environment"], "kernels": numerics.kernel_branch(),
            "steps": steps, "us_per_step": out, "steps_per_s": round(steps / total, 1),
            "learner_steps_per_s": round(1e6 / out["learner"], 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=3, help="10k-step epochs to train")
    ap.add_argument("--n-envs", type=int, default=16)
    ap.add_argument("--numerics", default="pinned,native", help="CLSAFE_NUMERICS values to compare")
    ap.add_argument("--update", default="separate,fused",
                    help="cost_critic_update values to compare ('separate': the learner before the fused one)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_profile(args.epochs, args.n_envs, args.update)))
        return
    runs = []
    for mode in args.numerics.split(","):
        for update in args.update.split(","):
            env = {**os.environ, "CLSAFE_NUMERICS": mode}
            for key in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "NPY_DISABLE_CPU_FEATURES"):  # clsafe.numerics decides
                env.pop(key, None)
            cmd = [sys.executable, __file__, "--child", "--epochs", str(args.epochs), "--n-envs", str(args.n_envs),
                   "--update", update]
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            run = json.loads(res.stdout.strip().splitlines()[-1])
            run["mode"] = mode
            runs.append(run)
            print(json.dumps(run), file=sys.stderr, flush=True)
    print(json.dumps({"benchmark": "learner_profile", "settings": {"env": "PointGoal1", "n_envs": args.n_envs,
                      "steps_per_epoch": 10_000, "batch_size": 1000, "n_epochs": 10, "target_kl": 0.02,
                      "epochs": args.epochs, "torch_threads": 1}, "runs": runs,
                      "machine": {"cpus": os.cpu_count(), "load_avg_1m": os.getloadavg()[0]}}, indent=1))


if __name__ == "__main__":
    main()
