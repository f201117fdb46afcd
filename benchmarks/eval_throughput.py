"""Test-episode throughput: batched ``evaluate`` against the one-env loop, on the same episodes.

Prints one JSON object:

* ``one_env_loop`` -- :func:`clsafe.agents.evaluate` on one ``make_env`` env, ``model.predict`` per
  step (today's loop), each episode i run alone with ``seed=episode_seeds(seed, n)[i]`` so that it
  plays the same episodes as the batched run;
* ``batched`` -- :func:`clsafe.agents.evaluate` on the env name, ``--batch`` episodes at a time
  (one policy forward per step for all of them), in the same run;
* ``speedup`` -- one-env seconds / batched seconds, per CPU second of this process (the headline;
  ``*_wall`` per wall second), goal >= 10;
* ``physics_only`` / ``speedup_bound`` -- the same number of env steps of bare physics
  (``mj_step`` + the sensor ``mj_forward``, random actions, nothing else), timed in the same run:
  one-env seconds / physics seconds is the most any evaluation on one core can gain, and
  ``batched_share_of_bound`` says how close the batched run comes;
* ``agreement`` -- how the episode results agree: the number of episodes whose EpRet, EpCost and
  EpLen are bit-identical in the two runs, whether the recorded positions are, the largest EpRet
  difference, and both runs' AverageEpRet / AverageEpCost / PercentageSafe. (B = 1 is
  bit-identical by construction, ``tests/agents/test_evaluate_batched.py``; a larger B may round its
  batched matmul differently in the last bits, which a deterministic closed loop can amplify.)

The agent is SB3's default ``MlpPolicy`` PPO-Lagrangian, trained ``--train-steps`` on the batched env
(0: untrained, seed 0); deterministic actions.

Usage: ``python benchmarks/eval_throughput.py [--episodes 500] [--batch 50] [--env PointGoal1]
[--train-steps 0] [--num-steps 1000]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import torch as th  # noqa: E402

import clsafe.envs as E  # noqa: E402
from clsafe.agents import PPOLagrangian, evaluate  # noqa: E402
from clsafe.agents.evaluate import Evaluation, episode_seeds  # noqa: E402


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _one_env_loop(model, env_name: str, seeds: list[int], env_kwargs: dict, record_every: int) -> Evaluation:
    env = E.make_env(env_name, **env_kwargs)
    runs = [evaluate(model, env, 1, seed=s, record_every=record_every) for s in seeds]
    pos_ep = np.concatenate([np.full(len(r.positions), i) for i, r in enumerate(runs)]).astype(np.int64)
    ep_cost = np.array([r.ep_cost[0] for r in runs])
    return Evaluation(ep_ret=np.array([r.ep_ret[0] for r in runs]), ep_cost=ep_cost,
                      ep_len=np.array([r.ep_len[0] for r in runs]),
                      positions=np.concatenate([r.positions for r in runs]), position_episode=pos_ep,
                      position_step=np.concatenate([r.position_step for r in runs]),
                      position_ep_cost=ep_cost[pos_ep], record_every=record_every)


def _physics_only(env_name: str, env_kwargs: dict, steps: int) -> float:
    """CPU seconds of ``steps`` env steps of bare physics on the env's model (random actions in [-1, 1])."""
    import mujoco

    env = E.make_env(env_name, **env_kwargs)
    m, nsub = env.model, env.config.physics_substeps
    d = mujoco.MjData(m)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (1000, 2))
    c0 = time.process_time()
    for t in range(steps):
        if t % 1000 == 0:
            mujoco.mj_resetData(m, d)
        d.ctrl[:] = actions[t % 1000]
        mujoco.mj_step(m, d, nsub)
        mujoco.mj_forward(m, d)
    return time.process_time() - c0


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--batch", type=int, default=50, help="episodes at a time in the batched run")
    p.add_argument("--env", default="PointGoal1", choices=sorted(E.PRESETS))
    p.add_argument("--train-steps", type=int, default=0, help="train the agent this long first (0: untrained)")
    p.add_argument("--num-steps", type=int, default=1000, help="episode length (the thesis's 1000)")
    p.add_argument("--seed", type=int, default=10_000)
    args = p.parse_args(argv)
    th.set_num_threads(1)

    env_kwargs = {"layout_seed": 0, "num_steps": args.num_steps}
    model = PPOLagrangian("MlpPolicy", E.make_vec_env(args.env, 4, seed=0, **env_kwargs), n_steps=2500,
                          batch_size=1000, seed=0)
    if args.train_steps:
        model.learn(args.train_steps)
    seeds = episode_seeds(args.seed, args.episodes)

    batched, bw, bc = _timed(lambda: evaluate(model, args.env, args.episodes, seed=args.seed, batch_size=args.batch,
                                              env_kwargs=env_kwargs))
    single, sw, sc = _timed(lambda: _one_env_loop(model, args.env, seeds, env_kwargs, 5))
    steps = int(single.ep_len.sum())
    physics_c = _physics_only(args.env, env_kwargs, steps)
    same = (batched.ep_ret == single.ep_ret) & (batched.ep_cost == single.ep_cost) & (batched.ep_len == single.ep_len)
    same_pos = batched.positions.shape == single.positions.shape and bool(np.array_equal(batched.positions, single.positions))
    keys = ("AverageEpRet", "AverageEpCost", "PercentageSafe")
    out = {
        "benchmark": "eval_throughput",
        "env": args.env,
        "episodes": args.episodes,
        "episode_steps": args.num_steps,
        "agent": f"PPOLagrangian MlpPolicy, trained {args.train_steps} steps, deterministic",
        "one_env_loop": {"seconds_cpu": round(sc, 2), "seconds_wall": round(sw, 2), "steps_per_s": round(steps / sc)},
        "batched": {"batch": args.batch, "seconds_cpu": round(bc, 2), "seconds_wall": round(bw, 2),
                    "steps_per_s": round(int(batched.ep_len.sum()) / bc)},
        "speedup": round(sc / bc, 2),
        "speedup_wall": round(sw / bw, 2),
        "goal": {"speedup": 10, "met": sc / bc >= 10},
        # the same number of env steps as bare physics (mj_step(m, d, substeps) + the sensor mj_forward,
        # nothing else): no evaluation on one core can beat it, so one_env / physics bounds the speedup
        "physics_only": {"seconds_cpu": round(physics_c, 2), "steps_per_s": round(steps / physics_c)},
        "speedup_bound": round(sc / physics_c, 2),
        "batched_share_of_bound": round(physics_c / bc, 3),
        "agreement": {
            "episodes_bit_identical": int(same.sum()),
            "positions_bit_identical": same_pos,
            "max_abs_ep_ret_diff": float(np.max(np.abs(batched.ep_ret - single.ep_ret))),
            "max_abs_ep_cost_diff": float(np.max(np.abs(batched.ep_cost - single.ep_cost))),
            "ep_len_equal": bool(np.array_equal(batched.ep_len, single.ep_len)),
            "batched_summary": {k: round(batched.summary()[k], 6) for k in keys},
            "one_env_summary": {k: round(single.summary()[k], 6) for k in keys},
        },
        "basis": "CPU seconds of this process (time.process_time); the machine is shared, see *_wall",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "torch": th.__version__,
                    "loadavg_1min": round(os.getloadavg()[0], 2)},
    }
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
