"""What every stage of :mod:`clsafe.pipeline` shares: the store, the env check, file helpers, the training bars.

A stage finds its store and whether to draw a training bar in the profile it is given
(:class:`clsafe.config.Profile`): a grid task hands its stages a profile with a scratch store and no bars
(the driver shows one bar for the whole grid).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from clsafe import config


def store(prof):
    """The artifact store ``prof`` names (:func:`clsafe.config.store`)."""
    return config.store(prof)


def training_bars(prof) -> bool:
    """Whether a training run of ``prof`` draws its progress bar (:attr:`clsafe.config.Profile.training_bars`)."""
    return bool(getattr(prof, "training_bars", True))


def env_name(env: str) -> str:
    """``env`` if it names a :data:`clsafe.envs.PRESETS` preset; a ValueError listing them if not."""
    from clsafe.envs import PRESETS

    if env not in PRESETS:
        raise ValueError(f"unknown environment {env!r}; the profiles name presets {sorted(PRESETS)}")
    return env


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """``np.savez`` of ``arrays`` written atomically to ``path``."""
    import io

    from clsafe.artifacts import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def jsonable_details(details: list) -> list:
    """``details`` as plain JSON (arrays as lists, anything else unknown as its ``str``)."""
    import json as _json

    return _json.loads(_json.dumps(details, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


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
                self.bar.set_postfix(bar_postfix(rows), refresh=False)
            self.bar.refresh()

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            self.bar.n = min(self.num_timesteps, self.total)
            self.bar.close()

    return Progress


def bar_postfix(rows: list[dict]) -> dict[str, str]:
    """The training bar's ``ret``, ``cost`` and ``lam``: the latest epoch that finished an episode.

    With many robots an epoch can end before any episode does (16 robots, 625 steps each, against
    1000-step episodes), and its AverageEpRet/AverageEpCost are NaN; the bar then keeps the last epoch
    that measured them, marked ``(epoch k)``, or shows ``-`` before the first.
    """
    lam = rows[-1].get("Lambda", float("nan"))
    measured = [r for r in rows if math.isfinite(float(r.get("AverageEpCost", float("nan"))))]
    out = {"ret": "-", "cost": "-", "lam": f"{lam:.2f}"}
    if measured:
        r = measured[-1]
        out["ret"], out["cost"] = f"{r['AverageEpRet']:.1f}", f"{r['AverageEpCost']:.1f}"
        if r is not rows[-1]:
            out["cost"] += f" (epoch {r.get('Epoch', len(measured) - 1)})"
    return out


def progress_bar(total: int, desc: str):
    """A tqdm bar over ``total`` steps, with the last epoch's return, cost, lambda."""
    return _progress_cls()(total, desc)
