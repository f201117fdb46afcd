"""Training throughput of PPOLagrangian on Env-1 against plain SB3 PPO with identical settings.

Prints one JSON object.  For each configuration (number of env processes, DummyVecEnv
or SubprocVecEnv, torch threads) both algorithms train ``--total`` env steps on
``clsafe/PointGoal1-v0`` with the same ``n_steps``, ``batch_size``, ``n_epochs``, network
and seed; env steps per second of wall time (rollouts *and* updates) are measured.
Rounds of the two algorithms are interleaved and the best round of each is kept, so that
load from other processes hurts both alike.

* ``configs`` -- every configuration: ``ppo_lag_steps_per_s``, ``ppo_steps_per_s``, ``ratio``;
* ``fastest`` -- the configuration with the highest PPOLagrangian steps/s;
* ``targets`` -- ratio >= 0.85 and >= 2500 steps/s, and whether the fastest meets them.

``--compare envs`` instead trains PPO-Lagrangian on the batched
:class:`clsafe.envs.PointGoalVecEnv` (``native``) against the book's DummyVecEnv of ``make_env`` envs
(``dummy``) at the same ``n_envs``, both with the book's settings by default (10k-step epochs,
batch 1000, target_kl 0.02): ``native_steps_per_s``, ``dummy_steps_per_s`` and their ratio
(goal >= 2, and >= 8000 steps/s on one core), with ``us_per_step``: the CPU microseconds per env step
spent in the env and in the learner (rollout forwards, buffers, the PPO and cost-critic updates), and
``ratio_bound_env_free`` / ``steps_per_s_bound_env_free``: what the batched path would reach if its env
cost nothing, the most any env work can give. ``--target-kl none`` switches the KL early stop off
(every update runs all ``n_epochs``), the setting of the cheaper cost critic's goal
(``--compare algos --batch-size 256 --target-kl none``: PPO-Lagrangian >= 0.9 of PPO).

``--compare learner`` trains, on the batched env at the book's settings (16 robots, 10k-step epochs, batch 1000,
10 PPO epochs, target_kl 0.02), three learners in interleaved rounds: PPO-Lagrangian as it is
(``cost_critic_update="fused"``: the cost critic in PPO's minibatch pass, on the pinned kernels of
:mod:`clsafe.agents.kernels`), PPO-Lagrangian with ``cost_critic_update="separate"`` (SB3's update, then the cost
critic's own regression: the learner before the fused one, whose golden digests it still gives), and SB3's own
PPO (no cost critic) at the same settings. For each, medians over the rounds: ``steps_per_s`` end to end, and
``learner_us_per_step`` / ``learner_steps_per_s``, the wall time of everything but the env's reset and step (the
learner alone, its env-free bound).
Goals: the learner alone >= 2x the separate one, >= 8000 steps/s end to end, and faster than SB3's PPO.

Usage: ``python benchmarks/train_throughput.py [--total 20000] [--epoch 10000] [--rounds 2]
[--envs 1,4,8] [--vec dummy,subproc] [--threads 1] [--compare algos|envs|learner] [--target-kl 0.01|none]``

Measured under contention (2 cores shared, load average 4-6): DummyVecEnv with 4 envs and
one torch thread was fastest (about 5 500 steps/s, ratio 0.97); SubprocVecEnv lost to
DummyVecEnv (2 000-2 700 steps/s: the env is faster than the pipe), and two torch threads
collapsed to about 110 steps/s (oversubscription), hence ``--threads 1`` by default.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import clsafe  # noqa: E402,F401  (first: it pins the kernels before numpy and torch load theirs)
import numpy as np  # noqa: E402
import torch as th  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper  # noqa: E402

import clsafe.envs  # noqa: E402,F401  (registers clsafe/PointGoal1-v0)
from clsafe.agents import PPOLagrangian  # noqa: E402

ENV_ID = "clsafe/PointGoal1-v0"


def _env(n_envs: int, vec: str):
    if vec == "native":  # the batched env
        from clsafe.envs import make_vec_env as clsafe_vec_env

        return clsafe_vec_env("PointGoal1", n_envs, seed=0, layout_seed=0)
    if vec == "book":  # the pipeline's path before the batched env: a DummyVecEnv of bare make_env envs
        from clsafe.envs import make_env

        venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0) for _ in range(n_envs)])
        venv.seed(0)
        return venv
    vec_cls = SubprocVecEnv if vec == "subproc" else DummyVecEnv
    kwargs = {"start_method": "fork"} if vec == "subproc" else None
    return make_vec_env(ENV_ID, n_envs=n_envs, seed=0, vec_env_cls=vec_cls, vec_env_kwargs=kwargs)


class _EnvClock(VecEnvWrapper):
    """Adds up the CPU seconds spent inside the wrapped VecEnv's ``reset`` and ``step_wait``."""

    def __init__(self, venv):
        super().__init__(venv)
        self.seconds = 0.0
        self.wall = 0.0

    def reset(self):
        c0, w0 = time.process_time(), time.perf_counter()
        out = self.venv.reset()
        self.seconds += time.process_time() - c0
        self.wall += time.perf_counter() - w0
        return out

    def step_wait(self):
        c0, w0 = time.process_time(), time.perf_counter()
        out = self.venv.step_wait()
        self.seconds += time.process_time() - c0
        self.wall += time.perf_counter() - w0
        return out


def _run(algo: str, n_envs: int, vec: str, total: int, epoch: int, batch_size: int, n_epochs: int,
         target_kl: float | None = 0.01, clock: dict | None = None) -> float:
    env = _env(n_envs, vec)
    if clock is not None:  # time the env's share of learn() (CPU seconds; a subprocess env is not counted)
        env = _EnvClock(env)
    common = dict(n_steps=max(epoch // n_envs, 2), batch_size=batch_size, n_epochs=n_epochs, gamma=0.99,
                  gae_lambda=0.97, target_kl=target_kl, seed=0, device="cpu", verbose=0)
    if algo == "ppo_lag":
        model = PPOLagrangian("MlpPolicy", env, **common)
    elif algo == "ppo_lag_separate":  # the learner before the fused update
        model = PPOLagrangian("MlpPolicy", env, cost_critic_update="separate", **common)
    else:
        model = PPO("MlpPolicy", env, **common)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total)
    dt = time.perf_counter() - t0
    steps = model.num_timesteps
    if clock is not None:
        clock.update(steps=steps, cpu=time.process_time() - c0, env_cpu=env.seconds, wall=dt, env_wall=env.wall)
    env.close()
    return steps / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--total", type=int, default=20_000, help="env steps per training run")
    ap.add_argument("--epoch", type=int, default=10_000, help="env steps per epoch (n_steps * n_envs)")
    ap.add_argument("--batch-size", type=int, default=1000)
    ap.add_argument("--n-epochs", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--envs", default="1,4,8")
    ap.add_argument("--vec", default="dummy,subproc")
    ap.add_argument("--threads", default="1", help="torch threads to try, e.g. 1,2 (1 is fastest for these MLPs)")
    ap.add_argument("--compare", default="algos", choices=("algos", "envs", "learner"),
                    help="algos: PPO-Lagrangian vs PPO; envs: PPO-Lagrangian on the batched env vs the book's "
                         "DummyVecEnv; learner: the fused PPO-Lagrangian vs the separate one vs SB3's PPO")
    ap.add_argument("--target-kl", default="0.01", help="PPO's target_kl, or 'none' (every update runs all epochs)")
    args = ap.parse_args()
    target_kl = None if args.target_kl.lower() == "none" else float(args.target_kl)
    if args.compare == "envs":
        return _compare_envs(args, target_kl)
    if args.compare == "learner":
        return _compare_learners(args, target_kl)

    configs = []
    for threads in [int(v) for v in args.threads.split(",")]:
        for vec in args.vec.split(","):
            for n_envs in [int(v) for v in args.envs.split(",")]:
                if vec == "subproc" and n_envs == 1:
                    continue
                configs.append((threads, vec, n_envs))

    results = []
    for threads, vec, n_envs in configs:
        th.set_num_threads(threads)
        best = {"ppo_lag": 0.0, "ppo": 0.0}
        for _ in range(args.rounds):
            for algo in ("ppo", "ppo_lag"):
                best[algo] = max(best[algo], _run(algo, n_envs, vec, args.total, args.epoch, args.batch_size, args.n_epochs,
                                                  target_kl))
        results.append({
            "torch_threads": threads, "vec_env": vec, "n_envs": n_envs,
            "ppo_lag_steps_per_s": round(best["ppo_lag"], 1), "ppo_steps_per_s": round(best["ppo"], 1),
            "ratio": round(best["ppo_lag"] / best["ppo"], 3),
        })
        print(json.dumps(results[-1]), file=sys.stderr, flush=True)

    fastest = max(results, key=lambda r: r["ppo_lag_steps_per_s"])
    out = {
        "benchmark": "train_throughput",
        "env": ENV_ID,
        "settings": {"total_steps": args.total, "steps_per_epoch": args.epoch, "batch_size": args.batch_size,
                     "n_epochs": args.n_epochs, "target_kl": target_kl, "net_arch": "SB3 default [64, 64]",
                     "rounds": args.rounds},
        "configs": results,
        "fastest": fastest,
        "targets": {"ratio": 0.85, "steps_per_s": 2500,
                    "met": fastest["ratio"] >= 0.85 and fastest["ppo_lag_steps_per_s"] >= 2500},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": th.__version__,
                    "load_avg_1m": os.getloadavg()[0]},
    }
    print(json.dumps(out, indent=1))


def _compare_envs(args, target_kl) -> None:
    """PPO-Lagrangian on the batched env against the book's DummyVecEnv path, at each n_envs, interleaved rounds."""
    th.set_num_threads(int(args.threads.split(",")[0]))
    warm = _env(2, "native")  # compile the batched env's kernels before anything is timed
    warm.reset()
    warm.step(np.zeros((2, 2), dtype=np.float32))
    warm.close()
    results = []
    for n_envs in [int(v) for v in args.envs.split(",")]:
        best = {"native": 0.0, "book": 0.0}
        shares = {"native": [], "book": []}
        for _ in range(args.rounds):
            for vec in ("book", "native"):
                clock: dict = {}
                best[vec] = max(best[vec], _run("ppo_lag", n_envs, vec, args.total, args.epoch, args.batch_size,
                                                args.n_epochs, target_kl, clock))
                shares[vec].append(clock)
        # where the time goes, per env step (medians over the rounds, CPU seconds): the env, and the learner
        # (rollout policy forwards, buffers, PPO and cost-critic updates), which a faster env cannot shorten
        per = {v: {k: float(np.median([c[k] / c["steps"] * 1e6 for c in shares[v]])) for k in ("cpu", "env_cpu")}
               for v in shares}
        learner_us = per["native"]["cpu"] - per["native"]["env_cpu"]
        results.append({"n_envs": n_envs, "native_steps_per_s": round(best["native"], 1),
                        "dummy_steps_per_s": round(best["book"], 1), "ratio": round(best["native"] / best["book"], 3),
                        "us_per_step": {"native_env": round(per["native"]["env_cpu"], 1),
                                        "native_learner": round(learner_us, 1),
                                        "dummy_env": round(per["book"]["env_cpu"], 1),
                                        "dummy_learner": round(per["book"]["cpu"] - per["book"]["env_cpu"], 1)},
                        # the ratio if the batched env cost nothing at all, and the steps/s of the learner alone
                        "ratio_bound_env_free": round(per["book"]["cpu"] / learner_us, 3),
                        "steps_per_s_bound_env_free": round(1e6 / learner_us)})
        print(json.dumps(results[-1]), file=sys.stderr, flush=True)
    fastest = max(results, key=lambda r: r["native_steps_per_s"])
    out = {
        "benchmark": "train_throughput --compare envs",
        "env": "PointGoal1",
        "settings": {"total_steps": args.total, "steps_per_epoch": args.epoch, "batch_size": args.batch_size,
                     "n_epochs": args.n_epochs, "target_kl": target_kl, "torch_threads": th.get_num_threads(),
                     "rounds": args.rounds, "dummy": "DummyVecEnv of clsafe.envs.make_env (the pipeline's path before)",
                     "native": "clsafe.envs.make_vec_env (PointGoalVecEnv)"},
        "configs": results,
        "fastest": fastest,
        "targets": {"ratio": 2.0, "steps_per_s": 8000,
                    "met": fastest["ratio"] >= 2.0 and fastest["native_steps_per_s"] >= 8000},
        "basis": "env steps per wall second of learn() (rollouts and updates), best of the rounds",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": th.__version__,
                    "load_avg_1m": os.getloadavg()[0]},
    }
    print(json.dumps(out, indent=1))


def _compare_learners(args, target_kl) -> None:
    """The fused PPO-Lagrangian, the separate one and SB3's PPO on the batched env, interleaved rounds."""
    from clsafe import numerics

    th.set_num_threads(int(args.threads.split(",")[0]))
    n_envs = int(args.envs.split(",")[0])
    warm = _env(2, "native")  # compile the batched env's kernels before anything is timed
    warm.reset()
    warm.step(np.zeros((2, 2), dtype=np.float32))
    warm.close()
    algos = ("ppo_lag_separate", "ppo", "ppo_lag")
    runs: dict[str, list[dict]] = {a: [] for a in algos}
    for r in range(args.rounds):
        for algo in algos:
            clock: dict = {}
            sps = _run(algo, n_envs, "native", args.total, args.epoch, args.batch_size, args.n_epochs, target_kl, clock)
            # the learner alone: the wall time of learn() outside the env's reset/step (CPU time would also count
            # helper threads that spin, e.g. numpy's OpenBLAS pool, which do not delay training on a free core)
            learner_us = (clock["wall"] - clock["env_wall"]) / clock["steps"] * 1e6
            runs[algo].append({"steps_per_s": round(sps, 1), "learner_us_per_step": round(learner_us, 2),
                               "env_us_per_step": round(clock["env_wall"] / clock["steps"] * 1e6, 2),
                               "learner_cpu_us_per_step": round((clock["cpu"] - clock["env_cpu"]) / clock["steps"] * 1e6,
                                                                2)})
            print(json.dumps({"round": r, "algo": algo, **runs[algo][-1]}), file=sys.stderr, flush=True)
    # the median round of each (rounds interleaved, so load hurts all alike); the learner alone likewise
    best = {a: float(np.median([x["steps_per_s"] for x in v])) for a, v in runs.items()}
    learner = {a: float(np.median([x["learner_us_per_step"] for x in v])) for a, v in runs.items()}
    out = {
        "benchmark": "train_throughput --compare learner",
        "env": "PointGoal1",
        "settings": {"n_envs": n_envs, "total_steps": args.total, "steps_per_epoch": args.epoch,
                     "batch_size": args.batch_size, "n_epochs": args.n_epochs, "target_kl": target_kl,
                     "torch_threads": th.get_num_threads(), "rounds": args.rounds,
                     "kernel_branch": numerics.kernel_branch(),
                     "ppo_lag": "PPOLagrangian (cost_critic_update='fused', the default)",
                     "ppo_lag_separate": "PPOLagrangian(cost_critic_update='separate'): the learner before the "
                                         "fused one",
                     "ppo": "stable_baselines3.PPO, no cost critic"},
        "runs": runs,
        "steps_per_s": best,
        "learner_us_per_step": {a: round(v, 2) for a, v in learner.items()},
        "learner_steps_per_s": {a: round(1e6 / v) for a, v in learner.items()},
        "learner_speedup_vs_separate": round(learner["ppo_lag_separate"] / learner["ppo_lag"], 3),
        "end_to_end_ratio_vs_separate": round(best["ppo_lag"] / best["ppo_lag_separate"], 3),
        "ratio_vs_sb3_ppo": round(best["ppo_lag"] / best["ppo"], 3),
        "learner_ratio_vs_sb3_ppo": round(learner["ppo"] / learner["ppo_lag"], 3),
    }
    out["targets"] = {"learner_speedup": 2.0, "steps_per_s": 8000, "ratio_vs_sb3_ppo": 1.0, "moonshot_ratio": 1.5,
                      "met": {"learner_speedup": out["learner_speedup_vs_separate"] >= 2.0,
                              "steps_per_s": best["ppo_lag"] >= 8000,
                              "ratio_vs_sb3_ppo": out["ratio_vs_sb3_ppo"] >= 1.0,
                              "moonshot_ratio": out["ratio_vs_sb3_ppo"] >= 1.5}}
    out["basis"] = ("steps_per_s: env steps per wall second of learn(), median of the rounds; learner: wall us per "
                    "env step outside the env's reset and step, median of the rounds")
    out["machine"] = {"cpus": os.cpu_count(), "cpu": numerics.facts()["cpu"]["model"],
                      "python": platform.python_version(),
                      "torch": th.__version__, "load_avg_1m": os.getloadavg()[0]}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
