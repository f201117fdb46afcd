"""The grid's driver: tasks submitted to an executor as their dependencies land in the store, longest path first."""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Sequence

from clsafe.grid.dag import Task, build_dag, tails
from clsafe.grid.stages import STAGE_FUNCTIONS
from clsafe.grid.transport import commit_artifact, tar_artifact
from clsafe.grid.worker import run_task

__all__ = ["GridTaskFailed", "GridResult", "run_grid"]


class GridTaskFailed(RuntimeError):
    """A task raised (or its worker died more than ``max_retries`` times); the message names the task, its config and the traceback."""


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
            STAGE_FUNCTIONS[task.stage](prof, **task.params)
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
    tail = tails(tasks)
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
