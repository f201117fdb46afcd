"""Overhead of the neighbourhood penalty on training speed (thesis §5.3 reports +10-15%).

Trains plain SB3 PPO on Env-3 (PointGoal3, the largest formula) for a short budget,
with and without :class:`clsafe.penalty.VecNeighbourhoodPenalty`, in the same run,
alternating the order over ``--repeats`` rounds, and prints one JSON object:

* ``train_steps_per_s_without`` / ``train_steps_per_s_with``: median env steps per
  second of ``PPO.learn`` (DummyVecEnv, ``--n-envs`` envs), and their ``ratio``;
  ``ratio_best`` compares the fastest run of each arm (timeit's rule: on a shared
  machine the fastest run is the least disturbed one); ``ratio_cpu`` compares the
  median steps per second of *process CPU time*, which other processes on a
  shared machine disturb least, and ``meets_target`` is ``ratio_cpu >= 0.95``;
* ``rollout_*``: the same comparison for stepping the VecEnv with random actions
  only (no learning), where the overhead is most visible;
* ``formula_call_us``: one call of the formula itself on ``n_envs * 32`` points;
  ``stacked_call_us``: the same formula as :class:`StackedCNF` (one matmul);
  ``scorer_step_us``: ``NeighbourhoodScorer.unsafe_counts`` on ``n_envs`` robots;
  ``scorer_list_step_us``: ``unsafe_count_list``, the call the wrappers make each
  step (with a compiled formula: a grid-cell lookup, or a cell-restricted bitmask
  formula, :mod:`clsafe.penalty._compiled`); ``decided_share``: the share of uniform
  robot positions over the extents whose cell needs no evaluation.

Measured (shared 2-core machine, ``--timesteps 8192 --repeats 3``, Env-3): training
ratio 0.977 wall / 0.970 CPU, and 0.987 / 0.971 in a second run (was 0.847 before
the cell lookup); the rollout-only ratio is lower (0.81-0.83): random-action robots
wander through many cells, and each MIXED cell's restricted formula is built on
first visit (~0.1 ms).

The formula has 16 sub-areas (a 4 x 4 grid over the extents, as Algorithm 4 gives
for Env-3, §5.2.1) x 4 clauses x 4 halfspaces: each clause excludes one square
"hazard" of its area, the shape a learned Env-3 formula has (§5.2). It is a real
``clsafe.support.Formula`` when that module is importable, else a numpy CNF
evaluator stand-in (``formula_source`` says which). Likewise the env is
``clsafe.envs.make_env("PointGoal3")`` when it exists, else a labelled stand-in.

Usage: ``python benchmarks/penalty_overhead.py [--timesteps 4096] [--repeats 2]``.
Numbers on a shared machine are noisy; compare only numbers from the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import clsafe  # noqa: E402,F401  (first: it pins the kernels before numpy and torch load theirs)
import numpy as np  # noqa: E402

EXTENTS = (-2.5, -2.5, 2.5, 2.5)  # Env-3 placement extents (thesis Table 5.1)


# ------------------------------------------------------------------------------ formula
def formula_parts(seed: int = 0, grid: int = 4, clauses: int = 4, hazard_half: float = 0.2):
    """``grid**2`` areas, each with ``clauses`` clauses of 4 halfspaces (one square each)."""
    rng = np.random.default_rng(seed)
    x0, y0, x1, y1 = EXTENTS
    w, h = (x1 - x0) / grid, (y1 - y0) / grid
    parts = []
    for i in range(grid):
        for j in range(grid):
            area = (x0 + i * w, y0 + j * h, x0 + (i + 1) * w, y0 + (j + 1) * h)
            rows, cls = [], []
            for _ in range(clauses):
                cx = rng.uniform(area[0], area[2])
                cy = rng.uniform(area[1], area[3])
                s = hazard_half * rng.uniform(0.8, 1.2)
                base = len(rows)
                # outside the square: x <= cx - s  OR  -x <= -(cx + s)  OR  y <= cy - s  OR  -y <= -(cy + s)
                rows += [(1.0, 0.0, cx - s), (-1.0, 0.0, -(cx + s)), (0.0, 1.0, cy - s), (0.0, -1.0, -(cy + s))]
                cls.append(tuple(range(base, base + 4)))
            parts.append((area, np.array(rows), tuple(cls)))
    return parts


class StackedCNF:
    """A union-of-area CNF over halfspaces evaluated with one matmul (Eq. 5.2).

    All halfspaces of all areas are stacked into ``A (H, 2)``, ``b (H,)``; clauses of
    equal width are a reshape, so a call is: one ``(N, 2) @ (2, H)`` matmul, one
    comparison, an ``any`` over literals, an ``all`` over clauses, the area boxes, an
    ``any`` over areas. Used as the stand-in formula when ``clsafe.support`` is
    missing, and to show what a fast ``Formula.__call__`` looks like.
    """

    variables = ("x", "y")

    def __init__(self, parts):
        widths = {len(c) for _, _, cls in parts for c in cls}
        n_cls = {len(cls) for _, _, cls in parts}
        if len(widths) != 1 or len(n_cls) != 1:
            raise ValueError("StackedCNF needs equal clause widths and clause counts per area")
        self.m, self.k, self.l = len(parts), n_cls.pop(), widths.pop()
        A, b = [], []
        for _, hs, cls in parts:
            for c in cls:
                for idx in c:
                    A.append(hs[idx, :2])
                    b.append(hs[idx, 2])
        self.A = np.ascontiguousarray(np.array(A).T)  # (2, H)
        self.b = np.array(b)
        self.lo = np.array([a[:2] for a, _, _ in parts])  # (M, 2)
        self.hi = np.array([a[2:] for a, _, _ in parts])

    def __call__(self, p: np.ndarray) -> np.ndarray:
        lit = (p @ self.A <= self.b).reshape(len(p), self.m, self.k, self.l)
        cnf = lit.any(axis=3).all(axis=2)  # (N, M)
        inside = ((p[:, None, :] >= self.lo) & (p[:, None, :] <= self.hi)).all(axis=2)
        return (cnf & inside).any(axis=1)


def build_formula(seed: int = 0):
    parts = formula_parts(seed)
    try:
        from clsafe.support.formula import Formula, Part  # the real chi-hat, when it has landed
    except Exception:
        return StackedCNF(parts), "stand-in: numpy CNF evaluator (clsafe.support.Formula not importable)"
    f = Formula(tuple(Part(area, hs, cls) for area, hs, cls in parts))
    return f, "clsafe.support.Formula"


# ------------------------------------------------------------------------------ env
def env_factory(seed: int):
    try:
        from clsafe.envs import make_env

        make_env("PointGoal3", layout_seed=0).close()
        return (lambda: make_env("PointGoal3", layout_seed=0)), "clsafe.envs.make_env('PointGoal3', layout_seed=0)"
    except Exception as exc:  # the real env has not landed yet
        reason = type(exc).__name__
    import gymnasium as gym

    class StandIn(gym.Env):
        """60-dim observations, 2-D actions, info with robot_xy and cost; numpy only (no physics)."""

        def __init__(self):
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (60,), np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.xy, self.t = self.np_random.uniform(-2, 2, 2), 0
            return np.zeros(60, np.float32), {"robot_xy": self.xy.copy()}

        def step(self, a):
            self.xy = np.clip(self.xy + 0.02 * np.asarray(a, float), -3, 3)
            self.t += 1
            return (np.full(60, self.xy[0], np.float32), 0.0, False, self.t >= 1000,
                    {"robot_xy": self.xy.copy(), "cost": 0.0})

    return StandIn, f"stand-in numpy env (clsafe.envs not ready: {reason})"


# ------------------------------------------------------------------------------ measurement
VEC = {"kind": "dummy"}  # "native": the batched env the book trains on (--vec native)
ALGO = {"name": "ppo"}  # "ppo_lag": the book's PPO-Lagrangian (--algo ppo_lag)


def make_venv(make, n_envs, seed, formula, d_s, penalised):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from clsafe.penalty import VecNeighbourhoodPenalty

    if VEC["kind"] == "native":
        from clsafe.envs import make_vec_env

        venv = make_vec_env("PointGoal3", n_envs, seed=seed, layout_seed=seed)
    else:
        venv = DummyVecEnv([make for _ in range(n_envs)])
        venv.seed(seed)
    if penalised:
        venv = VecNeighbourhoodPenalty(venv, formula, d_s, P=0.1)
    return venv


def time_training(make, n_envs, seed, formula, d_s, penalised, timesteps, n_steps):
    from stable_baselines3 import PPO

    venv = make_venv(make, n_envs, seed, formula, d_s, penalised)
    if ALGO["name"] == "ppo_lag":  # the book's settings: batch 1000, target_kl 0.02
        from clsafe.agents import PPOLagrangian

        model = PPOLagrangian("MlpPolicy", venv, n_steps=n_steps, batch_size=1000, target_kl=0.02, seed=seed)
    else:
        model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=64, seed=seed, device="cpu", verbose=0)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=timesteps)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    venv.close()
    return model.num_timesteps / dt, model.num_timesteps / dc


def time_rollout(make, n_envs, seed, formula, d_s, penalised, steps):
    venv = make_venv(make, n_envs, seed, formula, d_s, penalised)
    venv.reset()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps, n_envs, 2)).astype(np.float32)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        venv.step(a)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    venv.close()
    return steps * n_envs / dt, steps * n_envs / dc


def time_call(f, pts, reps=2000):
    f(pts)
    t0 = time.perf_counter()
    for _ in range(reps):
        f(pts)
    return (time.perf_counter() - t0) / reps * 1e6


def decided_share(scorer, seed: int, n: int = 20000):
    """Share of uniform positions over the extents in grid cells decided without evaluation (None if not compiled)."""
    around = getattr(scorer, "_around", None)
    if around is None:
        return None
    from clsafe.penalty._compiled import MIXED

    x0, y0, x1, y1 = EXTENTS
    xy = np.random.default_rng(seed + 1).uniform((x0, y0), (x1, y1), size=(n, 2))
    return round(float(np.mean(np.array(around.cell_status(xy)) != MIXED)), 4)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timesteps", type=int, default=4096, help="PPO env steps per training measurement")
    ap.add_argument("--n-steps", type=int, default=1024, help="PPO rollout length per env")
    ap.add_argument("--rollout-steps", type=int, default=3000, help="VecEnv steps per rollout measurement")
    ap.add_argument("--n-envs", type=int, default=1, help="DummyVecEnv size (book profiles use 1)")
    ap.add_argument("--repeats", type=int, default=2, help="alternating rounds; medians are reported")
    ap.add_argument("--d-s", type=float, default=0.02, help="step distance (only moves the neighbours)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--algo", default="ppo", choices=("ppo", "ppo_lag"),
                    help="ppo: plain SB3 PPO (batch 64); ppo_lag: the book's PPO-Lagrangian (batch 1000, target_kl 0.02)")
    ap.add_argument("--vec", default="dummy", choices=("dummy", "native"),
                    help="dummy: a DummyVecEnv of gym envs; native: the batched PointGoal3 env the book trains on")
    ap.add_argument("--formula", default=None,
                    help="an SMT-LIB formula (e.g. a PointGoal3 formula from the book's store) instead of the synthetic one")
    args = ap.parse_args(argv)
    ALGO["name"], VEC["kind"] = args.algo, args.vec

    import torch

    torch.set_num_threads(1)
    formula, formula_source = build_formula(args.seed)
    if args.formula:
        from clsafe.support import smtlib

        with open(args.formula) as fh:
            formula, formula_source = smtlib.loads(fh.read()), f"smtlib: {args.formula}"
    make, env_source = env_factory(args.seed)
    stacked = StackedCNF(formula_parts(args.seed))

    pts = np.random.default_rng(args.seed).uniform(-2.5, 2.5, size=(args.n_envs * 32, 2))
    agree = bool(np.array_equal(formula(pts), stacked(pts))) if not args.formula else None
    from clsafe.penalty import NeighbourhoodScorer

    scorer = NeighbourhoodScorer(formula, args.d_s)
    xy = pts[: args.n_envs]

    train = {False: [], True: []}
    roll = {False: [], True: []}
    for r in range(args.repeats):
        order = (False, True) if r % 2 == 0 else (True, False)
        for pen in order:
            roll[pen].append(time_rollout(make, args.n_envs, args.seed, formula, args.d_s, pen, args.rollout_steps))
        for pen in order:
            train[pen].append(time_training(make, args.n_envs, args.seed, formula, args.d_s, pen,
                                            args.timesteps, args.n_steps))
    wall = {k: [w for w, _ in v] for k, v in train.items()}
    cpu = {k: [c for _, c in v] for k, v in train.items()}
    rwall = {k: [w for w, _ in v] for k, v in roll.items()}
    rcpu = {k: [c for _, c in v] for k, v in roll.items()}
    med = {k: statistics.median(v) for k, v in wall.items()}
    rmed = {k: statistics.median(v) for k, v in rwall.items()}
    best = {k: max(v) for k, v in wall.items()}  # timeit's rule: the fastest run is the least disturbed
    cmed = {k: statistics.median(v) for k, v in cpu.items()}
    rcmed = {k: statistics.median(v) for k, v in rcpu.items()}
    out = {
        "benchmark": "penalty_overhead",
        "env": env_source if args.vec == "dummy" else "clsafe.envs.make_vec_env('PointGoal3', n_envs, layout_seed=seed)",
        "formula_source": formula_source,
        "formula": ({"areas": 16, "clauses_per_area": 4, "halfspaces_per_clause": 4} if not args.formula
                    else {"parts": len(formula.parts)}),
        "algo": {"ppo": "SB3 PPO (plain)", "ppo_lag": "PPOLagrangian (book settings)"}[args.algo] + ", "
                + {"dummy": "DummyVecEnv", "native": "batched PointGoal3 env"}[args.vec],
        "n_envs": args.n_envs,
        "timesteps": args.timesteps,
        "repeats": args.repeats,
        "train_steps_per_s_without": round(med[False], 1),
        "train_steps_per_s_with": round(med[True], 1),
        "ratio": round(med[True] / med[False], 4),
        "ratio_best": round(best[True] / best[False], 4),
        "train_cpu_steps_per_s_without": round(cmed[False], 1),
        "train_cpu_steps_per_s_with": round(cmed[True], 1),
        "ratio_cpu": round(cmed[True] / cmed[False], 4),
        "target_ratio": 0.95,
        "meets_target": bool(cmed[True] / cmed[False] >= 0.95),
        "rollout_steps_per_s_without": round(rmed[False], 1),
        "rollout_steps_per_s_with": round(rmed[True], 1),
        "rollout_ratio": round(rmed[True] / rmed[False], 4),
        "rollout_ratio_cpu": round(rcmed[True] / rcmed[False], 4),
        "penalty_compiled_formula": scorer.compiled,
        "formula_call_us": round(time_call(formula, pts), 2),
        "stacked_call_us": round(time_call(stacked, pts), 2),
        "scorer_step_us": round(time_call(scorer.unsafe_counts, xy), 2),
        "scorer_list_step_us": round(time_call(scorer.unsafe_count_list, [tuple(map(float, p)) for p in xy]), 2),
        "decided_share": decided_share(scorer, args.seed),
        "stacked_agrees_with_formula": agree,
        "raw": {"train_wall_without": wall[False], "train_wall_with": wall[True],
                "train_cpu_without": cpu[False], "train_cpu_with": cpu[True],
                "rollout_wall_without": rwall[False], "rollout_wall_with": rwall[True]},
        "note": "measured on a shared, contended CPU; compare only within one run",
    }
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
