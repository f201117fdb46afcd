"""The test episodes' stage (thesis §4.2.1): a trained agent, or the uniform random baseline, on seeded episodes.

The recorded positions of a test are what :func:`clsafe.pipeline.trajectories` keeps of its clean
episodes. Test episodes use ``TEST_SEED_OFFSET + seed`` (the agent's training seed) so they never
replay training resets.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from clsafe import numerics
from clsafe.artifacts import atomic_write_json
from clsafe.pipeline._common import env_name, save_npz, store
from clsafe.pipeline.agents import AgentRun

__all__ = ["test_agent", "test_config", "test_random", "random_test_config", "percentage_outside", "TEST_SEED_OFFSET",
           "TEST_DETERMINISTIC"]

#: Test episodes of an agent trained with seed ``s`` are seeded ``TEST_SEED_OFFSET + s``.
TEST_SEED_OFFSET = 10_000
#: Test episodes take the policy's mean action (``evaluate(..., deterministic=True)``): the learned behaviour
#: without the exploration noise of training.
#: safety-starter-agents' ``scripts/test_policy.py`` samples the actions of its PPO/TRPO-Lagrangian
#: instead (``load_policy``: "'deterministic' is only a valid option for SAC policies"), and the
#: Lagrangian constrains the stochastic policy; ``test_agent(..., deterministic=False)`` tests that way.
TEST_DETERMINISTIC = True


def test_agent(prof: Mapping[str, Any], run: AgentRun, n_episodes: int | None = None, *, progress: bool = True,
               deterministic: bool = TEST_DETERMINISTIC) -> dict:
    """Test ``run`` on ``n_episodes`` (default: the profile's ``test_episodes``) test episodes (§4.2.1).

    ``deterministic`` (default :data:`TEST_DETERMINISTIC`, True) takes the policy's mean action;
    False samples it (seeded). It is part of the test's artifact key.

    Returns a dict with the per-episode arrays ``EpRet``, ``EpCost``, ``EpLen``, the summary
    (``AverageEpRet``, ``AverageEpCost``, ``PercentageSafe``), ``PercentageOutside`` (where the robot
    went: the share of the recorded test positions, every ``record_every``-th step of every episode,
    outside the layout's placement extents; out there no hazard costs anything) and ``npz``, the
    path of the stored evaluation holding the recorded positions.
    """
    config = test_config(prof, run.hash, run.config["seed"], n_episodes, deterministic=deterministic)
    env, layout_seed = run.config["env"], run.config["layout_seed"]
    if "batch" in config:
        return _tested(prof, config, lambda: (run.model, run.make_vec_env(config["batch"])), progress, env, layout_seed)
    return _tested(prof, config, lambda: (run.model, run.make_env()), progress, env, layout_seed)


def test_config(prof: Mapping[str, Any], agent: str, agent_seed: int, n_episodes: int | None = None, *,
                deterministic: bool = TEST_DETERMINISTIC) -> dict:
    """The config (and so the artifact key) of an agent's test episodes (:func:`test_agent`).

    Args:
        prof: the profile, for its ``test_episodes``, ``record_every`` and ``test_batch``.
        agent: the tested agent's key (``AgentRun.hash``, the hash of its :func:`~clsafe.pipeline.agent_config`).
        agent_seed: the agent's training seed; the episodes are seeded ``TEST_SEED_OFFSET + agent_seed``.
        n_episodes: the number of test episodes; None takes the profile's ``test_episodes``.
        deterministic: take the policy's mean action (True) or sample it, seeded.
    """
    n = int(n_episodes if n_episodes is not None else prof["test_episodes"])
    config = {"stage": "test", "agent": agent, "n_episodes": n, "record_every": int(prof["record_every"]),
              "deterministic": bool(deterministic), "seed": TEST_SEED_OFFSET + int(agent_seed)}
    batch = min(int(prof.get("test_batch", 1)), n)
    if batch > 1:  # batched episodes, each reset from its own seed (clsafe.agents.evaluate): other episodes, another key
        config["batch"] = batch
    return config


def test_random(prof: Mapping[str, Any], env: str, seed: int, n_episodes: int | None = None, *,
                progress: bool = True) -> dict:
    """A uniform random policy (:class:`clsafe.agents.RandomPolicy`) tested like :func:`test_agent`
    on ``env`` / layout ``seed``: the baseline the first agent's AverageEpRet is compared with."""
    from clsafe.agents import RandomPolicy
    from clsafe.envs import make_env

    config = random_test_config(prof, env, seed, n_episodes)

    def policy_and_env():
        env = make_env(config["env"], layout_seed=config["layout_seed"])
        return RandomPolicy(env.action_space, seed=config["seed"]), env

    return _tested(prof, config, policy_and_env, progress, config["env"], config["layout_seed"])


def random_test_config(prof: Mapping[str, Any], env: str, seed: int, n_episodes: int | None = None) -> dict:
    """The config (and so the artifact key) of :func:`test_random`'s episodes on ``env`` / layout ``seed``.

    Args:
        prof: the profile, for its ``test_episodes`` and ``record_every``.
        env: a :data:`clsafe.envs.PRESETS` name.
        seed: the layout seed; the episodes (and the policy's actions) are seeded ``TEST_SEED_OFFSET + seed``.
        n_episodes: the number of test episodes; None takes the profile's ``test_episodes``.
    """
    n = int(n_episodes if n_episodes is not None else prof["test_episodes"])
    return {"stage": "test", "agent": "random", "env": env_name(env), "layout_seed": int(seed), "n_episodes": n,
            "record_every": int(prof["record_every"]), "deterministic": False, "seed": TEST_SEED_OFFSET + int(seed)}


#: The Evaluation fields a stored test may lack (it was written before they were kept): None when absent.
_LATER_FIELDS = ("ep_goals", "cost_positions", "cost_episode", "cost_step", "cost_value")


def _tested(prof, config: dict, model_and_env, progress: bool, env: str, layout_seed: int) -> dict:
    """Build (or load) the test artifact of ``config``: the model of ``model_and_env()`` run on its env
    (``env`` with layout ``layout_seed``, whose placement extents ``PercentageOutside`` is measured against)."""
    def build(out: Path) -> None:
        from clsafe.agents import evaluate

        numerics.check_torch()
        model, env = model_and_env()
        ev = evaluate(model, env, config["n_episodes"], deterministic=config["deterministic"],
                      record_every=config["record_every"], seed=config["seed"], progress_bar=progress)
        save_npz(out / "evaluation.npz", ep_ret=ev.ep_ret, ep_cost=ev.ep_cost, ep_len=ev.ep_len,
                 positions=ev.positions, position_episode=ev.position_episode, position_step=ev.position_step,
                 record_every=np.array(ev.record_every), **{k: getattr(ev, k) for k in _LATER_FIELDS})
        atomic_write_json(out / "summary.json", ev.summary())

    path = store(prof).get_or_build("test", config, build)
    with np.load(path / "evaluation.npz") as z:
        data = {k: z[k] for k in z.files}
    summary = json.loads((path / "summary.json").read_text())
    return {"EpRet": data["ep_ret"], "EpCost": data["ep_cost"], "EpLen": data["ep_len"], **summary,
            "PercentageOutside": percentage_outside(data["positions"], env, layout_seed),
            "npz": path / "evaluation.npz", "hash": path.name, "agent": config["agent"]}


def percentage_outside(positions: np.ndarray, env: str, layout_seed: int) -> float:
    """Percent of ``positions`` outside the placement extents of ``env`` / ``layout_seed`` (NaN for none).

    The world has no walls, and a robot out there pays no cost, so % safe alone can reward running away.
    """
    from clsafe.envs import make_layout
    from clsafe.trajectories import inside_extents

    if not len(positions):
        return float("nan")
    return float(100.0 * np.mean(~inside_extents(positions, make_layout(env, layout_seed).extents)))


def evaluation_from_npz(path: Path):
    """The :class:`clsafe.agents.Evaluation` of a test artifact's ``evaluation.npz``."""
    from clsafe.agents import Evaluation

    with np.load(path) as z:
        pe = z["position_episode"]
        return Evaluation(ep_ret=z["ep_ret"], ep_cost=z["ep_cost"], ep_len=z["ep_len"], positions=z["positions"],
                          position_episode=pe, position_step=z["position_step"],
                          position_ep_cost=z["ep_cost"][pe] if len(pe) else np.zeros(0),
                          record_every=int(z["record_every"]),
                          **{k: (z[k] if k in z.files else None) for k in _LATER_FIELDS})
