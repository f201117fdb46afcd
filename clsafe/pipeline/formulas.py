"""The constraint-learning stages (thesis §4.2, §5.2): the clean trajectories and the formulas learned from them.

=========================  ===================================  ==============================
artifact                   helper                               thesis
=========================  ===================================  ==============================
clean trajectories         :func:`trajectories`                 §4.2.1, §5.2
formula (sub-areas)        :func:`learn_formula_for`            §5.2.1, Algorithm 4, Eq. 5.2
formula (whole area)       :func:`learn_whole_area`             §4.2.2-4.2.3, Algorithms 1-3
=========================  ===================================  ==============================

:func:`data_ceiling` (not cached) bounds what the trajectories allow a positive-only learner, and
:func:`outside_is_safe` extends a learned formula past the data's extents for the second agents' penalty.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from clsafe.artifacts import atomic_write_json, atomic_write_text, config_hash
from clsafe.pipeline._common import jsonable_details, save_npz, store
from clsafe.pipeline.agents import first_agent
from clsafe.pipeline.episodes import evaluation_from_npz, test_agent
from clsafe.support import smtlib

__all__ = ["trajectories", "trajectories_config", "fits", "learn_formula_for", "formula_config", "FORMULA_KNOBS",
           "subarea_samples", "learn_whole_area", "whole_area_config", "WHOLE_AREA_KNOBS", "learner_defaults",
           "data_ceiling", "outside_is_safe", "has_cost_events"]


# ---------------------------------------------------------------------------- trajectories
def trajectories(prof: Mapping[str, Any], env: str, seed: int):
    """The clean trajectory dataset of the first agent of ``env``/``seed`` (§4.2.1, §5.2)."""
    from clsafe.envs import PRESETS, make_layout
    from clsafe.trajectories import TrajectoryDataset

    run = first_agent(prof, env, seed)
    test = test_agent(prof, run)
    config = trajectories_config(test["hash"])

    def build(out: Path) -> None:
        ev = evaluation_from_npz(test["npz"])
        layout = make_layout(env, seed)
        ds = TrajectoryDataset.from_evaluation(ev, layout=layout, env_config=PRESETS[env], layout_seed=seed,
                                               agent_hash=run.hash, env=env)
        if len(ds) == 0:  # never store a dataset that every later load would refuse
            raise ValueError(f"no clean test episode (EpCost == 0) among {len(ev.ep_cost)} of agent {run.hash}: "
                             "raise test_episodes in book.toml or train the first agent longer")
        ds.save(out / "trajectories.npz")

    path = store(prof).get_or_build("trajectories", config, build)
    return TrajectoryDataset.load(path / "trajectories.npz")


def trajectories_config(test: str) -> dict:
    """The config (and so the artifact key) of the clean trajectories of one test (:func:`trajectories`).

    Args:
        test: the key of the first agent's test episodes (the hash of their
            :func:`~clsafe.pipeline.episodes.test_config`).
    """
    return {"stage": "trajectories", "test": test}


# ---------------------------------------------------------------------------- formula
def learn_formula_for(prof: Mapping[str, Any], env: str, seed: int, *, regime: str = "trajectories",
                      settings: Mapping[str, Any] | None = None, negatives: bool = False,
                      progress: bool = True) -> tuple[Any, dict]:
    """The learned formula chi-hat for ``env``/``seed`` by the sub-area method (§5.2.1, Alg. 4), with its scores.

    ``regime="trajectories"`` learns from the clean trajectory dataset (the thesis's
    pipeline); ``regime="uniform"`` from uniform safe points of the true layout (the
    simplified case of Fig. 5.5). Returns ``(formula, info)`` where ``info`` holds the
    ground-truth scores (Eq. 5.1), the wall time and the sample sizes.
    ``settings`` overrides options of :func:`~clsafe.support.learn_support_in_subareas` (``hops``
    overrides the profile's ``support_hops``), e.g. :data:`clsafe.support.TRAJECTORY_SETTINGS`;
    they enter the key only when given.
    ``negatives=True`` (beyond the thesis, regime "trajectories" only) also gives the learner the cost events of
    the same test episodes inside the extents (:attr:`~clsafe.trajectories.TrajectoryDataset.negatives`, certain
    negatives) with :data:`clsafe.support.NEGATIVE_SETTINGS` under ``settings``; their count and those settings enter the key.
    """
    from clsafe.envs import make_layout
    from clsafe.support import Formula, learn_support_in_subareas, score

    layout = make_layout(env, seed)
    N = None
    if regime == "trajectories":
        ds = trajectories(prof, env, seed)
        X = ds.positions[ds.inside()]
        if negatives:
            N = ds.negatives_inside()
            if len(N) == 0:
                raise ValueError(f"negatives=True, but the test episodes of {env} (seed {seed}) recorded no cost event "
                                 "inside the extents: learn from the clean trajectories alone (negatives=False)")
            from clsafe.support import NEGATIVE_SETTINGS

            settings = {**NEGATIVE_SETTINGS, **dict(settings or {})}
    elif regime == "uniform":
        if negatives:
            raise ValueError("negatives=True needs regime='trajectories' (the cost events of the agent's test episodes)")
        ds = None
        X = None
    else:
        raise ValueError(f"regime must be 'trajectories' or 'uniform', got {regime!r}")
    config = formula_config(prof, env, seed, ds, settings=settings)
    if N is not None:
        config["n_negatives"] = int(len(N))
    knobs = {k: config[k] for k in FORMULA_KNOBS}
    extra = dict(settings or {})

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
        if N is not None:
            kwargs["negatives"] = N
        f = learn_support_in_subareas(pts, layout.extents, progress=progress, details=details, **kwargs)
        wall = time.perf_counter() - t0
        f.save(out / "formula.json")
        atomic_write_text(out / "formula.smt2", smtlib.dumps(f))
        sc = score(f, layout, n=int(knobs["score_n"]), seed=0)
        atomic_write_json(out / "info.json", {"score": sc, "wall_seconds": wall, "n_points": int(len(pts)),
                                              "n_negatives": 0 if N is None else int(len(N)),
                                              "areas": jsonable_details(details)})

    path = store(prof).get_or_build("formula", config, build)
    info = json.loads((path / "info.json").read_text())
    return Formula.load(path / "formula.json"), dict(info, hash=path.name)


#: The profile's knobs of the sub-area learner, each part of :func:`formula_config`.
FORMULA_KNOBS = ("support_hops", "support_timeout", "support_rlimit", "support_mip_nodes", "subarea_dimension",
                 "samples_per_area", "backend", "score_n")


def formula_config(prof: Mapping[str, Any], env: str, seed: int, dataset=None, *,
                   settings: Mapping[str, Any] | None = None) -> dict:
    """The config (and so the artifact key) of :func:`learn_formula_for`'s formula.

    Args:
        prof: the profile, for its :data:`FORMULA_KNOBS`.
        env: a :data:`clsafe.envs.PRESETS` name.
        seed: the layout seed, also the learner's seed.
        dataset: the clean trajectories learned from (:func:`trajectories`; regime "trajectories"): the key holds
            the hash of their metadata and their size; None: uniform safe points of the true layout (regime "uniform").
        settings: options of :func:`~clsafe.support.learn_support_in_subareas` or
            :func:`~clsafe.support.learn_support` (and ``hops``); they enter the key only when given.

    Raises ValueError naming the settings that are neither function's options.
    """
    from clsafe.support import learn_support, learn_support_in_subareas

    if dataset is not None:
        source = {"trajectories": config_hash(dataset.metadata), "n_positions": len(dataset)}
    else:
        source = {"uniform_safe": True, "env": env, "layout_seed": int(seed)}
    knobs = {k: prof[k] for k in FORMULA_KNOBS}
    config = {"stage": "formula", "env": env, "layout_seed": int(seed), "seed": int(seed), **source, **knobs,
              "learner": learner_defaults(learn_support_in_subareas, learn_support)}
    extra = dict(settings or {})
    import inspect

    from clsafe.support import SubareaOptions, SupportOptions

    known = set(inspect.signature(learn_support_in_subareas).parameters) | set(inspect.signature(learn_support).parameters)
    known |= set(SupportOptions.names()) | set(SubareaOptions.names())
    unknown = sorted(set(extra) - known)
    if unknown:
        raise ValueError(f"settings {unknown} are not options of learn_support_in_subareas / learn_support")
    if extra:
        config["settings"] = json.loads(json.dumps(extra))
    return config


def data_ceiling(prof: Mapping[str, Any], env: str, seed: int, *, negatives: bool = False) -> dict:
    """:func:`clsafe.support.coverage_ceiling` of the clean trajectories' positions inside the extents.

    What the first agent's data allow a positive-only learner (regime (b), trajectories): the best macro F1
    of "safe iff within r of a recorded position" with the radius picked by the ground truth, on the
    same ``score_n`` points (seed 0) that score the learned formula. ``negatives=True``: the ceiling with the
    cost events too ("and farther than s from every event"). Not cached (it is cheap).
    """
    from clsafe.envs import make_layout
    from clsafe.support import coverage_ceiling

    ds = trajectories(prof, env, seed)
    N = ds.negatives_inside() if negatives else None
    return coverage_ceiling(ds.positions[ds.inside()], make_layout(env, seed), n=int(prof["score_n"]), seed=0,
                            negatives=N if N is None or len(N) else None)


def subarea_samples(X: np.ndarray, areas: list, sizes: list, seed: int, how: str = "spread") -> list[np.ndarray]:
    """The training sample S_j of each sub-area as :func:`clsafe.support.learn_support_in_subareas` draws it (Alg. 4).

    Chapter 04's Fig. 5.6 shows these: the points each sub-area was learned from. A point belongs to one
    sub-area (half-open cells, the outer edges closed, as the learner assigns them); S_j is drawn from those
    points with the learner's own :func:`~clsafe.support.subareas.select_sample` and the seed of
    :func:`~clsafe.support.subareas.area_seed`.

    Parameters:
        X: ``(N, 2)`` the points the formula was learned from, in the order given to the learner.
        areas: the sub-areas ``(x0, y0, x1, y1)``, in the learner's order (``info["areas"][j]["area"]``).
        sizes: ``|S_j|`` of each (``info["areas"][j]["n_S"]``; 0 for a sub-area left empty).
        seed: the learner's seed (the layout's seed in :func:`learn_formula_for`).
        how: the learner's ``select`` (its default ``"spread"``).
    """
    from clsafe.support.subareas import area_seed, select_sample

    X = np.asarray(X, dtype=float)
    xmax, ymax = max(a[2] for a in areas), max(a[3] for a in areas)
    out = []
    for j, (a, n) in enumerate(zip(areas, sizes)):
        inside = ((X[:, 0] >= a[0]) & ((X[:, 0] < a[2]) | (a[2] >= xmax)) &
                  (X[:, 1] >= a[1]) & ((X[:, 1] < a[3]) | (a[3] >= ymax)))
        pool = X[np.flatnonzero(inside)]
        if int(n) == 0:
            out.append(pool[:0])
            continue
        out.append(pool[select_sample(pool, int(n), np.random.default_rng(area_seed(seed, j)), how)])
    return out


def fits(ds, S: int) -> bool:
    """Whether the clean positions of ``ds`` inside the extents can fill a whole-area run of ``S``: its ``S``
    training and ``V = 2S`` validation points (§5.2), so ``3 S`` of them (chapters 02, 03 and 07 skip an S that
    does not fit, and so does the grid)."""
    return 3 * int(S) <= int(ds.inside().sum())


def has_cost_events(prof: Mapping[str, Any], env: str, seed: int) -> bool:
    """Whether the first agent's test episodes paid cost inside the extents, so that a formula can be learned with
    the cost events (:func:`learn_formula_for`'s ``negatives=True``); chapter 06, the grid and the tables skip the
    formula, and the shield built from it, for an agent that paid none."""
    return bool(len(trajectories(prof, env, seed).negatives_inside()))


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
    from clsafe.support import Formula, learn_supports_adaptive, score, validate

    layout = make_layout(env, seed)
    if regime == "trajectories":
        ds = trajectories(prof, env, seed)
    elif regime == "uniform":
        ds = None
    else:
        raise ValueError(f"regime must be 'trajectories' or 'uniform', got {regime!r}")
    config = whole_area_config(prof, env, seed, S, ds)
    knobs = {k: config[k] for k in WHOLE_AREA_KNOBS}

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
        save_npz(out / "samples.npz", X=X, V=V)
        info = {"S": int(S), "V": int(len(V)), "wall_seconds": wall, "n_candidates": len(cands),
                "thetas": [list(map(float, np.atleast_1d(t))) for _, t in cands], "validation": jsonable_details(scores),
                "hops": jsonable_details(history), "theta": None if theta is None else list(map(float, np.atleast_1d(theta)))}
        if best is not None:
            best.save(out / "formula.json")
            atomic_write_text(out / "formula.smt2", smtlib.dumps(best))
            info["score"] = score(best, layout, n=int(knobs["score_n"]), seed=0)
            best_c.save(out / "formula_common.json")
            info["score_common"] = score(best_c, layout, n=int(knobs["score_n"]), seed=0)
            info["validation_common"] = jsonable_details(scores_c)
        atomic_write_json(out / "info.json", info)

    path = store(prof).get_or_build("whole_area", config, build)
    info = json.loads((path / "info.json").read_text())
    with np.load(path / "samples.npz") as z:
        info["X"], info["Vpts"] = z["X"], z["V"]
    f = Formula.load(path / "formula.json") if (path / "formula.json").exists() else None
    if (path / "formula_common.json").exists():
        info["formula_common"] = Formula.load(path / "formula_common.json")
    return f, dict(info, hash=path.name)


#: The profile's knobs of the whole-area procedure, each part of :func:`whole_area_config`.
WHOLE_AREA_KNOBS = ("support_hops", "support_timeout", "support_rlimit", "support_mip_nodes", "backend", "score_n")


def whole_area_config(prof: Mapping[str, Any], env: str, seed: int, S: int, dataset=None) -> dict:
    """The config (and so the artifact key) of :func:`learn_whole_area`'s run, with the thesis's parameters (§5.2).

    Args:
        prof: the profile, for its :data:`WHOLE_AREA_KNOBS`.
        env: a :data:`clsafe.envs.PRESETS` name.
        seed: the layout seed, also the sample's and the learner's seed.
        S: the training points (and ``V = 2S`` validation points).
        dataset: the clean trajectories sampled (:func:`trajectories`): the key holds the hash of their metadata;
            None: the true safe region (regime "uniform").
    """
    from clsafe.support import learn_support, learn_supports_adaptive, validate

    src = {"trajectories": config_hash(dataset.metadata)} if dataset is not None else {"uniform_safe": True}
    knobs = {k: prof[k] for k in WHOLE_AREA_KNOBS}
    return {"stage": "whole_area", "env": env, "layout_seed": int(seed), "S": int(S), "mu0": 1.5, "mult": 2.0,
            "tolerance": 0.2, "nb": 1.0, "validation": ["per-candidate theta", "common theta d_V"], **src, **knobs,
            "learner": learner_defaults(learn_supports_adaptive, learn_support, validate)}


#: What acts only when a learner is given certain negatives (the cost events): the data themselves and the radius
#: that keeps the bootstrapped draws away from them. A formula learned with them holds both in its config
#: (:func:`formula_config`'s ``negatives``), so the positive-only formulas keep their keys.
#: (``learn_support.negatives`` stays: its default None, no certain negatives, has always been in the keys.)
CERTAIN_ONLY = ("learn_support_in_subareas.negatives", "learn_support.fixed_negatives", "learn_support.certain_radius",
                "learn_support.certain_fill", "learn_support.certain_margin", "learn_support.certain_keep",
                "learn_support_in_subareas.event_margin")


def learner_defaults(*functions) -> dict:
    """The keyword defaults of the learners a stage calls, for its artifact config.

    A change of a default in :mod:`clsafe.support` changes the artifact's hash, so a formula
    learned with other defaults is rebuilt rather than silently reused.
    """
    import inspect

    from clsafe.support import SubareaOptions, SupportOptions, learn_support_in_subareas

    out = {}
    for fn in functions:
        for name, p in inspect.signature(fn).parameters.items():
            if name == "options":  # the learner's options dataclass: each field is a keyword default
                opts = SubareaOptions if fn is learn_support_in_subareas else SupportOptions
                out.update({f"{fn.__name__}.{k}": v for k, v in opts.defaults().items()
                            if f"{fn.__name__}.{k}" not in CERTAIN_ONLY})
            elif p.default is not inspect.Parameter.empty and p.kind is not p.VAR_KEYWORD and name not in (
                    "progress", "details", "history", "stats") and f"{fn.__name__}.{name}" not in CERTAIN_ONLY:
                key = f"{fn.__name__}.{name}"
                out[key] = p.default
    return json.loads(json.dumps(out, default=repr))


def _n_subareas(extents, dimension: float) -> int:
    from clsafe.support import create_subsets

    return len(create_subsets(extents, dimension))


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
