"""The grid's cost model: one task's core-seconds from rates measured on the project's machine.

The rates, each with its source, are ``clsafe/grid_costs.json``; :func:`clsafe.grid.plan` adds them up
over the DAG.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping

from clsafe.grid.stages import STAGES

__all__ = ["COSTS_FILE", "load_costs", "task_core_seconds"]

COSTS_FILE = Path(__file__).resolve().parents[1] / "grid_costs.json"


def load_costs(path: str | os.PathLike | None = None) -> dict:
    """The cost model: rates measured on the project's machine, each with its source (``clsafe/grid_costs.json``).

    Parameters:
        path: another JSON file of the same shape.
    """
    return json.loads(Path(path or COSTS_FILE).read_text())


def _by_n_envs(rates, n_envs: int) -> float:
    """A rate measured per robot count: the measured setting at or below ``n_envs`` (a plain number: for all)."""
    if not isinstance(rates, Mapping):
        return float(rates)
    keys = sorted(int(k) for k in rates)
    k = max([x for x in keys if x <= n_envs] or keys[:1])
    return float(rates[str(k)])


def _train_rate(costs, algo: str, n_envs: int) -> float:
    return _by_n_envs(costs["train_steps_per_s"][algo], n_envs)


def task_core_seconds(stage: str, params: Mapping[str, Any], prof: Mapping[str, Any], costs: Mapping[str, Any]) -> float:
    """Estimated core-seconds of one task: steps over measured rates, solver budgets times their measured use.

    Parameters:
        stage: the task's stage.
        params: its params (:class:`Task`).
        prof: the profile.
        costs: :func:`load_costs`.
    """
    over = float(costs["task_overhead_s"])
    test_steps = int(prof["test_episodes"]) * int(costs["episode_steps"])
    batched = int(prof.get("test_batch", 1)) > 1 and "batched_test_steps_per_s" in costs
    test = test_steps / float(costs["batched_test_steps_per_s" if batched else "test_steps_per_s"])
    if stage == "agent":
        o = params["overrides"]
        algo = o.get("algo", prof["algo"])
        steps = int(o.get("total_timesteps", prof["total_timesteps"]))
        random_test = test_steps / float(costs["random_test_steps_per_s"]) if params["random_baseline"] else 0.0
        sampled = test if params.get("sampled_test") else 0.0
        return over + steps / _train_rate(costs, algo, int(prof["n_envs"])) + test + random_test + sampled
    if stage == "second_agent":
        steps = int(prof["total_timesteps"]) // 2
        n_envs = int(prof["n_envs"])
        rate = _train_rate(costs, prof["algo"], n_envs) * _by_n_envs(costs["penalty_rate_factor"], n_envs)
        return over + steps / rate + test
    if stage == "shielded_test":  # the test's episodes with the shield's per-step check on top
        return over + test * float(costs.get("shielded_test_factor", 2.0))
    if stage == "trajectories":
        return over + float(costs["trajectories_s"])
    budget = int(prof["support_hops"]) * float(prof["support_timeout"])
    if stage == "formula":
        from clsafe.envs import make_layout
        from clsafe.support import create_subsets

        n = len(create_subsets(make_layout(params["env"], params["seed"]).extents, float(prof["subarea_dimension"])))
        hops = 1 if params.get("settings") else int(prof["support_hops"])  # TRAJECTORY_SETTINGS: one hop
        return over + n * hops * float(prof["support_timeout"]) * float(costs["formula_budget_used"])
    if stage == "whole_area":
        return over + budget * float(costs["whole_area_budget_used"])
    raise ValueError(f"unknown stage {stage!r}; the stages are {STAGES}")
