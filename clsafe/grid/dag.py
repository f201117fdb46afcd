"""The grid as a DAG of tasks: :func:`build_dag` from a profile, and :func:`plan`, the grid in numbers."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from clsafe.grid.costs import load_costs, task_core_seconds
from clsafe.grid.stages import BUILDS, CHAPTER04_UNIFORM_S, STAGES

__all__ = ["Task", "build_dag", "tails", "plan", "format_plan"]


@dataclass(frozen=True)
class Task:
    """One node of the grid: ``stage`` called with ``params``, after every task named in ``deps``.

    Parameters:
        name: unique, readable (``"agent PointGoal1 seed 0 base"``).
        stage: one of :data:`STAGES`.
        params: the stage function's keyword arguments (JSON-able).
        deps: names of the tasks whose artifacts it reads.
        seed: the seed set at the start of the task (its training / learning seed).
        core_seconds: the cost model's estimate (:func:`task_core_seconds`).
    """

    name: str
    stage: str
    params: dict
    deps: tuple[str, ...] = ()
    seed: int = 0
    core_seconds: float = 0.0

    def payload(self, executor: str = "") -> dict:
        return {"name": self.name, "stage": self.stage, "params": self.params, "seed": self.seed,
                "builds": BUILDS[self.stage], "executor": executor}


def build_dag(prof: Mapping[str, Any], costs: Mapping[str, Any] | None = None) -> list[Task]:
    """Every task the chapters of ``prof`` need, dependencies first (thesis Chapter 5's grid).

    Parameters:
        prof: the profile (:func:`clsafe.book.profile`).
        costs: the cost model (:func:`load_costs`; default the committed one) for each task's ``core_seconds``.
    """
    from clsafe import pipeline
    from clsafe.artifacts import config_hash

    costs = load_costs() if costs is None else costs
    envs, seeds = list(prof["envs"]), [int(s) for s in prof["seeds"]]
    tasks: list[Task] = []
    agent_by_key: dict[str, str] = {}

    def add(name, stage, params, deps=(), seed=0):
        tasks.append(Task(name, stage, params, tuple(deps), int(seed), task_core_seconds(stage, params, prof, costs)))
        return name

    def agent(env, seed, variant, overrides, random_baseline=False, sampled_test=False):
        key = config_hash(pipeline.agent_config(prof, env, seed, **overrides))
        if key not in agent_by_key:  # a variant equal to another (z = cost_limit, TRPO steps = total) is one task
            agent_by_key[key] = add(f"agent {env} seed {seed} {variant}", "agent",
                                    dict(env=env, seed=seed, overrides=overrides, random_baseline=random_baseline,
                                         sampled_test=sampled_test), seed=seed)
        return agent_by_key[key]

    base = {(e, s): agent(e, s, "base", {}, True, True) for e in envs for s in seeds}
    for e in envs:  # chapter 01's unconstrained reference (pipeline.unconstrained_agent)
        for s in seeds:
            agent(e, s, "unconstrained", {"agent_kwargs": dict(pipeline.UNCONSTRAINED)}, sampled_test=True)
    last = envs[-1]
    for z in prof["z_sweep"]:  # chapter 01's z sweep
        agent(last, seeds[0], f"z={float(z):g}", {"cost_limit": float(z)})
    for algo in ("PPOLagrangian", "TRPOLagrangian"):  # chapter 01's and 06's PPO/TRPO pair
        for s in seeds:
            agent(last, s, f"{algo} {int(prof['trpo_timesteps'])} steps",
                  {"algo": algo, "total_timesteps": int(prof["trpo_timesteps"])})
    traj = {(e, s): add(f"trajectories {e} seed {s}", "trajectories", dict(env=e, seed=s), [base[e, s]], s)
            for e in envs for s in seeds}
    formula: dict[tuple, str] = {}
    for e in envs:
        for s in seeds:
            for regime, settings in (("trajectories", None), ("uniform", None), ("trajectories", "TRAJECTORY_SETTINGS")):
                deps = [traj[e, s]] if regime == "trajectories" else []
                label = regime + (f" {settings}" if settings else "")
                formula[e, s, regime, settings] = add(f"formula {e} seed {s} {label}", "formula",
                                                      dict(env=e, seed=s, regime=regime, settings=settings), deps, s)
            # chapter 06's formula from the clean trajectories and the cost events of the same test episodes
            add(f"formula {e} seed {s} trajectories + cost events", "formula",
                dict(env=e, seed=s, regime="trajectories", settings=None, negatives=True), [traj[e, s]], s)
    for e in envs:
        for s in seeds:
            for S in prof["sample_sizes"]:
                add(f"whole_area {e} seed {s} S={int(S)}", "whole_area",
                    dict(env=e, seed=s, S=int(S), regime="trajectories"), [traj[e, s]], s)
    add(f"whole_area {envs[0]} seed {seeds[0]} S={CHAPTER04_UNIFORM_S} uniform", "whole_area",
        dict(env=envs[0], seed=seeds[0], S=CHAPTER04_UNIFORM_S, regime="uniform"), [], seeds[0])
    variants = pipeline.second_agent_variants(prof)
    for e in envs:
        for s in seeds:
            for label, kw in variants.items():
                regime = kw.get("formula_regime", "trajectories")
                fkey = (e, s, regime, None)
                if regime == "oracle":  # the true hazards: no formula to learn
                    fdeps = []
                elif kw.get("formula_settings") is not None or fkey not in formula:
                    raise ValueError(f"second agent {label!r} uses a formula the grid does not build; add it to grid.build_dag")
                else:
                    fdeps = [formula[fkey]]
                for k in range(int(prof["second_agent_repeats"])):
                    add(f"second_agent {e} seed {s} {label} run {k}", "second_agent",
                        dict(env=e, seed=s, label=label, repeat=k, kwargs=json.loads(json.dumps(kw))),
                        [base[e, s], traj[e, s], *fdeps], s + pipeline.REPEAT_SEED_STRIDE * k)
    return tasks


def plan(prof: Mapping[str, Any], workers: Sequence[int] = (2, 16, 64), costs: Mapping[str, Any] | None = None) -> dict:
    """The grid of ``prof`` in numbers: tasks and core-hours per stage, the critical path, wall time for N workers.

    The wall time for N workers is given two ways: the bound ``max(critical path, work / N)`` and a
    list-scheduling simulation (longest remaining path first, one task per worker, as the driver runs it).

    Parameters:
        prof: the profile.
        workers: the worker counts to report.
        costs: the cost model (:func:`load_costs`).
    """
    costs = load_costs() if costs is None else costs
    tasks = build_dag(prof, costs)
    tail = tails(tasks)
    stages = {}
    for t in tasks:
        s = stages.setdefault(t.stage, {"tasks": 0, "core_hours": 0.0})
        s["tasks"] += 1
        s["core_hours"] += t.core_seconds / 3600
    work = sum(t.core_seconds for t in tasks)
    cp = max(tail.values())
    path, cur = [], max(tail, key=tail.get)
    while cur:
        path.append(cur)
        nxt = [t.name for t in tasks if cur in t.deps]
        cur = max(nxt, key=lambda n: tail[n]) if nxt else None
    walls = {int(n): {"bound_hours": max(cp, work / n) / 3600, "scheduled_hours": _simulate(tasks, int(n), tail) / 3600}
             for n in workers}
    return {"profile": getattr(prof, "name", "?"), "tasks": len(tasks), "stages": stages, "core_hours": work / 3600,
            "critical_path_hours": cp / 3600, "critical_path": path, "wall": walls, "costs": costs}


def tails(tasks: Sequence[Task]) -> dict[str, float]:
    """Each task's cost plus its longest chain of dependents (the priority of list scheduling)."""
    children: dict[str, list[str]] = {t.name: [] for t in tasks}
    for t in tasks:
        for d in t.deps:
            children[d].append(t.name)
    cost = {t.name: t.core_seconds for t in tasks}
    tail: dict[str, float] = {}
    for t in reversed(tasks):  # tasks are listed dependencies first
        tail[t.name] = cost[t.name] + max((tail[c] for c in children[t.name]), default=0.0)
    return tail


def _simulate(tasks: Sequence[Task], workers: int, tail: Mapping[str, float]) -> float:
    import heapq

    done: set[str] = set()
    started: set[str] = set()
    running: list[tuple[float, str]] = []
    now = 0.0
    while len(done) < len(tasks):
        ready = sorted((t for t in tasks if t.name not in started and all(d in done for d in t.deps)),
                       key=lambda t: -tail[t.name])
        for t in ready[: workers - len(running)]:
            started.add(t.name)
            heapq.heappush(running, (now + t.core_seconds, t.name))
        now, name = heapq.heappop(running)
        done.add(name)
    return now


def format_plan(p: Mapping[str, Any]) -> str:
    """The text ``python -m clsafe.book plan`` prints."""
    c = p["costs"]
    lines = [f"grid of profile {p['profile']}: {p['tasks']} tasks, {p['core_hours']:.1f} core-hours", "",
             f"{'stage':<14}{'tasks':>7}{'core-hours':>12}"]
    for stage in STAGES:
        if stage in p["stages"]:
            s = p["stages"][stage]
            lines.append(f"{stage:<14}{s['tasks']:>7}{s['core_hours']:>12.2f}")
    lines += ["", f"critical path: {p['critical_path_hours']:.2f} h ({' -> '.join(p['critical_path'])})", "",
              f"{'workers':>8}{'max(path, work/N) h':>22}{'list-scheduled h':>19}"]
    for n, w in p["wall"].items():
        lines.append(f"{n:>8}{w['bound_hours']:>22.2f}{w['scheduled_hours']:>19.2f}")
    lines += ["", "cost model (clsafe/grid_costs.json; rates per core, one torch thread):"]
    for k, src in c.get("sources", {}).items():
        lines.append(f"  {k} = {json.dumps(c.get(k))}: {src}")
    return "\n".join(lines)
