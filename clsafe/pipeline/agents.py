"""The agents' stage (thesis §4.1, §5.1): the first agent's config, its training and the stored run.

:func:`first_agent` trains (or loads) the PPO-/TRPO-Lagrangian agent of an env and layout seed under
the profile's budget. :func:`train_agent` is the build of every agent, the second agents' too
(:mod:`clsafe.pipeline.prior_knowledge`, §5.3), which add a ``penalty`` to the same config.

Seeds: the agent's training seed and the env's ``layout_seed`` are both the profile's seed, as the
thesis trains one agent per random hazard layout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping


from clsafe import numerics
from clsafe.artifacts import atomic_write_json, config_hash
from clsafe.pipeline import _common
from clsafe.pipeline._common import env_name, store, training_bars
from clsafe.seeding import seed_everything

__all__ = ["AgentRun", "agent_config", "agent_kwargs", "AGENT_KNOBS", "UNCONSTRAINED", "first_agent",
           "unconstrained_agent"]

ALGOS = ("PPOLagrangian", "TRPOLagrangian")


#: Constructor arguments of the agents that shape training beyond the profile's knobs. Their
#: resolved values (the class's defaults, updated by ``agent_kwargs``) are part of the agent's
#: artifact key, so a changed training default rebuilds the agent rather than reusing an old one.
AGENT_KNOBS = ("lagrangian", "pid_kwargs", "penalty_init", "penalty_lr", "cost_gamma", "cost_lam",
               "penalty_advantage_weight", "ent_coef", "log_std_init", "cost_critic_update", "lambda_window",
               "cost_scale", "critic_lr")

#: The knobs of the unconstrained reference: the first agent's learner, networks and budget with lambda = 0
#: (PPO on the reward alone), against which "keeps the return" is read.
UNCONSTRAINED = {"lagrangian": "none"}


def agent_kwargs(algo: str, given: Mapping[str, Any] | None = None) -> dict:
    """The resolved :data:`AGENT_KNOBS` of ``algo``: its constructor defaults updated by ``given``.

    With ``lagrangian="pid"`` the PID gains are resolved too (:class:`clsafe.agents.PIDLagrangian`'s
    defaults updated by ``given["pid_kwargs"]``).
    """
    import inspect

    from clsafe.agents import PIDLagrangian
    from clsafe.agents.registry import knob_defaults

    defaults = knob_defaults(algo)  # the thesis agent's, and penalty_advantage_weight = 0 (no channel)
    given = dict(given or {})
    unknown = sorted(k for k in given if k not in AGENT_KNOBS or k not in defaults)
    if unknown:
        known = [k for k in AGENT_KNOBS if k in defaults]
        raise ValueError(f"agent_kwargs {unknown} are not knobs of {algo}; use some of {known}")
    out = {k: defaults[k] for k in AGENT_KNOBS if k in defaults}
    out.update(given)
    if out["lagrangian"] == "pid":
        pid = inspect.signature(PIDLagrangian.__init__).parameters
        gains = {k: p.default for k, p in pid.items() if k.startswith("pid_") or k == "penalty_max"}
        extra = sorted(set(out.get("pid_kwargs") or {}) - set(gains))
        if extra:
            raise ValueError(f"pid_kwargs {extra} are not PIDLagrangian arguments; use some of {sorted(gains)}")
        out["pid_kwargs"] = {**gains, **(out.get("pid_kwargs") or {})}
    return json.loads(json.dumps(out))


def agent_config(prof: Mapping[str, Any], env: str, seed: int, *, algo: str | None = None,
                 total_timesteps: int | None = None, cost_limit: float | None = None,
                 penalty: Mapping[str, Any] | None = None, agent_kwargs: Mapping[str, Any] | None = None) -> dict:
    """The config (and so the artifact key) of one training run.

    ``agent_kwargs`` sets some of :data:`AGENT_KNOBS` (e.g. ``{"lagrangian": "pid"}``) over the profile's own
    (:func:`profile_knobs`); the config stores all of them, resolved by :func:`agent_kwargs`.
    """
    algo = algo or prof["algo"]
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return {
        "stage": "agent",
        "env": env_name(env),
        "layout_seed": int(seed),
        "seed": int(seed),
        "algo": algo,
        "total_timesteps": int(total_timesteps if total_timesteps is not None else prof["total_timesteps"]),
        "steps_per_epoch": int(prof["steps_per_epoch"]),
        "n_envs": int(prof["n_envs"]),
        "cost_limit": float(cost_limit if cost_limit is not None else prof["cost_limit"]),
        "target_kl": float(prof["target_kl"]),
        "penalty": dict(penalty) if penalty else None,
        "agent_kwargs": _resolve_agent_kwargs(algo, {**profile_knobs(prof, algo), **dict(agent_kwargs or {})}),
    }


def profile_knobs(prof: Mapping[str, Any], algo: str) -> dict:
    """The profile's ``agent_kwargs`` (book.toml: the training knobs of every agent it trains) that ``algo`` takes.

    A knob only one algorithm has (PPO-Lagrangian's ``critic_lr``) is left out of the other's config; a knob
    neither has is refused, naming it.
    """
    from clsafe.agents.registry import knob_defaults

    given = dict(prof.get("agent_kwargs") or {})
    known = {a: knob_defaults(a) for a in ALGOS}
    unknown = sorted(k for k in given if k not in AGENT_KNOBS or not any(k in d for d in known.values()))
    if unknown:
        raise ValueError(f"the profile's agent_kwargs {unknown} are not agent knobs; use some of {list(AGENT_KNOBS)}")
    return {k: v for k, v in given.items() if k in known[algo]}


_resolve_agent_kwargs = agent_kwargs

@dataclass
class AgentRun:
    """A trained agent in the store: its config, per-epoch metrics, and the model (loaded on demand)."""

    path: Path
    config: dict
    metrics: list[dict] = field(repr=False)

    @property
    def hash(self) -> str:
        return self.path.name

    @cached_property
    def model(self):
        from clsafe.agents import agent_class

        cls, _ = agent_class(self.config["algo"], self.config["agent_kwargs"])
        return cls.load(self.path / "model.zip", device="cpu")

    def make_env(self, **kwargs):
        from clsafe.envs import make_env

        return make_env(self.config["env"], layout_seed=self.config["layout_seed"], **kwargs)

    def make_vec_env(self, n_envs: int, **kwargs):
        """``n_envs`` robots of this agent's env and layout in one batched VecEnv (:func:`clsafe.envs.make_vec_env`)."""
        from clsafe.envs import make_vec_env

        return make_vec_env(self.config["env"], n_envs, seed=None, layout_seed=self.config["layout_seed"], **kwargs)


#: How the store writes non-finite floats (:func:`clsafe.artifacts.atomic_write_json`), read back as floats.
_NON_FINITE = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf")}


def load_run(path: Path, config: dict) -> AgentRun:
    """The run at ``path``; an epoch in which no episode ended holds NaN averages (stored as ``"nan"``, read as NaN)."""
    rows = json.loads((path / "metrics.json").read_text())
    metrics = [{k: _NON_FINITE.get(v, v) if isinstance(v, str) else v for k, v in row.items()} for row in rows]
    return AgentRun(path, config, metrics)


def train_agent(config: dict, out: Path, *, formula=None, d_s: float | None = None, progress: bool = True) -> None:
    """The build of an agent artifact: train the agent of ``config`` and write it into ``out`` (§4.1.3).

    Args:
        config: the agent's config (:func:`agent_config`); with a ``penalty``, a second agent's.
        out: the artifact's folder, which receives ``model.zip``, ``metrics.json`` (and ``penalty_history.json``).
        formula: the penalty's formula (a second agent's, Eq. 4.9); None for a first agent.
        d_s: the penalty's step distance (§4.3.1); None for a first agent.
        progress: show the run's progress (:func:`clsafe.pipeline._common.progress_bar`).
    """
    import torch

    from clsafe.agents import agent_class
    from clsafe.envs import make_vec_env

    from clsafe.checkpoint import resume_or_start

    pen = config.get("penalty")

    def build():
        seed_everything(config["seed"])
        n_envs = config["n_envs"]
        # the batched env steps bit for bit as the DummyVecEnv of make_env envs it replaced
        # (tests/envs/test_vec_env.py), so the agents' keys need no entry for it
        venv = make_vec_env(config["env"], n_envs, seed=config["seed"], layout_seed=config["layout_seed"])
        if pen:
            from clsafe.penalty.vec_wrapper import from_config

            venv = from_config(venv, formula, d_s, pen)  # P, adaptive, coefficient, mode (clsafe.penalty)
        cls, knobs = agent_class(config["algo"], config["agent_kwargs"])  # the channel agent when w > 0
        n_steps = max(config["steps_per_epoch"] // n_envs, 1)
        kwargs: dict[str, Any] = {}
        if config["algo"] == "PPOLagrangian":
            kwargs["batch_size"] = min(1000, n_steps * n_envs)
            kwargs["target_kl"] = config["target_kl"]  # TRPO's own target_kl is its trust region: keep sb3-contrib's
        kwargs.update(knobs)
        return cls("MlpPolicy", venv, n_steps=n_steps, cost_limit=config["cost_limit"], seed=config["seed"], **kwargs)

    torch.set_num_threads(1)
    numerics.check_torch()
    # checkpoints live beside the build's temp dir (which a failed build deletes), keyed like the artifact,
    # so a killed run resumes from its last complete checkpoint (clsafe.checkpoint)
    ckpt_dir = out.parent / f".ckpt-{config_hash(config)}"
    callback = _common.progress_bar(config["total_timesteps"], f"{config['algo']} {config['env']} seed {config['seed']}") if progress else None
    model = resume_or_start(ckpt_dir, build, config["total_timesteps"], callback=callback, config=config)
    venv = model.get_env()
    model.save(out / "model.zip")
    metrics = [dict(row) for row in model.epoch_metrics]
    if pen and hasattr(venv, "coefficient"):
        hist = getattr(venv.coefficient, "history", None)
        if hist is not None:
            atomic_write_json(out / "penalty_history.json", list(map(float, hist)))
    atomic_write_json(out / "metrics.json", metrics)
    venv.close()
    import shutil

    shutil.rmtree(ckpt_dir, ignore_errors=True)


def first_agent(prof: Mapping[str, Any], env: str, seed: int, **overrides: Any) -> AgentRun:
    """Train (or load) the first agent of ``env``/``seed`` under the profile's budget (§5.1).

    ``overrides`` (``algo``, ``total_timesteps``, ``cost_limit``) make the variants of
    Chapter 01: the z sweep and the TRPO comparison; ``agent_kwargs`` sets training knobs
    (:data:`AGENT_KNOBS`), which are part of the artifact key.
    """
    config = agent_config(prof, env, seed, **overrides)
    path = store(prof).get_or_build("agent", config, lambda out: train_agent(config, out, progress=training_bars(prof)))
    return load_run(path, config)


def unconstrained_agent(prof: Mapping[str, Any], env: str, seed: int) -> AgentRun:
    """The unconstrained reference of ``env``/``seed``: :func:`first_agent` with lambda = 0 (:data:`UNCONSTRAINED`).

    The same learner, networks, budget and seeds as the first agent, on the reward alone, so its return is the
    one that "keeps the return" is read against (OmniSafe's PPOLag keeps about half of PPO's at its limit).
    """
    return first_agent(prof, env, seed, agent_kwargs=UNCONSTRAINED)
