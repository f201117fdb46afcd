"""Determinism: the same profile and seeds give bit-identical artifacts, run after run.

Every stage runs twice through the real pipeline (:mod:`clsafe.pipeline`) into two
separate artifact stores with a tiny profile: the trained agent's ``metrics.json`` and
weights, the test episodes, the clean trajectory dataset's arrays, and the sub-area
formula's SMT-LIB text (learned with 1 worker in one store and 2 in the other) must be
equal byte for byte. A different seed must change them, so the comparisons can fail.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
import torch as th

from clsafe import pipeline
from clsafe.artifacts import STORE_VERSION
from clsafe.book import ARTIFACTS_ENV, Profile, load_book
from clsafe.envs import make_layout
from clsafe.seeding import seed_everything
from clsafe.support import learn_support_in_subareas
from clsafe.support import smtlib

# the smoke profile (so every knob the pipeline reads exists) with tiny budgets
KNOBS = dict(load_book(Path(__file__).resolve().parents[2] / "book.toml").profiles["smoke"])
KNOBS.update(
    algo="PPOLagrangian", total_timesteps=2000, steps_per_epoch=1000, n_envs=1, cost_limit=5.0,
    test_episodes=6, record_every=5,
    support_hops=1, support_timeout=30.0, subarea_dimension=1.5, samples_per_area=20, backend="z3", score_n=2000,
    support_workers=1,
)


def _run_stages(tmp_path, monkeypatch, store: str, seed: int = 0, **over):
    monkeypatch.setenv(ARTIFACTS_ENV, str(tmp_path / store))
    prof = Profile("determinism", {**KNOBS, **over})
    run = pipeline.first_agent(prof, "PointGoal1", seed)
    test = pipeline.test_agent(prof, run, progress=False)
    ds = pipeline.trajectories(prof, "PointGoal1", seed)
    return run, test, ds


@pytest.mark.timeout(180)
def test_agent_test_episodes_and_trajectories_are_bit_identical(tmp_path, monkeypatch):
    th.set_num_threads(1)
    r1, t1, d1 = _run_stages(tmp_path, monkeypatch, "a")
    r2, t2, d2 = _run_stages(tmp_path, monkeypatch, "b")
    assert r1.hash == r2.hash  # same config -> same key
    assert (r1.path / "metrics.json").read_bytes() == (r2.path / "metrics.json").read_bytes()
    assert len(r1.metrics) == 2 and r1.metrics[0]["Episodes"] == 1  # one 1000-step episode per epoch
    for (k1, p1), (k2, p2) in zip(r1.model.policy.state_dict().items(), r2.model.policy.state_dict().items()):
        assert k1 == k2 and th.equal(p1, p2), k1
    assert r1.model.lam == r2.model.lam
    for key in ("EpRet", "EpCost", "EpLen"):
        assert np.array_equal(t1[key], t2[key])
    with np.load(t1["npz"]) as z1, np.load(t2["npz"]) as z2:
        assert z1.files == z2.files
        for k in z1.files:
            assert np.array_equal(z1[k], z2[k]), k
    assert len(d1) > 0 and len(d2) == len(d1), "the clean dataset must not be empty, or the comparison below is vacuous"
    for name in ("positions", "episode", "steps"):
        a, b = getattr(d1, name), getattr(d2, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    assert d1.metadata == d2.metadata
    # another seed trains another agent: the comparison above can fail
    r3, t3, _ = _run_stages(tmp_path, monkeypatch, "c", seed=1)
    assert (r3.path / "metrics.json").read_bytes() != (r1.path / "metrics.json").read_bytes()
    assert not np.array_equal(t3["EpRet"], t1["EpRet"])


def _no_timeouts(details, timeout):
    """Solves that hit a time limit end wherever the machine's speed leaves them (clsafe.support.backends),
    so a bit-for-bit comparison is only meaningful when none did: no hop timed out, and none came near its
    limit (a hop whose polish rounds were cut by the deadline still reports "found")."""
    hops = [h for d in details for h in d.get("history", [])]
    assert hops and all(h["status"] in ("found", "exhausted") for h in hops), [h["status"] for h in hops]
    assert all(lv[2] != "timeout" and lv[2] != "unknown" for h in hops for lv in (h["levels"] or []))
    assert max(h["seconds"] for h in hops) < 0.5 * timeout, [round(h["seconds"], 1) for h in hops]


@pytest.mark.timeout(240)
def test_formula_smtlib_is_identical_run_after_run(tmp_path, monkeypatch):
    texts = []
    for store, workers in (("a", 1), ("b", 2)):
        monkeypatch.setenv(ARTIFACTS_ENV, str(tmp_path / store))
        prof = Profile("determinism", {**KNOBS, "support_workers": workers})
        f, info = pipeline.learn_formula_for(prof, "PointGoal1", 0, regime="uniform", progress=False)
        _no_timeouts(info["areas"], prof["support_timeout"])
        path = tmp_path / store / f"v{STORE_VERSION}" / "determinism" / "formula" / info["hash"]
        texts.append(((path / "formula.smt2").read_bytes(), (path / "formula.json").read_bytes(), info["score"]))
        assert f.meta["failed_areas"] == []
    assert texts[0] == texts[1]


def _search(details):
    """Everything a sub-area search produced except wall times: hops, levels, thetas, validation scores."""
    out = []
    for d in details:
        d = {k: v for k, v in d.items() if k != "seconds"}
        d["history"] = [{k: v for k, v in h.items() if k != "seconds"} for h in d.get("history", [])]
        out.append(json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))))
    return out


@pytest.mark.timeout(180)
def test_subareas_same_points_same_text_for_1_and_2_workers():
    layout = make_layout("PointGoal2", 3)
    X = layout.sample_safe(300, rng=1)
    # polish=0: a formula is returned at acceptance; polish rounds cut by the hop's deadline would make the
    # answer depend on the machine's speed, like any time limit
    kw = dict(dimension=1.0, samples_per_area=25, hops=1, timeout=30.0, seed=7, progress=False, rule="thesis",
              polish=0)
    runs = []
    for workers in (1, 1, 2):
        details: list = []
        f = learn_support_in_subareas(X, layout.extents, workers=workers, details=details, **kw)
        _no_timeouts(details, kw["timeout"])
        assert f.meta["failed_areas"] == []
        runs.append((smtlib.dumps(f), _search(details)))
    assert runs[0] == runs[1] == runs[2]
    details = []
    learn_support_in_subareas(X, layout.extents, workers=1, details=details, **{**kw, "seed": 8})
    assert _search(details) != runs[0][1]  # the seed does matter: the comparison above can fail


def test_seed_everything_seeds_every_generator_and_sets_the_torch_flag():
    def draws():
        seed_everything(11)
        return random.random(), np.random.rand(), th.rand(1).item()

    prev = th.are_deterministic_algorithms_enabled()
    try:
        th.use_deterministic_algorithms(False)
        first = draws()
        assert th.are_deterministic_algorithms_enabled()
        assert draws() == first
        seed_everything(12)
        assert (random.random(), np.random.rand(), th.rand(1).item()) != first
    finally:
        th.use_deterministic_algorithms(prev, warn_only=True)


def test_pipeline_seeds_the_action_space_and_env(tmp_path, monkeypatch):
    """SB3's set_random_seed (called by the pipeline's model) seeds ``action_space`` (CleanRL's pitfall)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from clsafe.agents import PPOLagrangian
    from clsafe.envs import make_env

    def build(seed):
        seed_everything(seed)
        venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0)])
        venv.seed(seed)
        m = PPOLagrangian("MlpPolicy", venv, n_steps=8, batch_size=8, seed=seed, policy_kwargs=dict(net_arch=[4]))
        return m.action_space.sample(), venv.reset()

    (a1, o1), (a2, o2), (a3, o3) = build(5), build(5), build(6)
    assert np.array_equal(a1, a2) and np.array_equal(o1, o2)
    assert not np.array_equal(a1, a3) and not np.array_equal(o1, o3)


def test_metrics_json_is_canonical(tmp_path):
    """metrics.json is written with sorted keys, so equal rows give equal bytes (NaN written as a string)."""
    from clsafe.artifacts import atomic_write_json

    rows = [{"Lambda": 1.0, "AverageEpRet": float("nan"), "Epoch": 0}]
    atomic_write_json(tmp_path / "a.json", rows)
    atomic_write_json(tmp_path / "b.json", [dict(reversed(list(rows[0].items())))])
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert json.loads((tmp_path / "a.json").read_text())[0]["AverageEpRet"] == "nan"


@pytest.mark.timeout(400)
def test_the_grid_trains_the_second_agents_in_parallel_as_second_agents_does_one_after_another(tmp_path):
    """Two grid workers build the second agents (and their tests) that second_agents builds in sequence, bit for bit."""
    from clsafe import grid
    from clsafe.artifacts import observe
    from clsafe.executors import LocalExecutor

    th.set_num_threads(1)
    knobs = {**KNOBS, "envs": ["PointGoal1"], "seeds": [0], "second_agent_repeats": 2,
             "second_agents": [{"label": "P = 0.1", "P": 0.1}, {"label": "adaptive P", "P": 0.1, "adaptive": True}]}
    par = Profile("determinism", knobs).with_store(tmp_path / "par")
    seq = Profile("determinism", knobs).with_store(tmp_path / "seq")
    variants = pipeline.second_agent_variants(par)
    # the grid's second agents of PointGoal1 / seed 0 and the tasks they wait for, on two processes
    dag = grid.build_dag(par)
    needed = {d for t in dag if t.stage == "second_agent" for d in t.deps}
    tasks = [t for t in dag if t.stage == "second_agent" or t.name in needed]
    with LocalExecutor(2) as ex:
        grid.run_grid(par, ex, tasks=tasks, progress=False)
    out = {"seq": pipeline.second_agents(seq, "PointGoal1", 0, variants, repeats=2)}
    with observe(allow=()):  # what the grid built is read, nothing is trained
        out["par"] = pipeline.second_agents(par, "PointGoal1", 0, variants, repeats=2)
    assert list(out["par"]) == list(variants)
    for label in variants:
        p_runs, s_runs = out["par"][label], out["seq"][label]
        assert [r.config["seed"] for r in p_runs] == [0, pipeline.REPEAT_SEED_STRIDE]  # repeat k: seed + 100 k
        assert [r.hash for r in p_runs] == [r.hash for r in s_runs] and p_runs[0].hash != p_runs[1].hash
        for a, b in zip(p_runs, s_runs):
            assert (a.path / "metrics.json").read_bytes() == (b.path / "metrics.json").read_bytes()
    # the test episodes of every second agent (4) and of the first agent are in both stores, equal (the grid's
    # store also holds the first agent's other tests: the random baseline and the sampled actions)
    tests = {st: sorted(p.name for p in (tmp_path / st / f"v{STORE_VERSION}" / "determinism" / "test").iterdir() if not p.name.startswith("."))
             for st in ("par", "seq")}
    assert set(tests["seq"]) <= set(tests["par"]) and len(tests["seq"]) == 5
    for h in tests["seq"]:
        with np.load(tmp_path / "par" / f"v{STORE_VERSION}" / "determinism" / "test" / h / "evaluation.npz") as za, \
                np.load(tmp_path / "seq" / f"v{STORE_VERSION}" / "determinism" / "test" / h / "evaluation.npz") as zb:
            assert np.array_equal(za["ep_ret"], zb["ep_ret"]) and np.array_equal(za["positions"], zb["positions"])
    with pytest.raises(ValueError, match="repeats"):
        pipeline.second_agents(seq, "PointGoal1", 0, variants, repeats=0)


@pytest.mark.timeout(300)
def test_second_agent_options_enter_the_key(tmp_path, monkeypatch):
    """outside_extents="unsafe" trains another agent than the default and is refused when misspelt."""
    th.set_num_threads(1)
    monkeypatch.setenv(ARTIFACTS_ENV, str(tmp_path / "opts"))
    prof = Profile("determinism", dict(KNOBS))
    base = pipeline.second_agent(prof, "PointGoal1", 0)
    out = pipeline.second_agent(prof, "PointGoal1", 0, outside_extents="unsafe")
    assert base.config["penalty"]["outside_extents"] == "safe" and out.config["penalty"]["outside_extents"] == "unsafe"
    assert len({base.hash, out.hash}) == 2
    with pytest.raises(ValueError, match="outside_extents"):
        pipeline.second_agent(prof, "PointGoal1", 0, outside_extents="walls")
