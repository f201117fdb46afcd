"""One grid task in a worker: its dependencies unpacked into a scratch store, the stage run, its artifacts as tars.

Fault hook for the tests: ``CLSAFE_GRID_FAULT="kill-once:<stage>:<marker dir>"`` makes the first
attempt of each task of ``<stage>`` kill its own process (SIGKILL); ``"raise:<stage>"`` makes it raise.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Mapping

from clsafe.grid.stages import STAGE_FUNCTIONS
from clsafe.grid.transport import commit_artifact, tar_artifact

__all__ = ["FAULT_ENV", "run_task"]

FAULT_ENV = "CLSAFE_GRID_FAULT"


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
            STAGE_FUNCTIONS[task["stage"]](prof, **task["params"])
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
