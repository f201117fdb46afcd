"""Where the book's tasks run: an embedded local process pool (default) or Ray core tasks (for a grid that
outgrows one machine).

The grid (:mod:`clsafe.grid`), the one way the book runs in parallel, hands its tasks to an
:class:`Executor`; both implementations return :class:`concurrent.futures.Future` objects, so the
driver waits on them the same way.

* :class:`LocalExecutor` (``local``): a pool of ``spawn`` processes on this machine, no set-up.
  A worker killed mid-task breaks the pool (``BrokenProcessPool``); :meth:`Executor.worker_died`
  says so and :meth:`LocalExecutor.restart` gives a fresh pool, so the driver re-submits the
  tasks that were in flight (up to ``max_retries`` times each).
* :class:`RayExecutor` (``ray``): one Ray core task per submission, ``max_retries`` retries when
  the worker process or its node dies (Ray re-runs the task; an exception raised by the task is
  not retried). ``address=None`` starts an embedded single-node Ray (``address="local"``, which
  ignores a stale ``/tmp/ray/ray_current_cluster``) bound to 127.0.0.1 and stops it on
  :meth:`Executor.close`; ``"auto"`` or ``"HOST:PORT"`` joins a running cluster. The embedded Ray
  uses the token of ``RAY_AUTH_TOKEN`` / ``RAY_AUTH_TOKEN_PATH`` when one is set, else a random token
  of this process held in ``RAY_AUTH_TOKEN`` while it runs, so no token file is written to the
  user's home.

Every task and every worker process starts in :func:`_task_setup`: one torch thread, and the
seeds of ``random``, NumPy and torch when a seed is given (Ray reuses worker processes, so a
task must never rely on a fresh interpreter's state). The pinned numerics (:mod:`clsafe.numerics`)
reach every worker before it loads torch or NumPy: local workers inherit the driver's environment,
and Ray workers get the same variables through the job's ``runtime_env``.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import secrets
from pathlib import Path
from typing import Any, Callable

__all__ = ["Executor", "LocalExecutor", "RayExecutor", "make_executor", "EXECUTORS"]

EXECUTORS = ("local", "ray")

#: Environment variables a driver forwards to Ray workers (the checkout on the path, the grid's fault hook,
#: the numerics mode and the variables that pin the kernels, :mod:`clsafe.numerics`).
FORWARDED_ENV = ("PYTHONPATH", "CLSAFE_GRID_FAULT", "CLSAFE_NUMERICS", "MKL_CBWR", "ATEN_CPU_CAPABILITY",
                 "NPY_DISABLE_CPU_FEATURES", "NUMBA_DISABLE_INTEL_SVML")


def _task_setup(seed: int | None = None, threads: int = 1) -> dict:
    """Start of every task (and every local worker process): torch threads, then the seeds.

    Thesis: none (engineering; the seeds are those of §5.1's runs, set again by each stage).

    Parameters:
        seed: seeds ``random``, NumPy and torch (:func:`clsafe.seeding.seed_everything`); None leaves them.
        threads: torch intra-op threads; one per process, since two collapsed throughput on shared cores.

    Returns what was set, for the artifact's ``meta.json``.
    """
    import torch

    from clsafe import numerics

    numerics.check_torch()
    torch.set_num_threads(int(threads))
    if seed is not None:
        from clsafe.seeding import seed_everything

        seed_everything(int(seed))
    return {"seed": None if seed is None else int(seed), "torch_threads": int(torch.get_num_threads()),
            "seeded": ["random", "numpy", "torch"] if seed is not None else [], "numerics_pinned": numerics.is_pinned()}


def _worker_init() -> None:
    """First code a local pool worker runs (before any task): one torch thread."""
    _task_setup(None)


class Executor:
    """Runs picklable top-level functions somewhere and returns futures.

    Parameters (of the implementations):
        workers: processes (local) or the most tasks in flight (ray; None: as many as the cluster's CPUs).
        max_retries: how often a task whose worker died is run again.
    """

    name = "executor"
    workers: int | None = None
    max_retries: int = 3

    def submit(self, fn: Callable, *args: Any, num_cpus: float = 1, label: str = "") -> cf.Future:
        """Run ``fn(*args)`` as one task; ``num_cpus`` is what it occupies, ``label`` names it (Ray's task name)."""
        raise NotImplementedError

    def worker_died(self, exc: BaseException) -> bool:
        """True when ``exc`` (a future's exception) means the worker process died, not that the task raised."""
        return False

    def restart(self) -> None:
        """Replace dead workers, so re-submitted tasks can run (a no-op where the engine does it)."""

    def close(self, cancel: bool = False) -> None:
        """Release the workers; ``cancel`` stops queued tasks and kills running ones."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)


class LocalExecutor(Executor):
    """An embedded pool of ``workers`` spawn processes on this machine (one torch thread each)."""

    name = "local"

    def __init__(self, workers: int = 1, max_retries: int = 3) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an int >= 1 (processes of the local executor), got {workers!r}")
        self.workers, self.max_retries = workers, int(max_retries)
        self._pool = None

    def _ensure(self):
        if self._pool is None:
            from multiprocessing import get_context

            self._pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"),
                                                initializer=_worker_init)
        return self._pool

    def submit(self, fn: Callable, *args: Any, num_cpus: float = 1, label: str = "") -> cf.Future:
        return self._ensure().submit(fn, *args)

    def worker_died(self, exc: BaseException) -> bool:
        from concurrent.futures.process import BrokenProcessPool

        return isinstance(exc, BrokenProcessPool)

    def restart(self) -> None:
        self._kill()

    def _kill(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for p in list((getattr(pool, "_processes", None) or {}).values()):  # our own workers only
            if p.is_alive():
                p.kill()
        pool.shutdown(wait=True, cancel_futures=True)

    def close(self, cancel: bool = False) -> None:
        if cancel:
            self._kill()
        elif self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


class RayExecutor(Executor):
    """Ray core tasks on an embedded single-node Ray (``address=None``) or a running cluster.

    Parameters:
        address: None (start and later stop an embedded Ray on 127.0.0.1), ``"auto"`` or ``"HOST:PORT"``.
        workers: the most tasks in flight; for the embedded Ray also its number of CPUs (default: os.cpu_count()).
        max_retries: Ray's ``max_retries`` of every task (re-runs after a worker or node death).
        temp_dir: the embedded Ray's ``_temp_dir`` (default: Ray's own).
        object_store_memory: the embedded Ray's object store in bytes (default: 200 MB).
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None, max_retries: int = 3,
                 temp_dir: str | None = None, object_store_memory: int = 200 * 1024 * 1024) -> None:
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers must be an int >= 1 or None (tasks in flight on Ray), got {workers!r}")
        if address is not None and not (address == "auto" or _host_port(address)):
            raise ValueError(f"--address must be 'auto' or HOST:PORT (e.g. 127.0.0.1:6379), got {address!r}")
        import ray

        self._ray = ray
        self.address, self.workers, self.max_retries = address, workers, int(max_retries)
        self.embedded = address is None
        self._env_restore: dict[str, str | None] = {}
        env_vars = {k: os.environ[k] for k in FORWARDED_ENV if os.environ.get(k)}
        # the workers import clsafe from the driver's checkout (the same path on every node)
        checkout = str(Path(__file__).resolve().parent.parent)
        env_vars["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(filter(None, [checkout, env_vars.get("PYTHONPATH")])))
        runtime_env = {"env_vars": env_vars} if env_vars else None
        if self.embedded:
            # every socket on loopback (a head on 0.0.0.0 would be reachable from the network), no usage
            # report, and a token of this run only, so nothing is written to the user's home
            self._setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
            self._setenv("RAY_USAGE_STATS_ENABLED", "0")
            if not (os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH")):
                self._setenv("RAY_AUTH_TOKEN", _embedded_token())
            ray.init(address="local", num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                     _node_ip_address="127.0.0.1", _temp_dir=temp_dir, object_store_memory=int(object_store_memory),
                     runtime_env=runtime_env, log_to_driver=True, configure_logging=False)
        else:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=True, configure_logging=False)
        self._remote: dict[Callable, Any] = {}
        self._refs: list = []

    def _setenv(self, key: str, value: str) -> None:
        self._env_restore.setdefault(key, os.environ.get(key))
        os.environ[key] = value

    def submit(self, fn: Callable, *args: Any, num_cpus: float = 1, label: str = "") -> cf.Future:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self._ray.remote(fn)
        ref = remote.options(num_cpus=num_cpus, max_retries=self.max_retries, retry_exceptions=False,
                             name=label or fn.__name__).remote(*args)
        self._refs.append(ref)
        return ref.future()

    def worker_died(self, exc: BaseException) -> bool:  # Ray already retried it max_retries times
        return False

    def close(self, cancel: bool = False) -> None:
        ray = self._ray
        if not ray.is_initialized():
            return
        if cancel:
            for ref in self._refs:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # finished or already gone
                    pass
        self._refs = []
        ray.shutdown()  # the embedded Ray stops with it; a cluster only loses this driver
        for k, v in self._env_restore.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        self._env_restore = {}


_TOKEN: list[str] = []


def _embedded_token() -> str:
    """One random token per driver process: Ray's client keeps the first token it reads for the process's life."""
    if not _TOKEN:
        _TOKEN.append(secrets.token_hex(32))
    return _TOKEN[0]


def _host_port(address: str) -> bool:
    host, _, port = address.rpartition(":")
    return bool(host) and port.isdigit() and 0 < int(port) < 65536


def make_executor(kind: str = "local", *, workers: int | None = None, address: str | None = None,
                  max_retries: int = 3) -> Executor:
    """The executor named ``kind`` (``"local"`` or ``"ray"``), as ``--executor`` / ``--address`` / ``--workers`` pick it.

    Parameters:
        kind: ``local`` (embedded process pool, default) or ``ray``.
        workers: processes (local; default 1) or tasks in flight (ray; default: the cluster's CPUs).
        address: Ray only: None starts an embedded Ray, ``auto`` / ``HOST:PORT`` joins one.
        max_retries: re-runs of a task whose worker died.
    """
    if kind == "local":
        if address is not None:
            raise ValueError("--address is for --executor ray; drop it or add --executor ray")
        return LocalExecutor(workers or 1, max_retries=max_retries)
    if kind == "ray":
        return RayExecutor(address, workers, max_retries=max_retries)
    raise ValueError(f"--executor must be one of {EXECUTORS}, got {kind!r}")
