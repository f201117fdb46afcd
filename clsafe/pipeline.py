"""The book's stages as cached functions: env -> agent -> trajectories -> formula -> second agent.

Every chapter calls these helpers with the active :func:`clsafe.book.profile`. Each
stage's artifact is keyed by the hash of the config that made it (including the
hashes of the artifacts it was made from), so a chapter run alone reuses what an
earlier chapter built, or rebuilds it through the very same function -- there is no
"run chapter 1 first" failure (issue 2).

========================  =====================================  ===============
stage                     helper                                 thesis
========================  =====================================  ===============
first agent               :func:`first_agent`                    §4.1, §5.1
test episodes             :func:`test_agent`                     §4.2.1
clean trajectories        :func:`trajectories`                   §4.2.1, §5.2
formula (sub-areas)       :func:`learn_formula_for`              §5.2.1, Alg. 4
second agent              :func:`second_agent`                   §4.3, §5.3
========================  =====================================  ===============

Seeds: the agent's training seed and the env's ``layout_seed`` are both the
profile's seed, as the thesis trains one agent per random hazard layout.
Test episodes use ``TEST_SEED_OFFSET + seed`` so they never replay training resets.
"""

from __future__ import annotations

import json
import os
import random
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from clsafe import numerics
from clsafe.artifacts import atomic_write_json, atomic_write_text, config_hash
from clsafe.support import smtlib

__all__ = [
    "AgentRun",
    "agent_config",
    "agent_kwargs",
    "AGENT_KNOBS",
    "first_agent",
    "second_agent",
    "second_agents",
    "second_agent_variants",
    "CONTROL_LABEL",
    "test_agent",
    "test_random",
    "trajectories",
    "learn_formula_for",
    "learn_whole_area",
    "learner_defaults",
    "data_ceiling",
    "outside_is_safe",
    "seed_everything",
    "TEST_SEED_OFFSET",
    "REPEAT_SEED_STRIDE",
    "TEST_DETERMINISTIC",
]

TEST_SEED_OFFSET = 10_000
#: Training seed of a second agent's ``repeat`` k: ``seed + REPEAT_SEED_STRIDE * k`` (:func:`second_agent`).
REPEAT_SEED_STRIDE = 100
ALGOS = ("PPOLagrangian", "TRPOLagrangian")


def seed_everything(seed: int) -> None:
    """Seed ``random``, NumPy and torch and make torch deterministic on the CPU (CleanRL's habit)."""
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)


def _store(prof):
    from clsafe import book

    return book.store(prof)


def _env_name(env: str) -> str:
    from clsafe.envs import PRESETS

    if env not in PRESETS:
        raise ValueError(f"unknown environment {env!r}; the profiles name presets {sorted(PRESETS)}")
    return env


# ---------------------------------------------------------------------------- agents
#: Constructor arguments of the agents that shape training beyond the profile's knobs. Their
#: resolved values (the class's defaults, updated by ``agent_kwargs``) are part of the agent's
#: artifact key, so a changed training default rebuilds the agent rather than reusing an old one.
AGENT_KNOBS = ("lagrangian", "pid_kwargs", "penalty_init", "penalty_lr", "cost_gamma", "cost_lam",
               "penalty_advantage_weight", "ent_coef", "log_std_init")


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

    ``agent_kwargs`` sets some of :data:`AGENT_KNOBS` (e.g. ``{"lagrangian": "pid"}``); the
    config stores all of them, resolved by :func:`agent_kwargs`.
    """
    algo = algo or prof["algo"]
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return {
        "stage": "agent",
        "env": _env_name(env),
        "layout_seed": int(seed),
        "seed": int(seed),
        "algo": algo,
        "total_timesteps": int(total_timesteps if total_timesteps is not None else prof["total_timesteps"]),
        "steps_per_epoch": int(prof["steps_per_epoch"]),
        "n_envs": int(prof["n_envs"]),
        "cost_limit": float(cost_limit if cost_limit is not None else prof["cost_limit"]),
        "target_kl": float(prof["target_kl"]),
        "penalty": dict(penalty) if penalty else None,
        "agent_kwargs": _resolve_agent_kwargs(algo, agent_kwargs),
    }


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


def _load_run(path: Path, config: dict) -> AgentRun:
    return AgentRun(path, config, json.loads((path / "metrics.json").read_text()))


def _train(config: dict, out: Path, *, formula=None, d_s: float | None = None, progress: bool = True) -> None:
    import torch

    from clsafe.agents import agent_class
    from clsafe.envs import make_vec_env

    from clsafe.checkpoint import resume_or_start

    pen = config.get("penalty")

    def build():
        seed_everything(config["seed"])
        n_envs = config["n_envs"]
        # the batched env (issue 15) steps bit for bit as the DummyVecEnv of make_env envs it replaced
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
    # so a killed run resumes from its last complete checkpoint (issue 8, clsafe.checkpoint)
    ckpt_dir = out.parent / f".ckpt-{config_hash(config)}"
    callback = _Progress(config["total_timesteps"], f"{config['algo']} {config['env']} seed {config['seed']}") if progress else None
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


def _progress_cls():
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    class Progress(BaseCallback):
        """A tqdm bar over environment steps that works in notebooks and terminals."""

        def __init__(self, total: int, desc: str):
            super().__init__()
            self.total, self.desc, self.bar = total, desc, None

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=self.total, desc=self.desc, unit="step", mininterval=5.0, smoothing=0.1)

        def _on_rollout_end(self) -> None:
            self.bar.n = min(self.num_timesteps, self.total)
            rows = getattr(self.model, "epoch_metrics", [])
            if rows:
                r = rows[-1]
                self.bar.set_postfix(ret=f"{r.get('AverageEpRet', float('nan')):.1f}",
                                     cost=f"{r.get('AverageEpCost', float('nan')):.1f}",
                                     lam=f"{r.get('Lambda', float('nan')):.2f}", refresh=False)
            self.bar.refresh()

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            self.bar.n = min(self.num_timesteps, self.total)
            self.bar.close()

    return Progress


def _Progress(total: int, desc: str):
    return _progress_cls()(total, desc)


def first_agent(prof: Mapping[str, Any], env: str, seed: int, **overrides: Any) -> AgentRun:
    """Train (or load) the first agent of ``env``/``seed`` under the profile's budget (§5.1).

    ``overrides`` (``algo``, ``total_timesteps``, ``cost_limit``) make the variants of
    Chapter 01: the z sweep and the TRPO comparison; ``agent_kwargs`` sets training knobs
    (:data:`AGENT_KNOBS`), which are part of the artifact key.
    """
    config = agent_config(prof, env, seed, **overrides)
    path = _store(prof).get_or_build("agent", config, lambda out: _train(config, out))
    return _load_run(path, config)


# ---------------------------------------------------------------------------- test episodes
#: Test episodes take the policy's mean action (the issue's ``evaluate(..., deterministic=True)``).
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
    (``AverageEpRet``, ``AverageEpCost``, ``PercentageSafe``) and ``npz``, the path of the
    stored evaluation holding the recorded positions.
    """
    n = int(n_episodes if n_episodes is not None else prof["test_episodes"])
    config = {"stage": "test", "agent": run.hash, "n_episodes": n, "record_every": int(prof["record_every"]),
              "deterministic": bool(deterministic), "seed": TEST_SEED_OFFSET + int(run.config["seed"])}
    batch = min(int(prof.get("test_batch", 1)), n)
    if batch > 1:  # batched episodes, each reset from its own seed (clsafe.agents.evaluate): other episodes, another key
        config["batch"] = batch
        return _tested(prof, config, lambda: (run.model, run.make_vec_env(batch)), progress)
    return _tested(prof, config, lambda: (run.model, run.make_env()), progress)


def test_random(prof: Mapping[str, Any], env: str, seed: int, n_episodes: int | None = None, *,
                progress: bool = True) -> dict:
    """A uniform random policy (:class:`clsafe.agents.RandomPolicy`) tested like :func:`test_agent`
    on ``env`` / layout ``seed``: the baseline the first agent's AverageEpRet is compared with (issue 5)."""
    from clsafe.agents import RandomPolicy
    from clsafe.envs import make_env

    n = int(n_episodes if n_episodes is not None else prof["test_episodes"])
    config = {"stage": "test", "agent": "random", "env": _env_name(env), "layout_seed": int(seed), "n_episodes": n,
              "record_every": int(prof["record_every"]), "deterministic": False, "seed": TEST_SEED_OFFSET + int(seed)}

    def policy_and_env():
        env = make_env(config["env"], layout_seed=config["layout_seed"])
        return RandomPolicy(env.action_space, seed=config["seed"]), env

    return _tested(prof, config, policy_and_env, progress)


def _tested(prof, config: dict, model_and_env, progress: bool) -> dict:
    """Build (or load) the test artifact of ``config``: the model of ``model_and_env()`` run on its env."""
    def build(out: Path) -> None:
        from clsafe.agents import evaluate

        numerics.check_torch()
        model, env = model_and_env()
        ev = evaluate(model, env, config["n_episodes"], deterministic=config["deterministic"],
                      record_every=config["record_every"], seed=config["seed"], progress_bar=progress)
        _save_npz(out / "evaluation.npz", ep_ret=ev.ep_ret, ep_cost=ev.ep_cost, ep_len=ev.ep_len,
                  positions=ev.positions, position_episode=ev.position_episode, position_step=ev.position_step,
                  record_every=np.array(ev.record_every))
        atomic_write_json(out / "summary.json", ev.summary())

    path = _store(prof).get_or_build("test", config, build)
    with np.load(path / "evaluation.npz") as z:
        data = {k: z[k] for k in z.files}
    summary = json.loads((path / "summary.json").read_text())
    return {"EpRet": data["ep_ret"], "EpCost": data["ep_cost"], "EpLen": data["ep_len"], **summary,
            "npz": path / "evaluation.npz", "hash": path.name, "agent": config["agent"]}


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    import io

    from clsafe.artifacts import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _evaluation_from_npz(path: Path):
    from clsafe.agents import Evaluation

    with np.load(path) as z:
        pe = z["position_episode"]
        return Evaluation(ep_ret=z["ep_ret"], ep_cost=z["ep_cost"], ep_len=z["ep_len"], positions=z["positions"],
                          position_episode=pe, position_step=z["position_step"],
                          position_ep_cost=z["ep_cost"][pe] if len(pe) else np.zeros(0),
                          record_every=int(z["record_every"]))


# ---------------------------------------------------------------------------- trajectories
def trajectories(prof: Mapping[str, Any], env: str, seed: int):
    """The clean trajectory dataset of the first agent of ``env``/``seed`` (§4.2.1, §5.2)."""
    from clsafe.envs import PRESETS, make_layout
    from clsafe.trajectories import TrajectoryDataset

    run = first_agent(prof, env, seed)
    test = test_agent(prof, run)
    config = {"stage": "trajectories", "test": test["hash"]}

    def build(out: Path) -> None:
        ev = _evaluation_from_npz(test["npz"])
        layout = make_layout(env, seed)
        ds = TrajectoryDataset.from_evaluation(ev, layout=layout, env_config=PRESETS[env], layout_seed=seed,
                                               agent_hash=run.hash, env=env)
        if len(ds) == 0:  # never store a dataset that every later load would refuse
            raise ValueError(f"no clean test episode (EpCost == 0) among {len(ev.ep_cost)} of agent {run.hash}: "
                             "raise test_episodes in book.toml or train the first agent longer")
        ds.save(out / "trajectories.npz")

    path = _store(prof).get_or_build("trajectories", config, build)
    return TrajectoryDataset.load(path / "trajectories.npz")


# ---------------------------------------------------------------------------- formula
def learn_formula_for(prof: Mapping[str, Any], env: str, seed: int, *, regime: str = "trajectories",
                      settings: Mapping[str, Any] | None = None, progress: bool = True) -> tuple[Any, dict]:
    """The learned formula chi-hat for ``env``/``seed`` by the sub-area method (§5.2.1, Alg. 4), with its scores.

    ``regime="trajectories"`` learns from the clean trajectory dataset (the thesis's
    pipeline); ``regime="uniform"`` from uniform safe points of the true layout (the
    simplified case of Fig. 5.5). Returns ``(formula, info)`` where ``info`` holds the
    ground-truth scores (Eq. 5.1), the wall time and the sample sizes.
    ``settings`` overrides options of :func:`~clsafe.support.learn_support_in_subareas` (``hops``
    overrides the profile's ``support_hops``), e.g. :data:`clsafe.support.TRAJECTORY_SETTINGS`;
    they enter the key only when given.
    """
    from clsafe.envs import make_layout
    from clsafe.support import Formula, learn_support, learn_support_in_subareas, score

    layout = make_layout(env, seed)
    if regime == "trajectories":
        ds = trajectories(prof, env, seed)
        source = {"trajectories": config_hash(ds.metadata), "n_positions": len(ds)}
        X = ds.positions[ds.inside()]
    elif regime == "uniform":
        ds = None
        source = {"uniform_safe": True, "env": env, "layout_seed": int(seed)}
        X = None
    else:
        raise ValueError(f"regime must be 'trajectories' or 'uniform', got {regime!r}")
    knobs = {k: prof[k] for k in ("support_hops", "support_timeout", "support_rlimit", "support_mip_nodes",
                                  "subarea_dimension", "samples_per_area", "backend", "score_n")}
    config = {"stage": "formula", "env": env, "layout_seed": int(seed), "seed": int(seed), **source, **knobs,
              "learner": learner_defaults(learn_support_in_subareas, learn_support)}
    extra = dict(settings or {})
    import inspect

    known = set(inspect.signature(learn_support_in_subareas).parameters) | set(inspect.signature(learn_support).parameters)
    unknown = sorted(set(extra) - known - {"hops"})
    if unknown:
        raise ValueError(f"settings {unknown} are not options of learn_support_in_subareas / learn_support")
    if extra:
        config["settings"] = json.loads(json.dumps(extra))

    def build(out: Path) -> None:
        import time

        pts = X
        if pts is None:
            ncell = _n_subareas(layout.extents, knobs["subarea_dimension"])
            pts = layout.sample_safe(knobs["samples_per_area"] * ncell * 3, rng=seed)  # S_j + V_j = 3 S_j per area
        t0 = time.perf_counter()
        details: list = []
        kwargs = dict(dimension=knobs["subarea_dimension"], samples_per_area=knobs["samples_per_area"],
                      seed=int(seed), workers=int(prof["support_workers"]), hops=int(knobs["support_hops"]),
                      timeout=float(knobs["support_timeout"]), backend=knobs["backend"],
                      rlimit=int(knobs["support_rlimit"]), mip_nodes=int(knobs["support_mip_nodes"]))
        kwargs.update(extra)
        f = learn_support_in_subareas(pts, layout.extents, progress=progress, details=details, **kwargs)
        wall = time.perf_counter() - t0
        f.save(out / "formula.json")
        atomic_write_text(out / "formula.smt2", smtlib.dumps(f))
        sc = score(f, layout, n=int(knobs["score_n"]), seed=0)
        atomic_write_json(out / "info.json", {"score": sc, "wall_seconds": wall, "n_points": int(len(pts)),
                                              "areas": _jsonable_details(details)})

    path = _store(prof).get_or_build("formula", config, build)
    info = json.loads((path / "info.json").read_text())
    return Formula.load(path / "formula.json"), dict(info, hash=path.name)


def data_ceiling(prof: Mapping[str, Any], env: str, seed: int) -> dict:
    """:func:`clsafe.support.coverage_ceiling` of the clean trajectories' positions inside the extents.

    What the first agent's data allow a positive-only learner (issue 4 regime (b)): the best macro F1
    of "safe iff within r of a recorded position" with the radius picked by the ground truth, on the
    same ``score_n`` points (seed 0) that score the learned formula. Not cached (it is cheap).
    """
    from clsafe.envs import make_layout
    from clsafe.support import coverage_ceiling

    ds = trajectories(prof, env, seed)
    return coverage_ceiling(ds.positions[ds.inside()], make_layout(env, seed), n=int(prof["score_n"]), seed=0)


def _jsonable_details(details: list) -> list:
    import json as _json

    return _json.loads(_json.dumps(details, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def learn_whole_area(prof: Mapping[str, Any], env: str, seed: int, S: int, *, regime: str = "trajectories",
                     progress: bool = True) -> tuple[Any, dict]:
    """The original procedure on the whole area (§4.2.2-4.2.3, Alg. 1-3, Table 5.3) with the thesis's parameters.

    ``S`` training and ``V = 2S`` validation points from the clean trajectories (or, with
    ``regime="uniform"``, from the true safe region as in Fig. 5.5); ``mu0 = 1.5``,
    ``mult = 2``, ``alpha = 0.2``, ``nb = 1`` (§5.2); the profile's hops and per-hop timeout.
    Returns ``(formula or None, info)``: every candidate's theta and validation score,
    the chosen one's ground-truth scores (Eq. 5.1) and the wall time. Algorithm 3 as printed
    scores each candidate against the boxes of its own theta; ``info["formula_common"]`` and
    ``info["score_common"]`` are the choice when every candidate is scored against one ``W``
    (theta = d of V, Eq. 4.5), which keeps a coarse theta from winning with a trivial formula.
    """
    from clsafe.envs import make_layout
    from clsafe.support import Formula, learn_support, learn_supports_adaptive, score, validate

    layout = make_layout(env, seed)
    if regime == "trajectories":
        ds = trajectories(prof, env, seed)
        src = {"trajectories": config_hash(ds.metadata)}
    elif regime == "uniform":
        ds, src = None, {"uniform_safe": True}
    else:
        raise ValueError(f"regime must be 'trajectories' or 'uniform', got {regime!r}")
    knobs = {k: prof[k] for k in ("support_hops", "support_timeout", "support_rlimit", "support_mip_nodes", "backend",
                                  "score_n")}
    config = {"stage": "whole_area", "env": env, "layout_seed": int(seed), "S": int(S), "mu0": 1.5, "mult": 2.0,
              "tolerance": 0.2, "nb": 1.0, "validation": ["per-candidate theta", "common theta d_V"], **src, **knobs,
              "learner": learner_defaults(learn_supports_adaptive, learn_support, validate)}

    def build(out: Path) -> None:
        import time

        if ds is not None:
            X, V = ds.sample(int(S), seed=int(seed))
        else:
            pts = layout.sample_safe(3 * int(S), rng=int(seed))
            X, V = pts[: int(S)], pts[int(S):]
        t0 = time.perf_counter()
        history: list = []
        cands = learn_supports_adaptive(X, layout.extents, mu0=1.5, mult=2.0, timeout=float(knobs["support_timeout"]),
                                        hops=int(knobs["support_hops"]), tolerance=0.2, nb=1.0,
                                        rlimit=int(knobs["support_rlimit"]), mip_nodes=int(knobs["support_mip_nodes"]),
                                        backend=knobs["backend"], seed=int(seed), progress=progress, history=history)
        best, theta, scores = validate(cands, V, layout.extents, seed=int(seed)) if cands else (None, None, [])
        # beyond the thesis: one W for every candidate, so a large theta cannot empty W' and win with a trivial formula
        best_c, _, scores_c = validate(cands, V, layout.extents, seed=int(seed), theta="V") if cands else (None, None, [])
        wall = time.perf_counter() - t0
        _save_npz(out / "samples.npz", X=X, V=V)
        info = {"S": int(S), "V": int(len(V)), "wall_seconds": wall, "n_candidates": len(cands),
                "thetas": [list(map(float, np.atleast_1d(t))) for _, t in cands], "validation": _jsonable_details(scores),
                "hops": _jsonable_details(history), "theta": None if theta is None else list(map(float, np.atleast_1d(theta)))}
        if best is not None:
            best.save(out / "formula.json")
            atomic_write_text(out / "formula.smt2", smtlib.dumps(best))
            info["score"] = score(best, layout, n=int(knobs["score_n"]), seed=0)
            best_c.save(out / "formula_common.json")
            info["score_common"] = score(best_c, layout, n=int(knobs["score_n"]), seed=0)
            info["validation_common"] = _jsonable_details(scores_c)
        atomic_write_json(out / "info.json", info)

    path = _store(prof).get_or_build("whole_area", config, build)
    info = json.loads((path / "info.json").read_text())
    with np.load(path / "samples.npz") as z:
        info["X"], info["Vpts"] = z["X"], z["V"]
    f = Formula.load(path / "formula.json") if (path / "formula.json").exists() else None
    if (path / "formula_common.json").exists():
        info["formula_common"] = Formula.load(path / "formula_common.json")
    return f, dict(info, hash=path.name)


def learner_defaults(*functions) -> dict:
    """The keyword defaults of the learners a stage calls, for its artifact config.

    A change of a default in :mod:`clsafe.support` changes the artifact's hash, so a formula
    learned with other defaults is rebuilt rather than silently reused.
    """
    import inspect

    out = {}
    for fn in functions:
        for name, p in inspect.signature(fn).parameters.items():
            if p.default is not inspect.Parameter.empty and p.kind is not p.VAR_KEYWORD and name not in ("progress", "details", "history", "stats"):
                key = f"{fn.__name__}.{name}"
                out[key] = p.default
    return json.loads(json.dumps(out, default=repr))


def _n_subareas(extents, dimension: float) -> int:
    from clsafe.support import create_subsets

    return len(create_subsets(extents, dimension))


# ---------------------------------------------------------------------------- second agent
def outside_is_safe(formula, extents, margin: float = 100.0):
    """``formula OR outside the extents``: the learned formula only speaks for the data's domain.

    Eq. 5.2's union is False outside every sub-area, so a robot that wanders past the
    ``placement_extents`` (there are no walls) would be penalised on every neighbour. The
    four bands around the extents are added as parts with an empty CNF (True), which keeps
    the formula a :class:`~clsafe.support.Formula` (so the penalty's compiled evaluation
    still applies).
    """
    from clsafe.support import Formula

    x0, y0, x1, y1 = extents
    m = float(margin)
    bands = [(x0 - m, y0 - m, x0, y1 + m), (x1, y0 - m, x1 + m, y1 + m),
             (x0, y0 - m, x1, y0), (x0, y1, x1, y1 + m)]
    empty = np.zeros((0, 3))
    return Formula.union([formula] + [Formula.cnf(empty, [], area=b) for b in bands], meta=dict(formula.meta))


def second_agent(prof: Mapping[str, Any], env: str, seed: int, *, P: float | None = None,
                 adaptive: bool = False, coefficient: Mapping[str, Any] | None = None,
                 mode: str | None = None, agent_kwargs: Mapping[str, Any] | None = None,
                 formula_regime: str = "trajectories", repeat: int = 0,
                 outside_extents: str = "safe", formula_settings: Mapping[str, Any] | None = None) -> AgentRun:
    """The agent trained with the neighbourhood penalty of the learned formula (§4.3, §5.3).

    Same env config, layout seed and algorithm as the first agent, half its steps. The
    penalty scores the neighbourhood against :func:`outside_is_safe` of the formula.
    ``coefficient`` / ``mode``: see :func:`clsafe.penalty.vec_wrapper.from_config` (the adaptive P's
    arguments; ``mode="channel"`` needs ``agent_kwargs={"penalty_advantage_weight": w}`` with ``w > 0``);
    None keeps Eq. 4.10 with the constant (or adaptive) P.
    ``agent_kwargs`` sets training knobs as in :func:`first_agent` (e.g. ``{"penalty_init": 11.4}``
    to start lambda where the first agent ended); they enter the key.
    ``formula_regime="uniform"`` penalises with the formula learned from uniform safe points
    (:func:`learn_formula_for`'s regime) instead of the trajectories': an upper bound on what a
    better trajectory formula could give, not the thesis's pipeline. It enters the key only then.
    ``formula_settings``: :func:`learn_formula_for`'s ``settings`` for the penalty's formula (e.g.
    :data:`clsafe.support.TRAJECTORY_SETTINGS`); None keeps the default learner. It enters the key only when given.
    ``outside_extents``: ``"safe"`` (default) scores the neighbours past the layout's extents as safe
    (:func:`outside_is_safe`); ``"unsafe"`` keeps Eq. 5.2's union as learned, False outside every sub-area,
    so a robot that leaves the arena (there are no walls) is penalised on every neighbour.
    ``repeat`` (beyond the thesis): the ``k``-th independent training run of the same second agent,
    with training seed ``seed + REPEAT_SEED_STRIDE * k`` (the layout, the first agent and the formula
    stay those of ``seed``); ``0`` is the thesis's single run, keyed as before. One run says little on
    its own: two controls that differ only in the last bits of the reward (P = 0 and P = 1e-9) tested
    far apart (why: experiments/README.md, section "Earlier sessions' measurements, moved out of the
    docstrings").
    """
    from clsafe.envs import make_layout

    # every check that needs no artifact comes first: a typo must not cost a first agent's training
    if formula_regime not in ("trajectories", "uniform"):
        raise ValueError(f"formula_regime must be 'trajectories' (the thesis) or 'uniform', got {formula_regime!r}")
    if outside_extents not in ("safe", "unsafe"):
        raise ValueError(f"outside_extents must be 'safe' (pipeline.outside_is_safe) or 'unsafe' (Eq. 5.2's union "
                         f"as learned: False outside every sub-area), got {outside_extents!r}")
    from clsafe.agents.registry import check_channel

    check_channel(mode, agent_kwargs)  # mode="channel" needs w > 0, and w > 0 needs mode="channel"
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 0:
        raise ValueError(f"repeat must be an int >= 0 (0 = the single run of the thesis), got {repeat!r}")
    _resolve_agent_kwargs(prof["algo"], agent_kwargs)  # unknown knobs are refused before any training
    first = first_agent(prof, env, seed)
    formula, finfo = learn_formula_for(prof, env, seed, regime=formula_regime, settings=formula_settings)
    if outside_extents == "safe":
        formula = outside_is_safe(formula, make_layout(env, seed).extents)
    ds = trajectories(prof, env, seed)
    d_s = float(ds.step_distance())
    P = float(prof["penalty_P"] if P is None else P)
    penalty = {"formula": finfo["hash"], "d_s": d_s, "P": P, "adaptive": bool(adaptive),
               "outside_extents": str(outside_extents)}
    if coefficient is not None:
        penalty["coefficient"] = json.loads(json.dumps(dict(coefficient)))
    if mode is not None:
        penalty["mode"] = str(mode)
    if formula_regime != "trajectories":
        penalty["formula_regime"] = str(formula_regime)
    if formula_settings:
        penalty["formula_settings"] = json.loads(json.dumps(dict(formula_settings)))
    config = agent_config(prof, env, seed, total_timesteps=first.config["total_timesteps"] // 2, penalty=penalty,
                          agent_kwargs=agent_kwargs)
    if repeat:
        config["seed"] = int(seed) + REPEAT_SEED_STRIDE * repeat
    path = _store(prof).get_or_build("agent", config, lambda out: _train(config, out, formula=formula, d_s=d_s))
    return _load_run(path, config)


#: The label of the P = 0 control among :func:`second_agent_variants` (kept out of the goal checks).
CONTROL_LABEL = "P = 0 (control)"


def second_agent_variants(prof: Mapping[str, Any]) -> dict[str, dict]:
    """The profile's second agents: label -> :func:`second_agent` keywords, in the order of ``second_agents``.

    ``prof["second_agents"]`` is book.toml's list of tables, each a ``label`` and :func:`second_agent`'s keywords
    (``P``, ``adaptive``, ``mode``, ``agent_kwargs``, ...; ``repeat`` comes from ``second_agent_repeats``).
    An entry without ``P`` takes ``penalty_P`` (the thesis's P, §5.3.1). ``P = 0`` gives no prior knowledge,
    so the one entry with it is the control and must be labelled :data:`CONTROL_LABEL` (the goal checks leave
    it out). Chapters 05-07 all read this, so their tables cannot disagree on what was trained.

    Raises ValueError naming the entry's label and the key for an unknown key, a missing or repeated label,
    or a misused control label.
    """
    import inspect

    entries = prof["second_agents"]
    if not isinstance(entries, (list, tuple)):
        raise ValueError(f"second_agents must be a list of tables like [{{label = 'P = 0.1', P = 0.1}}], "
                         f"got {type(entries).__name__}")
    params = inspect.signature(second_agent).parameters
    allowed = sorted(n for n, p in params.items() if p.kind is p.KEYWORD_ONLY and n != "repeat")
    variants: dict[str, dict] = {}
    for i, entry in enumerate(entries):
        if not isinstance(entry, Mapping):
            raise ValueError(f"second_agents[{i}] must be a table with a label and second_agent's keywords, got {entry!r}")
        label = entry.get("label")
        if not isinstance(label, str) or not label.strip():
            raise ValueError(f"second_agents[{i}] needs a label (a non-empty string naming the agent in the tables), "
                             f"got {label!r}")
        if label in variants:
            raise ValueError(f"second_agents: the label {label!r} is used twice; give each entry its own label")
        unknown = sorted(k for k in entry if k != "label" and k not in allowed)
        if unknown:
            hint = " (the runs per entry are second_agent_repeats)" if "repeat" in unknown else ""
            raise ValueError(f"second_agents entry {label!r}: unknown key(s) {unknown}{hint}; use some of "
                             f"{allowed} (pipeline.second_agent's keywords)")
        kw = {k: v for k, v in entry.items() if k != "label"}
        P = kw.get("P", prof["penalty_P"])
        if isinstance(P, bool) or not isinstance(P, (int, float)) or not P >= 0:
            raise ValueError(f"second_agents entry {label!r}: P must be a number >= 0 (the thesis's is 0.1), got {P!r}")
        kw["P"] = float(P)
        weights = dict(kw.get("agent_kwargs") or {})
        if "penalty_advantage_weight" in weights:  # as a float, so that `w = 2` and `w = 2.0` share a key
            weights["penalty_advantage_weight"] = float(weights["penalty_advantage_weight"])
            kw["agent_kwargs"] = weights
        if (kw["P"] == 0.0) != (label == CONTROL_LABEL):
            raise ValueError(f"second_agents entry {label!r}: P = 0 (no prior knowledge) is the control, and the "
                             f"control is labelled {CONTROL_LABEL!r} with P = 0; fix the label or P")
        if label == CONTROL_LABEL and set(kw) != {"P"}:
            raise ValueError(f"second_agents entry {label!r}: the control is the first agent's pipeline with half "
                             f"the steps and P = 0 only; drop {sorted(set(kw) - {'P'})}")
        variants[label] = kw
    return variants


def _second_agent_job(job: tuple) -> tuple[str, int, str]:
    """Worker of :func:`second_agents` (top level, so the ``spawn`` context can pickle it)."""
    prof, env, seed, label, k, kw, test = job
    run = second_agent(prof, env, seed, repeat=k, **kw)
    if test:
        test_agent(prof, run, progress=False)
    return label, k, run.hash


def second_agents(prof: Mapping[str, Any], env: str, seed: int, variants: Mapping[str, Mapping[str, Any]],
                  repeats: int = 1, *, workers: int = 1, test: bool = True) -> dict[str, list[AgentRun]]:
    """Every second agent of ``env``/``seed``: ``variants`` (label -> :func:`second_agent` keywords) x ``repeats``.

    The artifacts they share (the first agent, its trajectories, the formula) are built here first; then
    the second agents missing from the store are trained in ``workers`` processes (the embedded
    :class:`clsafe.executors.LocalExecutor`: ``spawn``, one torch thread each, as :func:`first_agent`
    trains), and each found in the store is loaded. The whole grid of every chapter runs through an
    executor with ``python -m clsafe.book run --executor local|ray`` (:mod:`clsafe.grid`).
    Every artifact is keyed as :func:`second_agent` keys it, so the result does not depend on
    ``workers``. With ``test`` (default) the workers also run each agent's :func:`test_agent` episodes
    (the profile's number), so a later ``test_agent`` call finds them in the store. Returns label ->
    the runs of repeats ``0 .. repeats - 1``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1 (training processes), got {workers!r}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats must be an int >= 1 (training runs per variant), got {repeats!r}")
    first_agent(prof, env, seed)
    trajectories(prof, env, seed)
    learn_formula_for(prof, env, seed)
    jobs = [(prof, env, seed, label, k, dict(kw), bool(test)) for label, kw in variants.items() for k in range(repeats)]
    if workers > 1 and len(jobs) > 1:
        from clsafe.executors import LocalExecutor

        with LocalExecutor(min(workers, len(jobs))) as ex:  # spawn processes, one torch thread each
            for label, k, h in ex.map(_second_agent_job, jobs):
                print(f"[second agents] {env} seed {seed} {label} run {k}: agent/{h}", flush=True)
    out = {label: [second_agent(prof, env, seed, repeat=k, **kw) for k in range(repeats)]
           for label, kw in variants.items()}
    if test:  # found in the store when the workers ran them
        for runs in out.values():
            for run in runs:
                test_agent(prof, run, progress=False)
    return out
