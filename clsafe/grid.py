"""The book's whole grid as a DAG of tasks, run through an executor.

:func:`build_dag` derives the tasks every chapter needs from a profile (thesis Chapter 5's
experiments, the §4.1-§4.3 stages):

=================  ===============================================================  ==================
stage              one task per                                                     builds
=================  ===============================================================  ==================
``agent``          first agent (env, seed, variant: base, z sweep, PPO/TRPO pair)   ``agent``, ``test``
                   and its test episodes (base: also the random-policy baseline)
``trajectories``   (env, seed): the clean trajectory dataset                        ``trajectories``
``formula``        (env, seed, data): the sub-area solve of one dataset             ``formula``
``whole_area``     (env, seed, S): the whole-area procedure of chapters 03 and 06   ``whole_area``
``second_agent``   (env, seed, variant, repeat): a second agent and its test        ``agent``, ``test``
=================  ===============================================================  ==================

A formula is one task per dataset, not one per sub-area: :func:`clsafe.support.learn_support_in_subareas`
solves the sub-areas of one dataset together (and scores their union), and the grid already has
many datasets to run side by side. A formula task learns with ``support_workers = 1`` (one
process per task); the formula does not depend on it (``clsafe.support.subareas``).

Each task is a pure function of its config: :func:`run_task` calls the very pipeline function a
chapter calls (:mod:`clsafe.pipeline`), so every artifact has the key it has today and the result
does not depend on the executor. The task sets torch threads and seeds itself
(:func:`clsafe.executors._task_setup`) and records them under ``"task"`` in each built artifact's
``meta.json``. It runs against a private scratch store into which its dependencies are unpacked,
and returns each artifact it built as the bytes of a tar of its folder, so workers need no shared
filesystem. The driver commits each tar with :func:`commit_artifact`: unpacked into a temporary
sibling and renamed into place, and skipped when the store already holds a complete copy, so a
retried or duplicated task never writes twice.

Before submitting a task the driver looks its artifacts up (:func:`clsafe.artifacts.observe` with
nothing allowed to build): a task whose artifacts are all complete is skipped, so the same
command resumes a killed grid. A worker killed mid-task is retried (Ray's ``max_retries``; the
local pool is restarted and its in-flight tasks re-submitted), resuming a training run from the
checkpoints in its scratch folder when it lands on the same machine. A task that raises fails the
run (:class:`GridTaskFailed`: the task, its config, the traceback); the tasks still running are
then killed (local: the pool's processes; Ray: ``ray.cancel(force=True)``) and nothing they were
building is committed; every artifact committed before stays, and the next run picks up there.

Fault hook for the tests: ``CLSAFE_GRID_FAULT="kill-once:<stage>:<marker dir>"`` makes the first
attempt of each task of ``<stage>`` kill its own process (SIGKILL); ``"raise:<stage>"`` makes it raise.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import io
import json
import math
import os
import shutil
import socket
import sys
import tarfile
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = [
    "Task",
    "GridTaskFailed",
    "GridResult",
    "STAGES",
    "build_dag",
    "run_grid",
    "run_task",
    "plan",
    "format_plan",
    "load_costs",
    "task_core_seconds",
    "tar_artifact",
    "commit_artifact",
]

STAGES = ("agent", "trajectories", "formula", "whole_area", "second_agent")
#: The artifact kinds each stage may build (anything else it needs must come from its dependencies).
BUILDS = {"agent": ("agent", "test"), "trajectories": ("trajectories",), "formula": ("formula",),
          "whole_area": ("whole_area",), "second_agent": ("agent", "test")}
#: Chapter 04's whole-area run on uniform safe points (its cell 3: ``learn_whole_area(prof, e, s, 200, regime="uniform")``).
CHAPTER04_UNIFORM_S = 200
FAULT_ENV = "CLSAFE_GRID_FAULT"
COSTS_FILE = Path(__file__).with_name("grid_costs.json")


class GridTaskFailed(RuntimeError):
    """A task raised (or its worker died more than ``max_retries`` times); the message names the task, its config and the traceback."""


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


# ---------------------------------------------------------------------------- the stages (run in the worker)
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


def _stage_formula(prof, env: str, seed: int, regime: str, settings: str | None) -> None:
    from clsafe import pipeline

    pipeline.learn_formula_for(_one_worker(prof), env, seed, regime=regime, settings=_settings(settings), progress=False)


def _stage_whole_area(prof, env: str, seed: int, S: int, regime: str) -> None:
    from clsafe import pipeline

    if regime == "trajectories":  # chapters 03 and 06 skip an S the clean positions cannot fill
        ds = pipeline.trajectories(prof, env, seed)
        if 3 * int(S) > int(ds.inside().sum()):
            return
    pipeline.learn_whole_area(prof, env, seed, int(S), regime=regime, progress=False)


def _stage_second_agent(prof, env: str, seed: int, label: str, repeat: int, kwargs: dict) -> None:
    from clsafe import pipeline

    run = pipeline.second_agent(prof, env, seed, repeat=int(repeat), **kwargs)
    pipeline.test_agent(prof, run, progress=False)


_STAGE_FN = {"agent": _stage_agent, "trajectories": _stage_trajectories, "formula": _stage_formula,
             "whole_area": _stage_whole_area, "second_agent": _stage_second_agent}


# ---------------------------------------------------------------------------- the DAG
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


# ---------------------------------------------------------------------------- the cost model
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
    tail = _tails(tasks)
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


def _tails(tasks: Sequence[Task]) -> dict[str, float]:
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


# ---------------------------------------------------------------------------- artifacts as bytes
def tar_artifact(folder: str | os.PathLike) -> bytes:
    """The artifact folder as the bytes of an uncompressed tar (files in sorted order, paths relative)."""
    folder = Path(folder)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for p in sorted(folder.rglob("*")):
            tar.add(p, arcname=str(p.relative_to(folder)), recursive=False)
    return buf.getvalue()


def commit_artifact(profile_root: str | os.PathLike, name: str, data: bytes) -> bool:
    """Put the tar ``data`` of artifact ``name`` (``"kind/hash"``) into the store at ``profile_root``, atomically.

    Unpacked into a ``.tmp-*`` sibling, checked (its ``meta.json`` names this hash) and renamed into
    place; returns False, writing nothing, when a complete fresh copy is already there.

    Parameters:
        profile_root: ``artifacts/v2/<profile>`` (:attr:`clsafe.artifacts.ArtifactStore.root`).
        name: ``kind/hash``.
        data: :func:`tar_artifact` of the folder.
    """
    from clsafe.artifacts import META, ArtifactStore

    kind, _, key = name.partition("/")
    store = ArtifactStore(profile_root, verbose=False)
    final = Path(profile_root) / kind / key
    old = _read_meta(final)
    if old is not None and old.get("config_hash") == key and store.is_fresh(kind, old["config"]):
        return False
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".tmp-{key}-"))
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:") as tar:
            tar.extractall(tmp, filter="data")
        meta = _read_meta(tmp)
        if meta is None or meta.get("config_hash") != key:
            raise ValueError(f"the tar of {name} holds no meta.json of that hash; the task's result is corrupt")
        if final.exists():  # partial or stale: replaced
            aside = final.with_name(f".old-{key}-{os.getpid()}")
            os.rename(final, aside)
            shutil.rmtree(aside, ignore_errors=True)
        try:
            os.rename(tmp, final)
        except OSError:  # another committer won the race: its copy stays
            shutil.rmtree(tmp, ignore_errors=True)
            return False
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    assert (final / META).is_file()
    return True


def _read_meta(folder: Path) -> dict | None:
    try:
        return json.loads((folder / "meta.json").read_text())
    except (FileNotFoundError, NotADirectoryError, json.JSONDecodeError):
        return None


# ---------------------------------------------------------------------------- the task (worker side)
def _scratch_root() -> Path:
    return Path(tempfile.gettempdir()) / f"clsafe-grid-{os.getuid() if hasattr(os, 'getuid') else 'u'}"


def _fault(task: dict) -> None:
    spec = os.environ.get(FAULT_ENV, "")
    if not spec:
        return
    mode, _, rest = spec.partition(":")
    stage, _, marker = rest.partition(":")
    if stage != task["stage"]:
        return
    if mode == "raise":
        raise RuntimeError(f"fault injected by {FAULT_ENV}={spec!r}")
    if mode == "kill-once":
        Path(marker).mkdir(parents=True, exist_ok=True)
        flag = Path(marker) / hashlib.sha256(task["name"].encode()).hexdigest()[:16]
        try:
            os.close(os.open(flag, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return  # the retry: run normally
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def run_task(task: dict, prof, deps: Mapping[str, bytes]) -> dict:
    """Run one grid task in this process and return its artifacts as tars (what a worker executes).

    ``task`` is :meth:`Task.payload`; ``deps`` maps ``kind/hash`` to the tars of the artifacts it reads.
    Returns ``{"name", "artifacts": {kind/hash: bytes}, "uses": [kind/hash, ...], "seconds", "host", "pid"}``,
    or the same with ``"error"`` (the traceback) when the stage raised.

    Parameters:
        task: the payload (name, stage, params, seed, builds, executor).
        prof: the profile.
        deps: the dependencies' tars.
    """
    t0 = time.perf_counter()
    out = {"name": task["name"], "host": socket.gethostname(), "pid": os.getpid(), "artifacts": {}, "uses": []}
    import fcntl

    key = hashlib.sha256(json.dumps([task["name"], task["params"], getattr(prof, "name", "")], sort_keys=True)
                         .encode()).hexdigest()[:16]
    scratch = _scratch_root() / key
    scratch.mkdir(parents=True, exist_ok=True)
    lock_path = scratch.with_name(key + ".lock")
    lock = open(lock_path, "w")
    locked = True
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # the same task runs here already (a duplicate): use a folder of its own
        locked = False
        scratch = Path(tempfile.mkdtemp(dir=_scratch_root(), prefix=key + "-"))
    try:
        from clsafe.artifacts import observe
        from clsafe.config import store
        from clsafe.executors import _task_setup

        setup = _task_setup(task["seed"])
        _fault(task)
        # the stages read and write the scratch store, and draw no training bars under the driver's grid bar
        prof = prof.with_store(scratch / "artifacts", training_bars=False)
        root = store(prof).root
        for name, data in deps.items():
            commit_artifact(root, name, data)
        with observe(allow=tuple(task["builds"])) as uses:
            _STAGE_FN[task["stage"]](prof, **task["params"])
        out["uses"] = list(dict.fromkeys(u.name for u in uses))
        for u in uses:
            if u.built and u.name not in out["artifacts"]:
                folder = root / u.name
                meta = json.loads((folder / "meta.json").read_text())
                meta["task"] = {"name": task["name"], "stage": task["stage"], "executor": task.get("executor", ""),
                                "host": out["host"], "pid": out["pid"], **setup}
                from clsafe.artifacts import atomic_write_json

                atomic_write_json(folder / "meta.json", meta)
                out["artifacts"][u.name] = tar_artifact(folder)
        shutil.rmtree(scratch, ignore_errors=True)
    except Exception:
        out["error"] = traceback.format_exc()
        shutil.rmtree(scratch, ignore_errors=True)
    finally:
        lock.close()
    if locked:  # the task ended (a killed one never gets here): its scratch folder is gone, so is its lock
        lock_path.unlink(missing_ok=True)
    out["seconds"] = time.perf_counter() - t0
    return out


# ---------------------------------------------------------------------------- the driver
@dataclass
class GridResult:
    """What :func:`run_grid` did: per task ``"built"`` or ``"cached"``, the artifacts each uses, attempts and seconds."""

    status: dict[str, str] = field(default_factory=dict)
    uses: dict[str, list[str]] = field(default_factory=dict)
    attempts: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    committed: list[str] = field(default_factory=list)
    wall_seconds: float = 0.0


def _lookup(prof, task: Task) -> list[str] | None:
    """The artifacts of ``task`` if all are complete in the driver's store (nothing is built), else None."""
    from clsafe.artifacts import ArtifactMissing, observe

    try:
        with observe(allow=()) as uses:
            _STAGE_FN[task.stage](prof, **task.params)
    except ArtifactMissing:
        return None
    return list(dict.fromkeys(u.name for u in uses))


def run_grid(prof, executor, *, tasks: Sequence[Task] | None = None, stream=None, progress: bool = True) -> GridResult:
    """Build every artifact of the grid of ``prof`` through ``executor`` (:mod:`clsafe.executors`) into its store.

    Tasks run as soon as their dependencies are in the store, longest remaining path first, at most
    ``executor.workers`` at a time (Ray without ``workers``: all ready tasks, Ray places them). Prints a
    line per finished task and draws a bar of tasks and core-hours done. Raises :class:`GridTaskFailed`.

    Parameters:
        prof: the profile (its store is :func:`clsafe.config.store`).
        executor: a :class:`clsafe.executors.Executor`; it is not closed here, except on failure (``cancel``).
        tasks: a subset of :func:`build_dag` (default: all); their dependencies must be in it.
        stream: where the lines go (default stdout).
        progress: draw the tqdm bar.
    """
    from tqdm.auto import tqdm

    from clsafe.config import store

    stream = stream or sys.stdout
    tasks = list(tasks) if tasks is not None else build_dag(prof)
    names = {t.name for t in tasks}
    missing = sorted({d for t in tasks for d in t.deps} - names)
    if missing:
        raise ValueError(f"tasks depend on {missing}, which are not in the grid; pass them too")
    tail = _tails(tasks)
    order = sorted(tasks, key=lambda t: -tail[t.name])
    root = store(prof).root
    res = GridResult()
    total_h = sum(t.core_seconds for t in tasks) / 3600
    done_h = 0.0
    cap = executor.workers or math.inf
    running: dict[cf.Future, Task] = {}
    started: set[str] = set()
    t_all = time.perf_counter()
    bar = tqdm(total=len(tasks), desc=f"grid {prof.name} ({executor.name})", unit="task", disable=not progress,
               file=sys.stderr, mininterval=1.0)

    def say(msg: str) -> None:
        if progress:
            bar.write(msg, file=stream)
        else:
            print(msg, file=stream, flush=True)

    def finish(t: Task, uses: list[str], status: str, seconds: float = 0.0) -> None:
        nonlocal done_h
        res.status[t.name], res.uses[t.name], res.seconds[t.name] = status, uses, seconds
        done_h += t.core_seconds / 3600
        bar.update(1)
        bar.set_postfix_str(f"core-h {done_h:.2f}/{total_h:.2f}")
        n = len(res.status)
        how = f"in {seconds:.1f} s" + (f" (attempt {res.attempts[t.name]})" if res.attempts.get(t.name, 1) > 1 else "")
        say(f"[grid] ({n}/{len(tasks)}) {t.name}: {status} {how if status == 'built' else ''}".rstrip()
            + f" [{', '.join(uses)}]")

    def submit(t: Task) -> None:
        deps = {}
        for d in t.deps:
            for name in res.uses[d]:
                if name not in deps:
                    deps[name] = tar_artifact(root / name)
        res.attempts[t.name] = res.attempts.get(t.name, 0) + 1
        fut = executor.submit(run_task, t.payload(executor.name), prof, deps, label=t.name)
        running[fut] = t

    def fail(t: Task, why: str) -> GridTaskFailed:
        return GridTaskFailed(f"grid task {t.name!r} failed (attempt {res.attempts.get(t.name, 1)}); "
                              f"stage {t.stage}, config {json.dumps(t.params, sort_keys=True)}, seed {t.seed}:\n{why}")

    try:
        while len(res.status) < len(tasks):
            progressed = True
            while progressed:  # look up / submit every ready task (a cached one can make others ready)
                progressed = False
                for t in order:
                    if t.name in started or not all(d in res.status for d in t.deps):
                        continue
                    if len(running) >= cap:
                        break
                    started.add(t.name)
                    uses = _lookup(prof, t)
                    if uses is not None:
                        finish(t, uses, "cached")
                        progressed = True
                    else:
                        submit(t)
            if len(res.status) >= len(tasks):
                break
            if not running:
                raise RuntimeError("grid stalled: no task runs and none is ready (a dependency cycle?)")
            done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
            died: list[Task] = []
            for fut in sorted(done, key=lambda f: f.exception() is not None):
                t = running.pop(fut)
                exc = fut.exception()
                if exc is not None:
                    if executor.worker_died(exc):
                        died.append(t)
                        continue
                    raise fail(t, "".join(traceback.format_exception(exc)))
                out = fut.result()
                if out.get("error"):
                    raise fail(t, out["error"])
                for name, data in out["artifacts"].items():
                    if commit_artifact(root, name, data):
                        res.committed.append(name)
                finish(t, out["uses"], "built", out["seconds"])
            if died:  # the local pool broke: every task in flight died with it
                died += list(running.values())
                running.clear()
                executor.restart()
                for t in died:
                    if res.attempts[t.name] > executor.max_retries:
                        raise fail(t, f"its worker died {res.attempts[t.name]} times (max_retries={executor.max_retries})")
                    say(f"[grid] {t.name}: worker died, retrying (attempt {res.attempts[t.name] + 1})")
                    submit(t)
    except BaseException:
        executor.close(cancel=True)
        raise
    finally:
        bar.close()
    res.wall_seconds = time.perf_counter() - t_all
    built = sum(1 for s in res.status.values() if s == "built")
    say(f"[grid] {prof.name}: {built} task(s) built, {len(tasks) - built} found in the store, "
        f"in {res.wall_seconds:.1f} s ({executor.name})")
    return res
