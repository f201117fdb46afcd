"""What each task of the grid runs: the very pipeline function a chapter calls, with the stage's arguments.

A task's stage is a pure function of its config, so every artifact has the key it has in a chapter and the
result does not depend on the executor. :data:`BUILDS` says which artifact kinds each stage may build;
anything else it needs comes from its dependencies.
"""

from __future__ import annotations

__all__ = ["STAGES", "BUILDS", "STAGE_FUNCTIONS"]

STAGES = ("agent", "trajectories", "formula", "whole_area", "second_agent", "shielded_test")
#: The artifact kinds each stage may build (anything else it needs must come from its dependencies).
BUILDS = {"agent": ("agent", "test"), "trajectories": ("trajectories",), "formula": ("formula",),
          "whole_area": ("whole_area",), "second_agent": ("agent", "test"), "shielded_test": ("shielded_test",)}


def _stage_agent(prof, env: str, seed: int, overrides: dict, random_baseline: bool, sampled_test: bool = False) -> None:
    from clsafe import pipeline

    run = pipeline.first_agent(prof, env, seed, **overrides)
    pipeline.test_agent(prof, run, progress=False)
    if sampled_test:  # chapter 01's test of the policy the Lagrangian constrains: sampled actions
        pipeline.test_agent(prof, run, progress=False, deterministic=False)
    if random_baseline:
        pipeline.test_random(prof, env, seed, progress=False)


def _stage_trajectories(prof, env: str, seed: int) -> None:
    from clsafe import pipeline

    pipeline.trajectories(prof, env, seed)


def _settings(name: str | None):
    if name is None:
        return None
    from clsafe import support

    return getattr(support, name)


def _one_worker(prof):
    return prof.with_knobs(support_workers=1)


def _stage_formula(prof, env: str, seed: int, regime: str, settings: str | None, negatives: bool = False) -> None:
    from clsafe import pipeline

    if negatives and not pipeline.has_cost_events(prof, env, seed):  # chapter 06 skips such an agent
        return
    pipeline.learn_formula_for(_one_worker(prof), env, seed, regime=regime, settings=_settings(settings),
                               negatives=bool(negatives), progress=False)


def _stage_whole_area(prof, env: str, seed: int, S: int, regime: str) -> None:
    from clsafe import pipeline

    if regime == "trajectories" and not pipeline.fits(pipeline.trajectories(prof, env, seed), S):
        return  # chapters 03 and 07 skip an S the clean positions cannot fill
    pipeline.learn_whole_area(prof, env, seed, int(S), regime=regime, progress=False)


def _stage_second_agent(prof, env: str, seed: int, label: str, repeat: int, kwargs: dict) -> None:
    from clsafe import pipeline

    run = pipeline.second_agent(prof, env, seed, repeat=int(repeat), **kwargs)
    pipeline.test_agent(prof, run, progress=False)


def _stage_shielded_test(prof, env: str, seed: int, formula_regime: str) -> None:
    from clsafe import pipeline

    if formula_regime == "cost_events" and not pipeline.has_cost_events(prof, env, seed):  # no such formula
        return
    pipeline.shielded_test(prof, env, seed, formula_regime=formula_regime, progress=False)


#: Stage -> the function a task of it runs, ``fn(prof, **params)`` (the worker's :func:`clsafe.grid.run_task`, and the
#: driver's look-up of what is in the store already).
STAGE_FUNCTIONS = {"agent": _stage_agent, "trajectories": _stage_trajectories, "formula": _stage_formula,
                   "whole_area": _stage_whole_area, "second_agent": _stage_second_agent,
                   "shielded_test": _stage_shielded_test}
