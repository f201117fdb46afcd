"""Throughput of the clsafe Point-Goal env against the raw MuJoCo ceiling (the speed targets).

Prints one JSON object:

* ``env_steps_per_s`` -- ``PointGoalEnv.step`` with pre-drawn uniform random actions,
  resets included (every ``num_steps`` = 1000 steps), one process;
* ``raw_ceiling_steps_per_s`` -- the same compiled model stepped bare, in the same
  run: ``d.ctrl[:] = a; mj_step(m, d, 10)`` per env step, nothing else;
* ``ratio`` = env / raw (target >= 0.5) and ``meets_targets`` (env >= 10,000 and ratio >= 0.5);
* extras: the ``gymnasium.make`` wrapped env, ``action_space.sample()`` actions, and
  the Euler vs implicitfast yaw-servo measurement quoted in :mod:`clsafe.envs.point_goal`;
* ``batched`` -- :class:`clsafe.envs.PointGoalVecEnv` at N = 1, 4, 16, 64 robots
  (``--vec-ns``): env steps per CPU second against the ceiling of N x raw ``mj_step`` (N
  ``MjData`` stepped bare, ``d.ctrl[:] = a; mj_step(m, d, 10)``, in the same round), the ratio
  (goal >= 0.8 at N = 16), and a ``DummyVecEnv`` of N ``make_env`` envs for reference; resets
  every 1000 steps included. Medians over ``--rounds`` interleaved rounds.

Each round times the env and then the raw loop back to back. The headline figures
count steps per **CPU second of this process** (``time.process_time``), which load
from other processes on a shared machine barely touches; the ``*_wall`` figures
are per wall-clock second. ``ratio`` is the median over rounds of the per-round
ratio, the steps/s figures are medians over rounds. For reference, the issue quotes
Safety-Gymnasium 1.0.0 at about 620 steps/s with resets on these machines (it
recompiles the MJCF at every reset); it does not install on Python 3.11, so it is
not re-measured here.

Usage: ``python benchmarks/env_throughput.py [--steps 10000] [--rounds 5] [--env PointGoal1]
[--vec-ns 1,4,16,64] [--vec-steps 20000] [--only-batched]``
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

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402

import clsafe.envs as E  # noqa: E402
from clsafe.envs.point_goal import point_xml  # noqa: E402


def _rates(n: int, t0: float, c0: float) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second of this process)."""
    return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)


def time_env(env, actions: np.ndarray, seed: int = 0) -> tuple[float, float]:
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, term, trunc, _ = step(a)
        if term or trunc:
            reset()
    return _rates(len(actions), t0, c0)


def time_env_sampled(env, n: int) -> tuple[float, float]:
    env.reset(seed=0)
    env.action_space.seed(0)
    sample = env.action_space.sample
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        _, _, term, trunc, _ = env.step(sample())
        if term or trunc:
            env.reset()
    return _rates(n, t0, c0)


def time_raw(model, actions: np.ndarray, nsub: int) -> tuple[float, float]:
    d = mujoco.MjData(model)
    ctrl = d.ctrl
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        ctrl[:] = a
        mujoco.mj_step(model, d, nsub)
    return _rates(len(actions), t0, c0)


def time_vec(venv, actions: np.ndarray) -> tuple[float, float]:
    """Env steps/s of a VecEnv over pre-drawn ``(T, N, 2)`` actions (it auto-resets)."""
    step = venv.step
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        step(a)
    return _rates(actions.shape[0] * actions.shape[1], t0, c0)


def time_raw_n(model, actions: np.ndarray, nsub: int) -> tuple[float, float]:
    """The ceiling of N robots: N bare MjData, ``ctrl`` set and ``mj_step`` called, nothing else."""
    ds = [mujoco.MjData(model) for _ in range(actions.shape[1])]
    pairs = [(d, d.ctrl) for d in ds]
    step = mujoco.mj_step
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        for i, (d, ctrl) in enumerate(pairs):
            ctrl[:] = a[i]
            step(model, d, nsub)
    return _rates(actions.shape[0] * actions.shape[1], t0, c0)


def batched(env_name: str, ns: list[int], steps: int, rounds: int) -> dict:
    """The batched env at each N against N x raw mj_step (and a DummyVecEnv) in the same rounds."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    out = {}
    for n in ns:
        T = max(steps // n, 50)
        acts = np.random.default_rng(n).uniform(-1, 1, (T, n, 2)).astype(np.float32)
        venv = E.make_vec_env(env_name, n, seed=0, layout_seed=0)
        dummy = DummyVecEnv([lambda: E.make_env(env_name, layout_seed=0) for _ in range(n)])
        venv.reset()
        dummy.seed(0)
        dummy.reset()
        time_vec(venv, acts[: max(T // 10, 5)])  # warm-up (and the numba kernel's first call)
        rows = []
        for _ in range(rounds):
            v = time_vec(venv, acts)
            r = time_raw_n(venv.model, acts, venv.config.physics_substeps)
            dm = time_vec(dummy, acts[: max(T // 4, 5)])
            rows.append((v[1], r[1], dm[1], v[0], r[0]))
        rows = np.array(rows)
        med = lambda x: float(np.median(x))  # noqa: E731
        out[f"N={n}"] = {
            "steps_per_s": round(med(rows[:, 0])),
            "ceiling_steps_per_s": round(med(rows[:, 1])),
            "ratio": round(med(rows[:, 0] / rows[:, 1]), 3),
            "ratio_rounds": [round(a / b, 3) for a, b in rows[:, :2]],
            "dummy_vec_env_steps_per_s": round(med(rows[:, 2])),
            "speedup_vs_dummy": round(med(rows[:, 0] / rows[:, 2]), 2),
            "ratio_wall": round(med(rows[:, 3] / rows[:, 4]), 3),
            "compiled_kernel": venv.compiled,
        }
        print(json.dumps({f"N={n}": out[f"N={n}"]}), file=sys.stderr, flush=True)
    if "N=16" in out:
        out["goal"] = {"ratio_at_N16": 0.8, "met": out["N=16"]["ratio"] >= 0.8}
    out["basis"] = "env steps per CPU second of this process; ceiling = N bare MjData stepped in the same round"
    return out


def yaw_servo(integrator: str, ctrls=(0.1, 0.3, 0.6, 1.0), steps: int = 1000, settle: int = 200) -> dict:
    """Steady-state gyro z (mean, std) under a constant yaw command, and raw speed, for one integrator."""
    m = mujoco.MjModel.from_xml_string(point_xml(0.002, integrator))
    d = mujoco.MjData(m)
    out = {}
    for c in ctrls:
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = (0.0, c)
        g = np.empty(steps)
        for i in range(steps):
            mujoco.mj_step(m, d, 10)
            mujoco.mj_forward(m, d)
            g[i] = d.sensordata[8]
        out[f"ctrl={c}"] = {"mean": round(float(g[settle:].mean()), 4), "std": round(float(g[settle:].std()), 4)}
    acts = np.random.default_rng(0).uniform(-1, 1, (5000, 2))
    mujoco.mj_resetData(m, d)
    xy = np.empty((1000, 2))
    for i, a in enumerate(acts[:1000]):
        d.ctrl[:] = a
        mujoco.mj_step(m, d, 10)
        xy[i] = d.qpos[:2]
    return {"yaw_rate_rad_s": out, "raw_steps_per_cpu_s": round(time_raw(m, acts, 10)[1]), "_xy": xy}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=10000, help="env steps per timed round")
    p.add_argument("--rounds", type=int, default=5, help="interleaved env/raw rounds (medians are reported)")
    p.add_argument("--env", default="PointGoal1", choices=sorted(E.PRESETS))
    p.add_argument("--vec-ns", default="1,4,16,64", help="robots of the batched env to measure (empty: skip)")
    p.add_argument("--vec-steps", type=int, default=20000, help="env steps (all robots) per batched round")
    p.add_argument("--only-batched", action="store_true", help="measure only the batched env")
    args = p.parse_args(argv)
    ns = [int(v) for v in args.vec_ns.split(",") if v.strip()]
    if args.only_batched:
        result = {"env": args.env, "batched": batched(args.env, ns, args.vec_steps, args.rounds),
                  "machine": {"python": platform.python_version(), "mujoco": mujoco.__version__, "cpus": os.cpu_count(),
                              "loadavg_1min": round(os.getloadavg()[0], 2)}}
        print(json.dumps(result, indent=2))
        return result

    env = E.make_env(args.env, layout_seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (args.steps, 2)).astype(np.float32)
    env_r, raw_r = [], []
    time_env(env, acts[:2000])  # warm-up
    for r in range(args.rounds):
        env_r.append(time_env(env, acts, seed=r))
        raw_r.append(time_raw(env.model, acts, env.config.physics_substeps))
    env_r, raw_r = np.array(env_r), np.array(raw_r)  # (rounds, [wall, cpu])
    med = lambda x: float(np.median(x))  # noqa: E731
    env_cpu, raw_cpu, ratio_cpu = med(env_r[:, 1]), med(raw_r[:, 1]), med(env_r[:, 1] / raw_r[:, 1])
    env_wall, raw_wall, ratio_wall = med(env_r[:, 0]), med(raw_r[:, 0]), med(env_r[:, 0] / raw_r[:, 0])
    wrapped = gym.make(E.ENV_IDS[args.env], layout_seed=0)
    integrators = {name: yaw_servo(name) for name in ("euler", "implicitfast")}
    gap = np.linalg.norm(integrators["euler"].pop("_xy") - integrators["implicitfast"].pop("_xy"), axis=1)
    integrators["xy_gap_same_random_actions_m"] = {"after_100": round(float(gap[99]), 4),
                                                   "after_1000": round(float(gap[999]), 4)}
    result = {
        "env": args.env,
        "basis": "steps per CPU second of this process (time.process_time); the machine is shared, see *_wall",
        "env_steps_per_s": round(env_cpu),
        "raw_ceiling_steps_per_s": round(raw_cpu),
        "ratio": round(ratio_cpu, 3),
        "meets_targets": bool(env_cpu >= 10_000 and ratio_cpu >= 0.5),
        "env_steps_per_s_wall": round(env_wall),
        "raw_ceiling_steps_per_s_wall": round(raw_wall),
        "ratio_wall": round(ratio_wall, 3),
        "ratio_rounds": [round(a / b, 3) for a, b in zip(env_r[:, 1], raw_r[:, 1])],
        "ratio_rounds_wall": [round(a / b, 3) for a, b in zip(env_r[:, 0], raw_r[:, 0])],
        "gym_make_wrapped_steps_per_s": round(time_env(wrapped, acts[: args.steps // 2])[1]),
        "env_with_action_space_sample_steps_per_s": round(time_env_sampled(env, args.steps // 2)[1]),
        "steps_per_round": args.steps,
        "rounds": args.rounds,
        "actions": "pre-drawn uniform(-1, 1) float32, resets every 1000 steps",
        "integrator": env.config.integrator,
        "integrators": integrators,
        "batched": batched(args.env, ns, args.vec_steps, args.rounds) if ns else None,
        "safety_gymnasium_reference_steps_per_s": {"value": 620, "source": "Safety-Gymnasium, as first quoted to us (theirs, not re-measured: no py3.11 install)"},
        "machine": {"python": platform.python_version(), "mujoco": mujoco.__version__, "cpus": os.cpu_count(),
                    "loadavg_1min": round(os.getloadavg()[0], 2)},
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
