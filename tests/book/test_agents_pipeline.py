"""The agent's artifact key holds its training knobs: a changed training default rebuilds."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from clsafe import book, pipeline
from clsafe.penalty import DEFAULT_P

ROOT = Path(__file__).resolve().parents[2]


def _prof():
    return book.profile("smoke")


def test_default_knobs_resolve_from_the_class_and_all_enter_the_key():
    import inspect

    from clsafe.agents import PPOLagrangian

    kw = pipeline.agent_kwargs("PPOLagrangian")
    assert set(kw) == set(pipeline.AGENT_KNOBS)
    params = inspect.signature(PPOLagrangian.__init__).parameters
    assert all(kw[k] == params[k].default for k in kw if k not in ("pid_kwargs", "penalty_advantage_weight"))
    assert kw["penalty_advantage_weight"] == 0.0  # no channel: the thesis's agent (clsafe.agents.agent_class)
    assert pipeline.agent_config(_prof(), "PointGoal1", 0)["agent_kwargs"] == kw


def test_the_standard_first_agents_key_is_pinned():
    """The keys of the artifacts every standard chapter builds on (a changed key retrains everything)."""
    from clsafe.artifacts import config_hash

    prof = book.profile("standard")
    keys = {e: config_hash(pipeline.agent_config(prof, e, 0)) for e in prof.envs}
    # re-pinned when the configs gained lambda_window, cost_scale and critic_lr (the convergence study's knobs), which
    # every agent config holds
    assert keys == {"PointGoal1": "426932752f9d09a8", "PointGoal2": "c4dc85da42ca1c02", "PointGoal3": "0f3fd732d3f52dc2"}
    # the 2.4M-step, 4-robot agent the pinned numerics were measured on (the one-environment standard profile until
    # then); the batched env trains bit-identically to the DummyVecEnv it replaced, so it is not in the key. Its key
    # was a3f347bee29dfcb8 before the configs held cost_critic_update (the fused update, which trains another agent),
    # and 9a9e2bee1303b9c4 before they held the convergence study's knobs
    old = {**prof, "n_envs": 4}
    assert config_hash(pipeline.agent_config(old, "PointGoal1", 0, total_timesteps=2_400_000)) == "92d7e3ec72777e1a"


def test_second_agent_refuses_bad_options_before_training(monkeypatch):
    def no_training(*a, **k):
        raise AssertionError("an option check came after the first agent")

    from clsafe.pipeline import formulas, prior_knowledge

    for module in (prior_knowledge, formulas):  # where second_agent and the formula's stages look it up
        monkeypatch.setattr(module, "first_agent", no_training)
    prof = _prof()
    for kw, match in ((dict(outside_extents="walls"), "outside_extents"),
                      (dict(mode="channel"), "penalty_advantage_weight"),
                      (dict(agent_kwargs={"penalty_advantage_weight": 0.5}), "mode='channel'"),
                      (dict(agent_kwargs={"penalty_critic": True}), "penalty_critic"),
                      (dict(formula_regime="grid"), "formula_regime"),
                      (dict(repeat=-1), "repeat")):
        with pytest.raises(ValueError, match=match):
            pipeline.second_agent(prof, "PointGoal1", 0, **kw)


def test_a_different_training_knob_gives_a_different_artifact_key():
    from clsafe.artifacts import config_hash

    prof = _prof()
    adam = pipeline.agent_config(prof, "PointGoal1", 0, agent_kwargs={"lagrangian": "adam", "penalty_lr": 0.1})
    pid = pipeline.agent_config(prof, "PointGoal1", 0, agent_kwargs={"lagrangian": "pid"})
    assert adam["agent_kwargs"]["penalty_lr"] == 0.1 and adam["agent_kwargs"]["pid_kwargs"] is None
    assert config_hash(adam) != config_hash(pipeline.agent_config(prof, "PointGoal1", 0))
    assert pid["agent_kwargs"]["pid_kwargs"]["pid_ki"] > 0  # the PID gains are resolved into the key
    assert config_hash(adam) != config_hash(pid)
    kd = pipeline.agent_config(prof, "PointGoal1", 0, agent_kwargs={"lagrangian": "pid", "pid_kwargs": {"pid_kd": 0.5}})
    assert kd["agent_kwargs"]["pid_kwargs"]["pid_kd"] == 0.5 and config_hash(kd) != config_hash(pid)


def test_trpo_knobs_leave_out_what_trpo_does_not_take():
    assert "ent_coef" not in pipeline.agent_kwargs("TRPOLagrangian")
    with pytest.raises(ValueError, match="ent_coef"):
        pipeline.agent_config(_prof(), "PointGoal1", 0, algo="TRPOLagrangian", agent_kwargs={"ent_coef": 0.01})


def test_unknown_agent_kwargs_raise_naming_the_knob():
    with pytest.raises(ValueError, match="learning_rat"):
        pipeline.agent_config(_prof(), "PointGoal1", 0, agent_kwargs={"learning_rat": 1e-3})
    with pytest.raises(ValueError, match="pid_kq"):
        pipeline.agent_config(_prof(), "PointGoal1", 0, agent_kwargs={"lagrangian": "pid", "pid_kwargs": {"pid_kq": 1}})


def test_second_agent_variants_follow_the_profile_list():
    prof = book.profile("standard")
    v = pipeline.second_agent_variants(prof)
    assert list(v) == [e["label"] for e in prof.second_agents]
    assert v["P = 0.1"] == {"P": 0.1}
    assert v["adaptive P"] == {"P": pipeline.penalty_P(prof), "adaptive": True}
    assert pipeline.penalty_P(prof) == DEFAULT_P and "penalty_P" not in prof  # one default: clsafe.penalty's
    assert v["channel w = 2, outside unsafe"] == {"P": 0.1, "mode": "channel", "outside_extents": "unsafe",
                                                  "agent_kwargs": {"penalty_advantage_weight": 2.0}}
    assert list(v)[-1] == pipeline.CONTROL_LABEL and v[pipeline.CONTROL_LABEL] == {"P": 0.0}
    # every knob of an entry but the label is a keyword second_agent takes
    for kw in v.values():
        inspect.signature(pipeline.second_agent).bind(prof, "PointGoal1", 0, **kw)

    def with_list(entries, **knobs):
        return book.Profile("t", {**dict(prof), "second_agents": entries, **knobs})

    # P defaults to the profile's penalty_P where it has one, numbers become floats (so `w = 2` and `w = 2.0` give one artifact key)
    got = pipeline.second_agent_variants(with_list([{"label": "a", "mode": "channel",
                                                     "agent_kwargs": {"penalty_advantage_weight": 2}}], penalty_P=0.2))
    assert got == {"a": {"P": 0.2, "mode": "channel", "agent_kwargs": {"penalty_advantage_weight": 2.0}}}
    assert type(got["a"]["agent_kwargs"]["penalty_advantage_weight"]) is float
    assert pipeline.second_agent_variants(with_list([])) == {}


@pytest.mark.parametrize("entries, message", [
    ([{"label": "P = 0.1", "P": 0.1, "weight": 2}], r"entry 'P = 0.1': unknown key\(s\) \['weight'\]; use some of \['P', 'adaptive'"),
    ([{"label": "x", "repeat": 1}], r"entry 'x': unknown key\(s\) \['repeat'\] \(the runs per entry are second_agent_repeats\)"),
    ([{"P": 0.1}], r"second_agents\[0\] needs a label"),
    ([{"label": "a"}, {"label": "a", "P": 0.2}], r"the label 'a' is used twice"),
    ([{"label": "a", "P": -1}], r"entry 'a': P must be a number >= 0"),
    ([{"label": "no prior knowledge", "P": 0.0}], r"entry 'no prior knowledge': P = 0 .* is the control"),
    ([{"label": "P = 0 (control)", "P": 0.1}], r"entry 'P = 0 \(control\)': P = 0 .* is the control"),
    ([{"label": "P = 0 (control)", "P": 0.0, "mode": "cost"}], r"the control is .* P = 0 only; drop \['mode'\]"),
    ("P = 0.1", r"second_agents must be a list of tables"),
])
def test_second_agent_variants_refuse_bad_entries(entries, message):
    prof = book.Profile("t", {**dict(book.profile("smoke")), "second_agents": entries})
    with pytest.raises(ValueError, match=message):
        pipeline.second_agent_variants(prof)


def test_book_toml_with_a_bad_second_agents_entry_is_a_book_error(tmp_path):
    text = (ROOT / "book.toml").read_text().replace('{ label = "adaptive P", P = 0.1, adaptive = true }',
                                                     '{ label = "adaptive P", P = 0.1, adaptiv = true }', 1)
    assert "adaptiv =" in text
    (tmp_path / "book.toml").write_text(text)
    (tmp_path / "notebooks").symlink_to(ROOT / "notebooks")
    with pytest.raises(book.BookError, match=r"profile 'smoke': second_agents entry 'adaptive P': unknown key\(s\) \['adaptiv'\]"):
        book.load_book(tmp_path / "book.toml")


def test_an_epoch_without_a_finished_episode_reads_back_as_nan(tmp_path):
    """With many robots an epoch can end before any episode does; its averages are NaN, stored as "nan" strings."""
    import math

    import numpy as np

    from clsafe.artifacts import atomic_write_json

    atomic_write_json(tmp_path / "metrics.json", [{"epoch": 0, "AverageEpRet": float("nan"), "Episodes": 0, "algo": "x"},
                                                  {"epoch": 1, "AverageEpRet": 2.5, "Episodes": 16, "algo": "x"}])
    assert '"nan"' in (tmp_path / "metrics.json").read_text()
    from clsafe.pipeline.agents import load_run

    rows = load_run(tmp_path, {}).metrics
    assert math.isnan(rows[0]["AverageEpRet"]) and rows[1]["AverageEpRet"] == 2.5
    assert rows[0]["algo"] == "x" and rows[0]["Episodes"] == 0  # other strings and numbers are kept as they are
    assert np.nanmean([r["AverageEpRet"] for r in rows]) == 2.5


def test_the_oracle_formula_is_the_true_hazards_and_refuses_what_it_cannot_mean(monkeypatch):
    import numpy as np

    from clsafe.envs import make_layout
    from clsafe.pipeline import prior_knowledge

    layout = make_layout("PointGoal1", 0)
    points = layout.sample_uniform(2000, rng=1)
    far = points * 10.0  # past the extents: no hazard there, so the oracle calls it safe
    oracle = prior_knowledge.oracle_formula("PointGoal1", 0)
    np.testing.assert_array_equal(oracle(points), layout.is_safe(points))
    assert (~oracle(points)).any() and oracle(far[np.abs(far).min(axis=1) > 3]).all()

    def no_training(*a, **k):
        raise AssertionError("an option check came after the first agent")

    monkeypatch.setattr(prior_knowledge, "first_agent", no_training)
    prof = _prof()
    for kw, match in ((dict(formula_regime="oracle", formula_settings={"hops": 2}), "formula_settings"),
                      (dict(formula_regime="oracle", outside_extents="unsafe"), "outside_extents")):
        with pytest.raises(ValueError, match=match):
            pipeline.second_agent(prof, "PointGoal1", 0, **kw)
    from clsafe.envs.layout import Layout

    empty = Layout(np.zeros((0, 2)), layout.hazards_size, layout.extents)
    monkeypatch.setattr("clsafe.envs.make_layout", lambda env, seed: empty)
    with pytest.raises(ValueError, match="needs hazards"):
        pipeline.second_agent(prof, "PointGoal1", 0, formula_regime="oracle")


def test_the_profiles_agent_kwargs_reach_every_agent_that_takes_them():
    prof = {**_prof(), "agent_kwargs": {"critic_lr": 1e-3, "cost_scale": 0.01}}
    ppo = pipeline.agent_config(prof, "PointGoal1", 0)
    assert ppo["agent_kwargs"]["critic_lr"] == 1e-3 and ppo["agent_kwargs"]["cost_scale"] == 0.01
    trpo = pipeline.agent_config(prof, "PointGoal1", 0, algo="TRPOLagrangian")
    assert "critic_lr" not in trpo["agent_kwargs"] and trpo["agent_kwargs"]["cost_scale"] == 0.01
    # the call's own knobs win over the profile's
    ref = pipeline.agent_config(prof, "PointGoal1", 0, agent_kwargs={"cost_scale": 1.0, **pipeline.UNCONSTRAINED})
    assert ref["agent_kwargs"]["cost_scale"] == 1.0 and ref["agent_kwargs"]["lagrangian"] == "none"
    assert ref["agent_kwargs"]["critic_lr"] == 1e-3
    with pytest.raises(ValueError, match="critic_lrr"):
        pipeline.agent_config({**_prof(), "agent_kwargs": {"critic_lrr": 1e-3}}, "PointGoal1", 0)
