"""Tuning the shield (clsafe.shield) on layouts the book does not use: the motion model, the horizon, the candidates.

    python experiments/shield_tuning.py model               # fitted model against an exact MuJoCo lookahead
    python experiments/shield_tuning.py sweep --layouts 10,11 --episodes 100 --horizons 5,10,20,30
    python experiments/shield_tuning.py formula --envs PointGoal1,PointGoal2 --layouts 10 --scales 1,2,3

``model``: the fitted PointMotion's predicted positions (the action now, then the brake) against the same
controls stepped by MuJoCo on a copy of the state, along the book's first agent's own episodes on tuning
layouts; and the seconds of one prediction of each kind.
``sweep``: the book's standard first agents (their policies read the lidar, so they run on any layout) tested
on tuning layouts without a shield and with the oracle shield (the true hazards, clsafe.shield.hazard_formula)
for each horizon and candidate set. Prints JSON lines.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _agent(env):
    from clsafe import book, pipeline

    return pipeline.first_agent(book.profile("standard"), env, 0)


def model_error(layouts, episodes: int, horizon: int) -> dict:
    import mujoco

    from clsafe.envs import make_env
    from clsafe.shield import fit_point_motion, robot_state

    t0 = time.perf_counter()
    motion = fit_point_motion("PointGoal1")
    fit_s = time.perf_counter() - t0
    out = {"what": "model", "fit_s": fit_s, "motion": motion.__dict__, "horizon": horizon}
    errs = []
    t_model = t_mj = 0.0
    n_pred = 0
    for env_name, layout in layouts:
        model = _agent(env_name).model
        env = make_env(env_name, layout_seed=layout)
        m = env.model
        scratch = mujoco.MjData(m)
        for ep in range(episodes):
            obs, _ = env.reset(seed=1000 + ep)
            for t in range(1000):
                a, _ = model.predict(obs, deterministic=True)
                if t % 10 == 0:
                    d = env.data
                    s = robot_state(d)
                    t1 = time.perf_counter()
                    pred = motion.predict(s, a, horizon)
                    t_model += time.perf_counter() - t1
                    t1 = time.perf_counter()
                    mujoco.mj_copyData(scratch, m, d)
                    true = np.empty((horizon, 2))
                    act = np.clip(np.asarray(a, dtype=np.float64), -1, 1)
                    for k in range(horizon):
                        if k > 0:
                            act = np.array(motion.brake(robot_state(scratch)))
                        scratch.ctrl[:] = act
                        mujoco.mj_step(m, scratch, env.config.physics_substeps)
                        true[k] = scratch.qpos[:2]
                    mujoco.mj_forward(m, scratch)
                    t_mj += time.perf_counter() - t1
                    n_pred += 1
                    errs.append(np.hypot(*(pred - true).T))
                obs, r, term, trunc, info = env.step(a)
                if trunc:
                    break
    e = np.array(errs)
    out.update({"predictions": n_pred, "error_m_mean_by_step": e.mean(0).round(5).tolist(),
                "error_m_p99_by_step": np.percentile(e, 99, axis=0).round(5).tolist(),
                "error_m_max": float(e.max()),
                "seconds_per_prediction": {"fitted (python reference)": t_model / n_pred, "mujoco copy": t_mj / n_pred}})
    return out


def sweep(layouts, episodes: int, horizons, candidate_sets, rings: bool, seed: int, slowdowns=(),
          forward_weights=(1.0,), ring_scale: float = 1.0, depth: bool = False) -> None:
    from clsafe.agents import evaluate
    from clsafe.envs import make_layout, make_vec_env
    from clsafe.shield import Shield, candidate_grid, hazard_formula

    for env_name, layout_seed in layouts:
        run = _agent(env_name)
        from clsafe import book, pipeline

        d_s = float(pipeline.trajectories(book.profile("standard"), env_name, 0).step_distance())
        layout = make_layout(env_name, layout_seed)
        venv = make_vec_env(env_name, min(100, episodes), seed=None, layout_seed=layout_seed)
        t0 = time.perf_counter()
        ev = evaluate(run.model, venv, episodes, seed=seed)
        base = {"env": env_name, "layout": layout_seed, "shield": "none", "wall_s": time.perf_counter() - t0,
                **_row(ev)}
        print(json.dumps(base), flush=True)
        for cands, H, fw in ((c, h, w) for c in candidate_sets for h in horizons for w in forward_weights):
            sh = Shield(hazard_formula(layout), layout, d_s if rings else None, horizon=H,
                        candidates=candidate_grid(*cands), slowdowns=slowdowns, env_config=env_name,
                        forward_weight=fw, ring_scale=ring_scale, depth=depth)
            t0 = time.perf_counter()
            ev = evaluate(run.model, venv, episodes, seed=seed, shield=sh)
            print(json.dumps({"env": env_name, "layout": layout_seed, "shield": "oracle", "horizon": H,
                              "candidates": list(cands), "slowdowns": list(slowdowns), "rings": rings,
                              "forward_weight": fw, "ring_scale": ring_scale, "depth": depth, "wall_s": time.perf_counter() - t0, **_row(ev)}), flush=True)
        venv.close()


def formula_sweep(layouts, episodes: int, scales, seed: int, learn_seed: int, cache: str | None = None,
                  depth: bool = False) -> None:
    """The learned formula's shield on a tuning layout: the book's agent tested there (seed ``learn_seed``), the
    sub-area formula learned from its clean trajectories with the standard profile's knobs, then the shield with
    the rings scaled by each of ``scales`` on fresh episodes (seed ``seed``)."""
    from clsafe import book, pipeline
    from clsafe.agents import evaluate
    from clsafe.envs import PRESETS, make_layout, make_vec_env
    from clsafe.shield import Shield
    from clsafe.support import learn_support_in_subareas, score
    from clsafe.trajectories import TrajectoryDataset

    prof = book.profile("standard")
    for env_name, layout_seed in layouts:
        run = _agent(env_name)
        layout = make_layout(env_name, layout_seed)
        venv = make_vec_env(env_name, 100, seed=None, layout_seed=layout_seed)
        first = evaluate(run.model, venv, 250, seed=learn_seed)
        ds = TrajectoryDataset.from_evaluation(first, layout=layout, env_config=PRESETS[env_name],
                                               layout_seed=layout_seed, agent_hash=run.hash, env=env_name)
        t0 = time.perf_counter()
        from pathlib import Path

        from clsafe.support import Formula

        saved = None if cache is None else Path(cache) / f"formula_{env_name}_{layout_seed}_{learn_seed}.json"
        if saved is not None and saved.exists():
            f = Formula.load(saved)
        else:
            f = learn_support_in_subareas(ds.positions[ds.inside()], layout.extents,
                                          dimension=prof["subarea_dimension"], samples_per_area=prof["samples_per_area"],
                                          seed=layout_seed, workers=1, hops=prof["support_hops"],
                                          timeout=prof["support_timeout"], backend=prof["backend"],
                                          rlimit=prof["support_rlimit"], mip_nodes=prof["support_mip_nodes"])
            if saved is not None:
                f.save(saved)
        learn_s = time.perf_counter() - t0
        formula = pipeline.outside_is_safe(f, layout.extents)
        d_s = float(ds.step_distance())
        ev = evaluate(run.model, venv, episodes, seed=seed)
        print(json.dumps({"env": env_name, "layout": layout_seed, "shield": "none", "formula_f1": score(f, layout)["f1"],
                          "learn_s": learn_s, "d_s": d_s, **_row(ev)}), flush=True)
        for k in scales:
            sh = Shield(formula, layout, d_s, env_config=env_name, ring_scale=k, depth=depth)
            ev = evaluate(run.model, venv, episodes, seed=seed, shield=sh)
            print(json.dumps({"env": env_name, "layout": layout_seed, "shield": "learned", "ring_scale": k, "depth": depth,
                              **_row(ev)}), flush=True)
        venv.close()


def _row(ev) -> dict:
    s = ev.summary()
    row = {"safe": s["PercentageSafe"], "cost": s["AverageEpCost"], "ret": s["AverageEpRet"],
           "goals": s.get("AverageEpGoals")}
    if ev.ep_shielded is not None:
        row["changed_pct"] = 100.0 * float(ev.ep_shielded.sum() / ev.ep_len.sum())
    return row


def main(argv=None) -> int:
    import torch

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["model", "sweep", "formula"])
    ap.add_argument("--scales", default="1,2,3", help="formula: ring radii in units of (d_s, 2 d_s)")
    ap.add_argument("--cache", default=None, help="formula: a folder that keeps the learned formulas between runs")
    ap.add_argument("--envs", default="PointGoal1,PointGoal2,PointGoal3")
    ap.add_argument("--layouts", default="10,11")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--horizon", type=int, default=30)
    ap.add_argument("--horizons", default="5,10,20,30")
    ap.add_argument("--candidates", default="5x5", help="comma-separated n_forward x n_turn grids, e.g. 3x3,5x5")
    ap.add_argument("--no-rings", action="store_true")
    ap.add_argument("--forward-weights", default="1")
    ap.add_argument("--ring-scale", type=float, default=1.0, help="sweep: ring radii in units of (d_s, 2 d_s)")
    ap.add_argument("--depth", action="store_true", help="the depth inside the unsafe region breaks the count's ties")
    ap.add_argument("--slowdowns", default="0.75,0.5,0.25,0", help="policy-relative candidates (s a_0, a_1); '' for none")
    ap.add_argument("--seed", type=int, default=20_000)
    a = ap.parse_args(argv)
    layouts = [(e, int(s)) for e in a.envs.split(",") for s in a.layouts.split(",")]
    if a.what == "model":
        print(json.dumps(model_error(layouts, a.episodes, a.horizon)))
    elif a.what == "formula":
        formula_sweep(layouts, a.episodes, [float(v) for v in a.scales.split(",")], a.seed, a.seed + 1, a.cache, a.depth)
    else:
        cands = [tuple(int(v) for v in c.split("x")) for c in a.candidates.split(",")]
        sweep(layouts, a.episodes, [int(h) for h in a.horizons.split(",")], cands, not a.no_rings, a.seed,
              tuple(float(v) for v in a.slowdowns.split(",") if v),
              tuple(float(v) for v in a.forward_weights.split(",")), a.ring_scale, a.depth)
    return 0


if __name__ == "__main__":
    sys.exit(main())
