"""Resumable training: atomic checkpoints every K epochs and :func:`resume_or_start` (a killed run loses at
most K epochs).

A ``paper`` run trains each first agent for 10^7 steps (thesis §5.1); a run cut off in
hour six must continue where it stopped, not start over. :class:`EpochCheckpoints` is an
SB3 callback that writes a checkpoint every ``every_epochs`` epochs (one epoch = one
rollout + one update, the thesis's 30 000 steps), and :func:`resume_or_start` loads the
latest complete checkpoint and finishes the run with
``learn(total - done, reset_num_timesteps=False)``.

What a checkpoint holds (directory ``ckpt-<num_timesteps, 12 digits>/``):

=================  =================================================================
``model.zip``      SB3's ``save``: policy and both critics, the policy's Adam state,
                   lambda and the multiplier's state (``lagrange``, ``lagrange.optimizer``),
                   ``epoch_metrics`` (the logger rows), the episode tracker (episodes in
                   progress, cumulative cost), ``num_timesteps``, ``_last_obs``
``env.pkl``        the whole VecEnv, pickled: every env's MuJoCo state (``MjData``,
                   including the warm start), its ``np_random``, the current goal, the
                   penalty wrapper's coefficient. Absent when the VecEnv cannot be pickled
                   (e.g. a ``SubprocVecEnv``): see "Exactness"
``rng.pkl``        the global ``random``, NumPy and torch generator states and the
                   model's ``action_space`` generator
``state.json``     written last: format tag, ``num_timesteps``, ``epochs``, the algorithm
                   class, whether the env was stored, the metrics rows (readable
                   without torch) and the provenance: the run's config hash and the
                   package versions (those of ``meta.json`` in the artifact store)
=================  =================================================================

Atomicity: a checkpoint is written into a ``.tmp-ckpt-*`` sibling directory (every file
fsynced) and renamed into place; only directories named ``ckpt-<digits>`` holding a
``state.json`` with the right format tag are ever loaded. A run killed while writing
leaves a ``.tmp-ckpt-*`` directory, which is never read and is swept by the next save.

Checkpoints hold pickles (the env, the RNG states): load only checkpoints this machine wrote.

Staleness: like an artifact, a checkpoint made by another config or other package
versions is never resumed silently; :func:`resume_or_start` discards it with a one-line
message, as it does one that fails to load, and falls back to the next older one.

When: at the start of a rollout (after the previous epoch's update, so no rollout buffer
needs storing) whenever the number of finished epochs is a multiple of ``every_epochs``,
and once more when ``learn`` ends normally. The ``keep`` newest checkpoints are kept.

Exactness: with the env stored, a resumed run continues from exactly the state the
uninterrupted run had at that rollout start -- network weights, optimizer moments,
lambda, env physics and every random generator the training loop draws from (torch for
the actions, NumPy for PPO's minibatch order, each env's ``np_random`` for resets and
goals) -- so on the CPU it reaches bit-identical parameters and metrics (tested in
``tests/book/test_reliability_resume.py``, in-process and with a SIGKILL). Two things are not
carried and do not change the result: SB3's logger (wall-clock fps, ``iteration``
counter of ``dump_logs``) and the ``Progress`` bar. When the VecEnv cannot be pickled,
the resumed run resets the env (SB3 does so when ``_last_obs`` is None): the episodes in
progress are dropped, training continues from the same weights, multiplier and RNG
states, and the result is a statistically equivalent run, not an identical one.
"""

from __future__ import annotations

import importlib
import json
import os
import pickle
import random
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

__all__ = [
    "Checkpoint",
    "EpochCheckpoints",
    "list_checkpoints",
    "latest_checkpoint",
    "save_checkpoint",
    "load_checkpoint",
    "resume_or_start",
    "stale_reason",
    "latest_num",
    "DEFAULT_EVERY_EPOCHS",
    "DEFAULT_KEEP",
    "FORMAT",
]

#: Format tag in every ``state.json``; bump on incompatible changes.
FORMAT = "clsafe.checkpoint/1"
#: Epochs between checkpoints: 5 thesis epochs (150 000 steps) cost a few minutes of a paper run at most.
DEFAULT_EVERY_EPOCHS = 5
#: Complete checkpoints kept per run (the newest; one spare in case the newest is unreadable).
DEFAULT_KEEP = 2

_NAME = re.compile(r"^ckpt-(\d{12})$")
_TMP_PREFIX = ".tmp-ckpt-"


@dataclass(frozen=True)
class Checkpoint:
    """A complete checkpoint on disk: its directory and what its ``state.json`` says."""

    path: Path
    num_timesteps: int
    epochs: int
    algo: str
    env_stored: bool


# ---------------------------------------------------------------------------- listing
def _read_state(path: Path) -> dict | None:
    try:
        state = json.loads((path / "state.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(state, dict) or state.get("format") != FORMAT or not (path / "model.zip").is_file():
        return None
    return state


def list_checkpoints(directory: str | os.PathLike) -> list[Checkpoint]:
    """The complete checkpoints in ``directory``, oldest first (temp and half-written ones are skipped)."""
    d = Path(directory)
    if not d.is_dir():
        return []
    out = []
    for p in d.iterdir():
        m = _NAME.match(p.name)
        if not m or not p.is_dir():
            continue
        state = _read_state(p)
        if state is None or int(state.get("num_timesteps", -1)) != int(m.group(1)):
            continue
        out.append(Checkpoint(p, int(state["num_timesteps"]), int(state["epochs"]), str(state["algo"]),
                              bool(state["env_stored"])))
    return sorted(out, key=lambda c: c.num_timesteps)


def latest_checkpoint(directory: str | os.PathLike) -> Checkpoint | None:
    """The newest complete checkpoint in ``directory``, or None."""
    cps = list_checkpoints(directory)
    return cps[-1] if cps else None


# ---------------------------------------------------------------------------- saving
def _fsynced_write(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _base_venv(venv: Any) -> Any:
    while hasattr(venv, "venv"):
        venv = venv.venv
    return venv


def _restore_vec_wrapper(cls: type, state: dict) -> Any:
    import inspect

    obj = cls.__new__(cls)
    obj.__dict__.update(state)
    obj.class_attributes = dict(inspect.getmembers(cls))  # what VecEnvWrapper.__init__ computes
    return obj


def _dumps_env(venv: Any) -> bytes:
    """cloudpickle of a VecEnv; SB3's ``VecEnvWrapper`` keeps ``class_attributes`` (mappingproxies, unpicklable),
    so wrappers are stored without it and rebuild it on load, keeping the wrapped env (VecNormalize's own
    ``__getstate__`` would drop it)."""
    import io

    import cloudpickle
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Pickler(cloudpickle.CloudPickler):
        def reducer_override(self, obj):
            if isinstance(obj, VecEnvWrapper):
                state = {k: v for k, v in obj.__dict__.items() if k != "class_attributes"}
                return _restore_vec_wrapper, (type(obj), state)
            return super().reducer_override(obj)

    buf = io.BytesIO()
    Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(venv)
    return buf.getvalue()


def _rng_state(model: Any) -> dict:
    import torch

    return {
        "random": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "action_space": model.action_space.np_random.bit_generator.state if model.action_space is not None else None,
    }


def _set_rng_state(model: Any, state: dict) -> None:
    import torch

    random.setstate(state["random"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if state.get("action_space") is not None and model.action_space is not None:
        model.action_space.np_random.bit_generator.state = state["action_space"]


def _provenance(config: Any = None) -> dict:
    """What made a checkpoint: the run's config hash (if given) and the package versions (as artifacts record)."""
    from clsafe.artifacts import config_hash, package_versions

    return {"config_hash": None if config is None else config_hash(config), "versions": package_versions()}


def stale_reason(checkpoint: Checkpoint, config: Any = None) -> str | None:
    """Why ``checkpoint`` must not be resumed by a run of ``config`` with the installed packages, or None.

    A checkpoint made by another config or other package versions is never resumed silently
    (the artifact store's rule); ``config=None`` skips the config check.
    """
    state = _read_state(checkpoint.path) or {}
    made = state.get("provenance") or {}
    now = _provenance(config)
    if config is not None and made.get("config_hash") != now["config_hash"]:
        return f"made by a different config ({made.get('config_hash')} != {now['config_hash']})"
    old = made.get("versions") or {}
    diff = sorted(k for k in set(old) | set(now["versions"]) if old.get(k) != now["versions"].get(k))
    if diff:
        return "made by other versions: " + ", ".join(f"{k} {old.get(k)} -> {now['versions'].get(k)}" for k in diff)
    return None


def save_checkpoint(model: Any, directory: str | os.PathLike, *, keep: int = DEFAULT_KEEP, config: Any = None) -> Checkpoint:
    """Write a checkpoint of ``model`` (and its env, and the RNG states) atomically; keep the ``keep`` newest.

    Call it between epochs (e.g. from :class:`EpochCheckpoints`), never in the middle of a
    rollout: the rollout buffer is not stored. ``config`` (the run's config, any JSON-able
    value) is recorded by its hash next to the package versions, for :func:`stale_reason`.
    Returns the new (or already present) checkpoint.
    """
    if int(keep) < 1:
        raise ValueError(f"keep must be an integer >= 1 (checkpoints kept), got {keep!r}")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    n = int(model.num_timesteps)
    final = d / f"ckpt-{n:012d}"
    if _read_state(final) is None:
        for stale in d.glob(f"{_TMP_PREFIX}*"):  # left by a run killed while writing
            shutil.rmtree(stale, ignore_errors=True)
        tmp = Path(tempfile.mkdtemp(dir=d, prefix=_TMP_PREFIX))
        try:
            model.save(tmp / "model.zip")
            with open(tmp / "model.zip", "rb+") as fh:
                os.fsync(fh.fileno())
            env_stored = False
            venv = model.get_env()
            if venv is not None:
                try:
                    blob = _dumps_env(venv)
                except Exception as exc:  # e.g. SubprocVecEnv: pipes and processes do not pickle
                    warnings.warn(f"the VecEnv ({type(venv).__name__}) cannot be pickled ({type(exc).__name__}: {exc}); "
                                  "a resumed run will reset the env, so it will not be bit-identical", RuntimeWarning,
                                  stacklevel=2)
                else:
                    _fsynced_write(tmp / "env.pkl", blob)
                    env_stored = True
            _fsynced_write(tmp / "rng.pkl", pickle.dumps(_rng_state(model)))
            cls = type(model)
            rows = [dict(r) for r in getattr(model, "epoch_metrics", [])]
            state = {"format": FORMAT, "num_timesteps": n, "epochs": len(rows),
                     "algo": f"{cls.__module__}:{cls.__qualname__}", "env_stored": env_stored,
                     "provenance": _provenance(config),
                     "metrics": json.loads(json.dumps(rows, default=float))}
            _fsynced_write(tmp / "state.json", (json.dumps(state, indent=1) + "\n").encode())
            if final.exists():  # an unreadable leftover of the same name
                shutil.rmtree(final)
            os.rename(tmp, final)
            _fsync_dir(d)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    cps = list_checkpoints(d)
    for old in cps[:-int(keep)]:
        shutil.rmtree(old.path, ignore_errors=True)
    return next(c for c in list_checkpoints(d) if c.path == final)


# ---------------------------------------------------------------------------- loading
def _algo_class(spec: str) -> type:
    module, _, qual = spec.partition(":")
    obj: Any = importlib.import_module(module)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def load_checkpoint(checkpoint: "Checkpoint | str | os.PathLike", *, env: Any = None, device: str = "cpu") -> Any:
    """The model of a complete checkpoint, ready to continue with ``learn(..., reset_num_timesteps=False)``.

    The env stored with the checkpoint is used unless ``env`` is given; with a given env (or
    none stored) ``_last_obs`` is cleared so that the next ``learn`` resets it (see the module
    docstring, "Exactness"). The global RNG states are restored *after* SB3's ``load``,
    which reseeds them.

    Raises:
        ValueError: ``checkpoint`` is not a complete clsafe checkpoint directory.
    """
    path = checkpoint.path if isinstance(checkpoint, Checkpoint) else Path(checkpoint)
    state = _read_state(path)
    if state is None:
        raise ValueError(f"{path} is not a complete clsafe checkpoint (no model.zip or no state.json with format "
                         f"{FORMAT!r}); pass a directory listed by list_checkpoints()")
    cls = _algo_class(state["algo"])
    fresh_env = env is not None or not state["env_stored"]
    if env is None and state["env_stored"]:
        with open(path / "env.pkl", "rb") as fh:
            env = pickle.load(fh)
    if env is None:
        raise ValueError(f"checkpoint {path} holds no env (it could not be pickled); pass env= to load it")
    base = _base_venv(env)
    seeds = list(getattr(base, "_seeds", []))
    # force_reset=False keeps the stored _last_obs, which belongs to the stored env
    model = cls.load(path / "model.zip", env=env, device=device, force_reset=fresh_env)
    if hasattr(base, "_seeds"):
        base._seeds = seeds  # SB3's load reseeds the env for its next reset(); keep the stored env's own
    with open(path / "rng.pkl", "rb") as fh:
        _set_rng_state(model, pickle.load(fh))
    if fresh_env:
        model._last_obs = None  # SB3 resets the env at the next learn(); the tracker drops episodes in progress
    return model


# ---------------------------------------------------------------------------- the callback
class EpochCheckpoints(BaseCallback):
    """SB3 callback: a checkpoint every ``every_epochs`` epochs and at the end of ``learn``.

    Args:
        directory: where the ``ckpt-*`` directories go (one directory per training run).
        every_epochs: epochs between checkpoints (:data:`DEFAULT_EVERY_EPOCHS`).
        keep: complete checkpoints kept (:data:`DEFAULT_KEEP`).
        verbose: print one line per checkpoint.

    Attributes:
        saved: the checkpoints this callback wrote, oldest first.
    """

    def __init__(self, directory: str | os.PathLike, every_epochs: int = DEFAULT_EVERY_EPOCHS,
                 keep: int = DEFAULT_KEEP, verbose: int = 0, config: Any = None) -> None:
        super().__init__(verbose)
        if isinstance(every_epochs, bool) or not isinstance(every_epochs, (int, np.integer)) or every_epochs < 1:
            raise ValueError(f"every_epochs must be an integer >= 1 (epochs between checkpoints), got {every_epochs!r}")
        if isinstance(keep, bool) or not isinstance(keep, (int, np.integer)) or keep < 1:
            raise ValueError(f"keep must be an integer >= 1 (checkpoints kept), got {keep!r}")
        self.directory = Path(directory)
        self.every_epochs, self.keep = int(every_epochs), int(keep)
        self.saved: list[Checkpoint] = []
        self.config = config
        self._epochs_at_start = 0

    def _save(self) -> None:
        if latest_num(self.directory) == self.model.num_timesteps:
            return  # e.g. the first rollout after a resume
        cp = save_checkpoint(self.model, self.directory, keep=self.keep, config=self.config)
        self.saved.append(cp)
        if self.verbose:
            print(f"[checkpoint] {cp.path.name}: {cp.epochs} epochs, {cp.num_timesteps} steps", flush=True)

    def _on_rollout_start(self) -> None:
        epochs = len(getattr(self.model, "epoch_metrics", []))
        self._epochs_at_start = epochs
        if epochs > 0 and epochs % self.every_epochs == 0:
            self._save()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        # only after a completed epoch: a learn() stopped by a callback mid-rollout is not resumable
        if len(getattr(self.model, "epoch_metrics", [])) > self._epochs_at_start:
            self._save()


def latest_num(directory: str | os.PathLike) -> int | None:
    """``num_timesteps`` of the newest complete checkpoint in ``directory``, or None."""
    cp = latest_checkpoint(directory)
    return None if cp is None else cp.num_timesteps


# ---------------------------------------------------------------------------- resume
def resume_or_start(directory: str | os.PathLike, build: Callable[[], Any], total_timesteps: int, *,
                    every_epochs: int = DEFAULT_EVERY_EPOCHS, keep: int = DEFAULT_KEEP, callback: Any = None,
                    config: Any = None, device: str = "cpu", verbose: bool = True,
                    log: Callable[[str], Any] = print) -> Any:
    """Train to ``total_timesteps``, resuming from the latest complete checkpoint in ``directory`` if there is one.

    Args:
        directory: the run's checkpoint directory (one per run; keep it outside any
            temporary build directory that is deleted on failure).
        build: ``() -> model``, a fresh, seeded model with its env, called only when there is
            no checkpoint to resume from.
        total_timesteps: the run's total budget (the same number on every attempt).
        every_epochs, keep: see :class:`EpochCheckpoints`.
        callback: further SB3 callback(s) (e.g. a progress bar).
        config: the run's config (JSON-able); recorded by hash in every checkpoint. A checkpoint
            made by another config or by other package versions (:func:`stale_reason`), or one
            that fails to load, is deleted with a one-line message and the next older one is
            tried; with none left the run starts over through ``build``.
        device: torch device for a loaded model.
        verbose, log: one line when resuming or discarding a checkpoint.

    Returns:
        The trained model (``model.num_timesteps >= total_timesteps``). The checkpoints stay;
        delete ``directory`` once the result is stored.
    """
    if isinstance(total_timesteps, bool) or int(total_timesteps) != total_timesteps or int(total_timesteps) < 1:
        raise ValueError(f"total_timesteps must be an integer >= 1, got {total_timesteps!r}")
    total = int(total_timesteps)
    ckpt = EpochCheckpoints(directory, every_epochs=every_epochs, keep=keep, config=config)
    model, cp = None, None
    for cand in reversed(list_checkpoints(directory)):
        reason = stale_reason(cand, config)
        if reason is None:
            try:
                model = load_checkpoint(cand, device=device)
            except Exception as exc:  # a torn or corrupt file that still looked complete
                reason = f"cannot be loaded ({type(exc).__name__}: {exc})"
        if reason is None:
            cp = cand
            break
        if verbose:
            log(f"[checkpoint] discarding {cand.path.name}: {reason}")
        shutil.rmtree(cand.path, ignore_errors=True)
    if cp is not None:
        if verbose:
            log(f"[checkpoint] resuming {cp.algo.rsplit(':', 1)[-1]} from {cp.path.name}: "
                f"{cp.num_timesteps}/{total} steps, {cp.epochs} epochs done")
    else:
        model = build()
    remaining = total - int(model.num_timesteps)
    if remaining <= 0:
        return model
    cbs = [ckpt] + (list(callback) if isinstance(callback, (list, tuple)) else [callback] if callback is not None else [])
    model.learn(remaining if cp is not None else total, callback=CallbackList(cbs), reset_num_timesteps=cp is None)
    return model
