"""The tiny grid profile of the grid tests and benchmarks/grid_scaling.py: two environments x two seeds."""

from __future__ import annotations

from clsafe import book

#: Budgets far below smoke: every stage of the grid runs, the numbers mean nothing. The solver timeout is
#: generous, so that no z3 solve hits it: a solve cut off by its wall-clock limit is the one thing that can
#: make two runs differ (clsafe.support.subareas), and the grid tests compare runs bit for bit.
TINY = {"envs": ["PointGoal1", "PointGoal2"], "seeds": [0, 1], "total_timesteps": 1000, "steps_per_epoch": 500,
        "n_envs": 1, "z_sweep": [5.0], "trpo_timesteps": 500, "test_episodes": 3, "sample_sizes": [40],
        "support_hops": 1, "support_timeout": 30.0, "samples_per_area": 20, "score_n": 500,
        "second_agents": [{"label": "P = 0.1", "P": 0.1}], "second_agent_repeats": 1, "agent_workers": 2}


def tiny_profile(name: str = "tiny") -> book.Profile:
    """The smoke profile's knobs with :data:`TINY`'s budgets."""
    return book.Profile(name, {**dict(book.profile("smoke")), **TINY})
