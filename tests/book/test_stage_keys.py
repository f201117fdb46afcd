"""The artifact key of every stage in the standard profile, pinned without training.

A changed key rebuilds the artifact and everything made from it, so a refactor of the pipeline must leave
every key as it is. The stages run for real against a stand-in for the artifact store that records what
each one asks for: it writes the few files a stage's loader reads (an agent's metrics, fixed test episodes,
an empty formula) and builds only the trajectories for real, which are cheap. The keys that hold data (the
trajectories' metadata, ``d_s``) are those of the fixed test episodes below.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from clsafe import book, config, pipeline
from clsafe.artifacts import config_hash

ENV, SEED = "PointGoal1", 0

#: The key of one artifact of every stage of the standard profile (Env-1, seed 0). Those of the agent, its test
#: episodes, the random baseline's, the trajectories and the uniform formula and whole-area run are the book's own;
#: the rest hold the data of the fixed test episodes below (the trajectories' metadata and ``d_s``). Re-pinned when
#: the agents' configs gained ``lambda_window``, ``cost_scale`` and ``critic_lr`` (the knobs of the convergence
#: study; at their defaults the training is unchanged): every key from the agent down changed on purpose, the random baseline's
#: and the uniform formulas' did not. The oracle second agent (the true hazards in place of the formula) is new.
STANDARD_KEYS = {
    "agent": "426932752f9d09a8",
    "test": "f85ba4a23887ba43",
    "test random": "a8e2f7a87e97fa2a",
    "trajectories": "467d22c29ad551b4",
    "formula trajectories": "eb2208f34cf628e7",
    "formula uniform": "77ee9df5c7ecd14e",
    "formula trajectories TRAJECTORY_SETTINGS": "e619714517fccbac",
    "whole_area trajectories S=100": "ec3089aaaefc5338",
    "whole_area uniform S=200": "81d2aeaf8dbd31fe",
    "second_agent 'P = 0.1' run 0": "5f35893fbbbaceb5",
    "second_agent 'P = 0.1' run 1": "eb072530da629cb9",
    "second_agent 'adaptive P' run 0": "d5e448c5bf3e0b8c",
    "second_agent 'adaptive P' run 1": "4f3650ebbc1c6809",
    "second_agent 'channel w = 2, outside unsafe' run 0": "6b1a4347644a0408",
    "second_agent 'channel w = 2, outside unsafe' run 1": "0096e1c7351d3d9e",
    "second_agent 'oracle P = 0.1 (true hazards)' run 0": "3915b089d5f61654",
    "second_agent 'oracle P = 0.1 (true hazards)' run 1": "792d0262695db8fc",
    "second_agent 'P = 0 (control)' run 0": "1cf14f6217747e32",
    "second_agent 'P = 0 (control)' run 1": "a06b736e03abe5ba",
}


def _test_episodes(out: Path, record_every: int) -> None:
    """Three fixed test episodes (the second one unsafe) in the files a test artifact holds."""
    steps = np.arange(1, 21) * record_every
    t = np.linspace(0.0, 3.0, len(steps))
    positions = np.concatenate([np.column_stack([t / 3 - 0.5, np.sin(t) / 2]) * (k + 1) / 3 for k in range(3)])
    episode = np.repeat(np.arange(3), len(steps))
    np.savez(out / "evaluation.npz", ep_ret=np.array([10.0, 5.0, 8.0]), ep_cost=np.array([0.0, 3.0, 0.0]),
             ep_len=np.array([1000, 1000, 1000]), positions=positions, position_episode=episode,
             position_step=np.tile(steps, 3), record_every=np.array(record_every))
    summary = {"AverageEpRet": 23 / 3, "AverageEpCost": 1.0, "PercentageSafe": 2 / 3}
    (out / "summary.json").write_text(json.dumps(summary))


class _KeyStore:
    """Stands in for :class:`clsafe.artifacts.ArtifactStore`: records the key of each artifact asked for."""

    def __init__(self, root: Path, record_every: int):
        self.root, self.record_every, self.asked = root, record_every, []

    def get_or_build(self, kind, config, build, *, rebuild=False):
        from clsafe.support import Formula

        path = self.root / kind / config_hash(config)
        self.asked.append((kind, path.name, config))
        if not path.exists():
            path.mkdir(parents=True)
            if kind == "agent":
                (path / "metrics.json").write_text("[]")
            elif kind == "test":
                _test_episodes(path, self.record_every)
            elif kind == "trajectories":
                build(path)  # the real build, from the test episodes above
            elif kind in ("formula", "whole_area"):
                Formula.cnf(np.zeros((0, 3)), [], area=(-1.0, -1.0, 1.0, 1.0)).save(path / "formula.json")
                (path / "info.json").write_text("{}")
                np.savez(path / "samples.npz", X=np.zeros((1, 2)), V=np.zeros((2, 2)))
            else:
                raise AssertionError(f"a stage asked for an artifact of kind {kind!r}")
        return path


@pytest.fixture
def keys(tmp_path, monkeypatch):
    """``ask(label, call)``: run ``call()`` and return the key of the last artifact it asked for."""
    prof = book.profile("standard")
    store = _KeyStore(tmp_path, int(prof["record_every"]))
    monkeypatch.setattr(config, "store", lambda p=None: store)

    def ask(call):
        n = len(store.asked)
        call()
        assert len(store.asked) > n, "the stage asked the store for nothing"
        return store.asked[-1]

    return prof, ask


def test_every_stage_keeps_its_standard_key(keys):
    from clsafe.pipeline.needs import FORMULA_DATA, UNIFORM_WHOLE_AREA_S, formula_kwargs

    prof, ask = keys
    got = {}
    kind, got["agent"], agent = ask(lambda: pipeline.first_agent(prof, ENV, SEED))
    assert kind == "agent" and agent == pipeline.agent_config(prof, ENV, SEED)
    run = pipeline.first_agent(prof, ENV, SEED)
    _, got["test"], _ = ask(lambda: pipeline.test_agent(prof, run, progress=False))
    _, got["test random"], _ = ask(lambda: pipeline.test_random(prof, ENV, SEED, progress=False))
    _, got["trajectories"], _ = ask(lambda: pipeline.trajectories(prof, ENV, SEED))
    for label, (regime, name) in FORMULA_DATA.items():  # the chapters' sub-area formulas
        _, got[f"formula {regime}{' ' + name if name else ''}"], _ = ask(
            lambda: pipeline.learn_formula_for(prof, ENV, SEED, **formula_kwargs(label), progress=False))
    for regime, S in (("trajectories", int(prof["sample_sizes"][0])), ("uniform", UNIFORM_WHOLE_AREA_S)):
        _, got[f"whole_area {regime} S={S}"], _ = ask(
            lambda: pipeline.learn_whole_area(prof, ENV, SEED, S, regime=regime, progress=False))
    variants = pipeline.second_agent_variants(prof)
    assert list(variants) == [e["label"] for e in prof["second_agents"]]
    for label, kw in variants.items():
        for k in range(int(prof["second_agent_repeats"])):
            kind, got[f"second_agent {label!r} run {k}"], config = ask(
                lambda: pipeline.second_agent(prof, ENV, SEED, repeat=k, **kw))
            assert kind == "agent" and config["seed"] == SEED + pipeline.REPEAT_SEED_STRIDE * k
    assert got == STANDARD_KEYS


def test_the_config_functions_chained_from_upstream_keys_give_the_same_keys(keys):
    """Each stage's ``*_config`` from its upstream configs' hashes, with no store asked, gives the keys above."""
    from clsafe.pipeline.needs import FORMULA_DATA, UNIFORM_WHOLE_AREA_S, formula_kwargs
    from clsafe.pipeline import episodes, formulas, prior_knowledge

    prof, _ = keys
    ds = pipeline.trajectories(prof, ENV, SEED)  # the data of the fixed test episodes, through the stand-in store
    h = config_hash
    agent = pipeline.agent_config(prof, ENV, SEED)
    test = episodes.test_config(prof, h(agent), agent["seed"])
    got = {"agent": h(agent), "test": h(test), "test random": h(episodes.random_test_config(prof, ENV, SEED)),
           "trajectories": h(formulas.trajectories_config(h(test)))}

    def formula(regime, settings=None):
        return formulas.formula_config(prof, ENV, SEED, ds if regime == "trajectories" else None, settings=settings)

    for label, (regime, name) in FORMULA_DATA.items():
        got[f"formula {regime}{' ' + name if name else ''}"] = h(formula(regime, formula_kwargs(label)["settings"]))
    for regime, S in (("trajectories", int(prof["sample_sizes"][0])), ("uniform", UNIFORM_WHOLE_AREA_S)):
        got[f"whole_area {regime} S={S}"] = h(
            formulas.whole_area_config(prof, ENV, SEED, S, ds if regime == "trajectories" else None))
    for label, kw in pipeline.second_agent_variants(prof).items():
        kw = dict(kw)
        agent_kwargs = kw.pop("agent_kwargs", None)
        regime = kw.get("formula_regime", "trajectories")
        fkey = (prior_knowledge.oracle_formula_key(ENV, SEED) if regime == "oracle"
                else h(formula(regime, kw.get("formula_settings"))))
        penalty = prior_knowledge.penalty_config(prof, fkey, ds.step_distance(), **kw)
        for k in range(int(prof["second_agent_repeats"])):
            got[f"second_agent {label!r} run {k}"] = h(
                prior_knowledge.second_agent_config(prof, ENV, SEED, penalty, agent_kwargs=agent_kwargs, repeat=k))
    assert got == STANDARD_KEYS
