"""The channel agents (beyond the thesis): the penalty as its own advantage term of weight w.

A short channel training run on the real env, with the penalty wrapper in ``mode="channel"`` around it,
gives pinned digests of its weights and per-epoch metrics, as ``tests/book/test_golden.py`` pins the
thesis's agent (run in a fresh process, so the numerics are pinned before torch loads).
"""

from __future__ import annotations

import clsafe  # noqa: F401  (first: pins the numerics before torch loads, clsafe.numerics)

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: The digests of :func:`channel_digests` under pinned numerics (as clsafe.doctor.GOLDEN for the base agent).
CHANNEL_GOLDEN = {
    "PPOLagrangian_metrics": "dfb792ffc1094d22",
    "PPOLagrangian_weights": "abd501b34e649fa3",
    "TRPOLagrangian_metrics": "fd595c79cc2a251c",
    "TRPOLagrangian_weights": "707ca7c57f62a824",
}

#: The short run: clsafe.doctor.GOLDEN_RUN's env, seeds and budget.
RUN = {"env": "PointGoal1", "layout_seed": 0, "seed": 0, "n_envs": 2, "n_steps": 500, "batch_size": 500,
       "total_timesteps": 3000, "d_s": 0.03, "P": 0.1, "w": 2.0}


def _sha(*chunks: bytes) -> str:
    h = hashlib.sha256()
    for c in chunks:
        h.update(c)
    return h.hexdigest()[:16]


def hazard_squares(layout):
    """chi-hat as a Formula: the layout's extents minus a square around every hazard (one clause each)."""
    import numpy as np

    from clsafe.support import Formula

    rows, clauses = [], []
    r = float(layout.hazards_size)
    for cx, cy in np.asarray(layout.hazards, dtype=float):
        base = len(rows)
        rows += [(1.0, 0.0, cx - r), (-1.0, 0.0, -(cx + r)), (0.0, 1.0, cy - r), (0.0, -1.0, -(cy + r))]
        clauses.append(tuple(range(base, base + 4)))
    return Formula.cnf(np.array(rows).reshape(-1, 3), clauses, area=layout.extents)


def channel_agent(algo: str, venv, run: dict):
    from clsafe.agents import PPOLagrangian, TRPOLagrangian

    cls = {"PPOLagrangian": PPOLagrangian, "TRPOLagrangian": TRPOLagrangian}[algo]
    kw = {"target_kl": 0.02} if algo == "PPOLagrangian" else {}
    return cls("MlpPolicy", venv, n_steps=run["n_steps"], batch_size=run["batch_size"], cost_limit=5.0,
               seed=run["seed"], penalty_advantage_weight=run["w"], **kw)


def channel_digests(run: dict | None = None) -> dict[str, str]:
    """Train each channel agent briefly on the penalised env; the digests of its weights and metrics rows."""
    import torch

    from clsafe.envs import make_layout, make_vec_env
    from clsafe.penalty import VecNeighbourhoodPenalty
    from clsafe.pipeline import seed_everything

    run = {**RUN, **(run or {})}
    torch.set_num_threads(1)
    formula = hazard_squares(make_layout(run["env"], run["layout_seed"]))
    out = {}
    for algo in ("PPOLagrangian", "TRPOLagrangian"):
        seed_everything(run["seed"])
        venv = make_vec_env(run["env"], run["n_envs"], seed=run["seed"], layout_seed=run["layout_seed"])
        venv = VecNeighbourhoodPenalty(venv, formula, run["d_s"], P=run["P"], mode="channel")
        model = channel_agent(algo, venv, run)
        model.learn(run["total_timesteps"])
        assert model.rollout_buffer.penalties.any(), "the last rollout held no penalty: the channel term was not used"
        state = model.policy.state_dict()
        out[f"{algo}_weights"] = _sha(*(k.encode() + state[k].detach().cpu().numpy().tobytes() for k in sorted(state)))
        out[f"{algo}_metrics"] = _sha(json.dumps(model.epoch_metrics, sort_keys=True).encode())
        venv.close()
    return out


def test_a_short_channel_run_gives_the_pinned_digests():
    from clsafe import numerics

    env = {k: v for k, v in os.environ.items() if k not in ("CLSAFE_NUMERICS", *numerics.pinned_environment())}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, __file__], env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == CHANNEL_GOLDEN


if __name__ == "__main__":
    print(json.dumps(channel_digests(), sort_keys=True))
