"""The shielded test stage (beyond the thesis): the first agent's test episodes with a shield from a formula.

The shield (:mod:`clsafe.shield`) guards the first agent's actions at test time with the formula of §5.2.1 that
the second agents are penalised with (``formula_regime="trajectories"``: :func:`learn_formula_for` of the clean
trajectories, extended past the extents by :func:`outside_is_safe`), with the formula learned from the clean
trajectories and the cost events (``"cost_events"``), or with the true hazards (``"oracle"``:
:func:`clsafe.shield.hazard_formula`). The episodes are those of the unshielded test (:func:`test_agent`, the same
seeds), so each row differs from the first agent's only by the shield.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from clsafe import numerics
from clsafe.artifacts import atomic_write_json
from clsafe.pipeline._common import save_npz, store
from clsafe.pipeline.agents import first_agent
from clsafe.pipeline.episodes import _LATER_FIELDS, percentage_outside, test_agent, test_config
from clsafe.pipeline.formulas import learn_formula_for, outside_is_safe, trajectories

__all__ = ["shielded_test", "shielded_test_config", "make_shield", "shield_settings", "SHIELD_REGIMES"]

#: Where a shield's formula comes from: the second agents' formula (the clean trajectories'), the formula learned
#: from the clean trajectories and the cost events of the same test episodes (:func:`learn_formula_for`'s
#: ``negatives=True``), or the true hazards.
SHIELD_REGIMES = ("trajectories", "cost_events", "oracle")


def shield_settings() -> dict:
    """The shield's settings that enter the key: :mod:`clsafe.shield`'s defaults (chosen by measurement)."""
    from clsafe import shield

    settings = {"horizon": shield.DEFAULT_HORIZON, "candidates": shield.DEFAULT_CANDIDATES.tolist(),
                "slowdowns": list(shield.DEFAULT_SLOWDOWNS), "resolution": shield.DEFAULT_RESOLUTION,
                "map_margin": shield.DEFAULT_MAP_MARGIN, "forward_weight": shield.DEFAULT_FORWARD_WEIGHT,
                "ring_scale": shield.DEFAULT_RING_SCALE, "neighbourhood": True}
    if shield.DEFAULT_DEPTH:  # in the key only when on
        settings["depth"] = True
    return settings


def _check_regime(formula_regime: str) -> None:
    if formula_regime not in SHIELD_REGIMES:
        raise ValueError(f"formula_regime must be 'trajectories' (the second agents' formula), 'cost_events' (the "
                         f"formula learned with the cost events) or 'oracle' (the true hazards), got {formula_regime!r}")


def make_shield(prof: Mapping[str, Any], env: str, seed: int, formula_regime: str = "trajectories"):
    """The shield of ``env`` / layout ``seed``: ``(shield, formula_key)``.

    Args:
        prof: the profile.
        env: a :data:`clsafe.envs.PRESETS` name.
        seed: the layout seed, the first agent's.
        formula_regime: ``"trajectories"`` (the learned formula the second agents use), ``"cost_events"`` (the
            formula learned with the cost events) or ``"oracle"``.
    """
    from clsafe.envs import make_layout
    from clsafe.shield import Shield, hazard_formula

    _check_regime(formula_regime)
    layout = make_layout(env, seed)
    d_s = float(trajectories(prof, env, seed).step_distance())  # the rings of §4.3.1, as the second agents'
    if formula_regime == "oracle":
        formula, key = hazard_formula(layout), f"hazards {env} layout {int(seed)}"
    else:
        learned, info = learn_formula_for(prof, env, seed, negatives=formula_regime == "cost_events")
        formula, key = outside_is_safe(learned, layout.extents), info["hash"]
    s = shield_settings()
    sh = Shield(formula, layout, d_s if s["neighbourhood"] else None, horizon=s["horizon"],
                candidates=np.array(s["candidates"]), slowdowns=s["slowdowns"], env_config=env,
                resolution=s["resolution"], map_margin=s["map_margin"], forward_weight=s["forward_weight"],
                ring_scale=s["ring_scale"], depth=s.get("depth", False))
    return sh, key


def shielded_test_config(prof: Mapping[str, Any], agent: str, agent_seed: int, formula: str, d_s: float,
                         formula_regime: str) -> dict:
    """The config (and so the artifact key) of a shielded test (:func:`shielded_test`).

    Args:
        prof: the profile (the unshielded test's knobs, :func:`test_config`).
        agent: the tested agent's key.
        agent_seed: its training seed (the episodes' seeds, as its unshielded test's).
        formula: the shield formula's key (the learned formula's hash, or the hazards' name).
        d_s: the ring radius of §4.3.1.
        formula_regime: one of :data:`SHIELD_REGIMES`.
    """
    config = test_config(prof, agent, agent_seed)
    config.update(stage="shielded_test", shield={"formula": formula, "formula_regime": formula_regime,
                                                 "d_s": float(d_s), **shield_settings()})
    return config


def shielded_test(prof: Mapping[str, Any], env: str, seed: int, *, formula_regime: str = "trajectories",
                  progress: bool = True) -> dict:
    """The first agent of ``env`` / ``seed`` tested with a shield (:func:`make_shield`), on its test's episodes.

    Returns what :func:`test_agent` returns, and ``ShieldedStepShare`` (the share of steps whose action the
    shield replaced), ``EpShielded`` (those steps per episode) and ``WallSeconds`` (the episodes' wall time).
    """
    _check_regime(formula_regime)
    run = first_agent(prof, env, seed)
    sh, key = make_shield(prof, env, seed, formula_regime)
    config = shielded_test_config(prof, run.hash, run.config["seed"], key, sh.d_s, formula_regime)

    def build(out: Path) -> None:
        from clsafe.agents import evaluate

        numerics.check_torch()
        venv = run.make_vec_env(config["batch"]) if "batch" in config else run.make_env()
        t0 = time.perf_counter()
        ev = evaluate(run.model, venv, config["n_episodes"], deterministic=config["deterministic"],
                      record_every=config["record_every"], seed=config["seed"], progress_bar=progress, shield=sh)
        wall = time.perf_counter() - t0
        save_npz(out / "evaluation.npz", ep_ret=ev.ep_ret, ep_cost=ev.ep_cost, ep_len=ev.ep_len,
                 positions=ev.positions, position_episode=ev.position_episode, position_step=ev.position_step,
                 record_every=np.array(ev.record_every), ep_shielded=ev.ep_shielded,
                 **{k: getattr(ev, k) for k in _LATER_FIELDS})
        atomic_write_json(out / "summary.json", ev.summary())
        atomic_write_json(out / "info.json", {"WallSeconds": wall})  # the load's, not the config's: kept apart

    path = store(prof).get_or_build("shielded_test", config, build)
    with np.load(path / "evaluation.npz") as z:
        data = {k: z[k] for k in z.files}
    summary = json.loads((path / "summary.json").read_text())
    summary.update(json.loads((path / "info.json").read_text()))
    return {"EpRet": data["ep_ret"], "EpCost": data["ep_cost"], "EpLen": data["ep_len"],
            "EpShielded": data["ep_shielded"], **summary,
            "PercentageOutside": percentage_outside(data["positions"], env, seed),
            "npz": path / "evaluation.npz", "hash": path.name, "agent": config["agent"], "regime": formula_regime}

