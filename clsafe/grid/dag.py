"""The grid as a DAG of tasks: :func:`build_dag` from a profile, and :func:`plan`, the grid in numbers."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from clsafe.grid.costs import load_costs, task_core_seconds
from clsafe.grid.stages import BUILDS, STAGES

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

    One task per :class:`~clsafe.pipeline.needs.Need` of :func:`clsafe.pipeline.needs.book_needs` (the chapters'
    stage calls, declared once), named after it, with the tasks whose artifacts it reads as its ``deps``.

    Parameters:
        prof: the profile (:func:`clsafe.book.profile`).
        costs: the cost model (:func:`load_costs`; default the committed one) for each task's ``core_seconds``.
    """
    from clsafe import pipeline
    from clsafe.artifacts import config_hash
    from clsafe.pipeline.needs import book_needs

    costs = load_costs() if costs is None else costs
    tasks: list[Task] = []
    by_agent_key: dict[str, str] = {}
    traj: dict[tuple, str] = {}
    formula: dict[tuple, str] = {}

    def add(need, params, deps=(), seed=0):
        name = f"{need.stage} {params['env']} seed {params['seed']}" + (f" {need.label}" if need.label else "")
        tasks.append(Task(name, need.stage, params, tuple(deps), int(seed),
                          task_core_seconds(need.stage, params, prof, costs)))
        return name

    def base(e, s):
        return by_agent_key[config_hash(pipeline.agent_config(prof, e, s))]

    for need in book_needs(prof):
        p = need.params
        e, s = p["env"], p["seed"]
        if need.stage == "agent":
            key = config_hash(pipeline.agent_config(prof, e, s, **p["overrides"]))
            if key not in by_agent_key:  # a variant equal to another (z = cost_limit, TRPO steps = total) is one task
                by_agent_key[key] = add(need, dict(p), seed=s)
        elif need.stage == "trajectories":
            traj[e, s] = add(need, dict(p), [base(e, s)], s)
        elif need.stage == "formula":
            name = add(need, dict(p), [traj[e, s]] if p["regime"] == "trajectories" else [], s)
            # a second agent's formula_regime "cost_events" is the formula learned with the cost events
            formula[e, s, "cost_events" if p.get("negatives") else p["regime"], p["settings"]] = name
        elif need.stage == "whole_area":
            add(need, dict(p), [traj[e, s]] if p["regime"] == "trajectories" else [], s)
        elif need.stage == "second_agent":
            kw = p["kwargs"]
            regime = kw.get("formula_regime", "trajectories")
            fkey = (e, s, regime, None)
            if regime == "oracle":  # the true hazards: no formula to learn
                fdeps = []
            elif kw.get("formula_settings") is not None or fkey not in formula:
                raise ValueError(f"second agent {p['label']!r} uses a formula the grid does not build; add it to "
                                 "clsafe.pipeline.needs.book_needs")
            else:
                fdeps = [formula[fkey]]
            add(need, dict(p, kwargs=json.loads(json.dumps(kw))), [base(e, s), traj[e, s], *fdeps],
                s + pipeline.REPEAT_SEED_STRIDE * int(p["repeat"]))
        elif need.stage == "shielded_test":  # the first agent, its trajectories (d_s) and the shield's formula
            fdeps = [] if p["formula_regime"] == "oracle" else [formula[e, s, p["formula_regime"], None]]
            add(need, dict(p), [base(e, s), traj[e, s], *fdeps], s)
        else:
            raise ValueError(f"need of unknown stage {need.stage!r}; the stages are {STAGES}")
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
