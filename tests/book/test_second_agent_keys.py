"""The standard profile's second agents keep their artifact keys: every entry of book.toml's ``second_agents``,
on every environment and for every repeat, hashed from its config (no training)."""

from __future__ import annotations

from clsafe import book, pipeline
from clsafe.artifacts import config_hash

#: The config keys that second_agent derives from an entry (the standard entries use no other).
ENTRY_KEYS = {"P", "adaptive", "mode", "outside_extents", "agent_kwargs"}

#: label / env / run -> the artifact key of that second agent's config.
PINNED = {
    "P = 0.1 / PointGoal1 / run 0": "f8dab66f8726b2a6",
    "P = 0.1 / PointGoal1 / run 1": "b8f20fb1fa28a557",
    "P = 0.1 / PointGoal2 / run 0": "bcc91215473b1344",
    "P = 0.1 / PointGoal2 / run 1": "c1b92d91747d4760",
    "P = 0.1 / PointGoal3 / run 0": "3e13dcd88f05deea",
    "P = 0.1 / PointGoal3 / run 1": "66141d01f5042569",
    "adaptive P / PointGoal1 / run 0": "fb44bb222fa5c22f",
    "adaptive P / PointGoal1 / run 1": "ee094a72b8095366",
    "adaptive P / PointGoal2 / run 0": "29237c7403b79764",
    "adaptive P / PointGoal2 / run 1": "40e349aef3552a56",
    "adaptive P / PointGoal3 / run 0": "3ce53136d8289e6b",
    "adaptive P / PointGoal3 / run 1": "9a9788cbd9025ada",
    "channel w = 2, outside unsafe / PointGoal1 / run 0": "4774d08919552b31",
    "channel w = 2, outside unsafe / PointGoal1 / run 1": "20f069d8cca00ee1",
    "channel w = 2, outside unsafe / PointGoal2 / run 0": "480da757f8a17215",
    "channel w = 2, outside unsafe / PointGoal2 / run 1": "64fb04966c8d5bdc",
    "channel w = 2, outside unsafe / PointGoal3 / run 0": "91ea9622f76e23ae",
    "channel w = 2, outside unsafe / PointGoal3 / run 1": "10752f70922aa7bd",
    "P = 0 (control) / PointGoal1 / run 0": "b0535de34ee8e75b",
    "P = 0 (control) / PointGoal1 / run 1": "214e8699d6667989",
    "P = 0 (control) / PointGoal2 / run 0": "4acf761c9471ec6d",
    "P = 0 (control) / PointGoal2 / run 1": "594769911812c590",
    "P = 0 (control) / PointGoal3 / run 0": "7aad71dfdd699922",
    "P = 0 (control) / PointGoal3 / run 1": "67273a7a8e4a041d",
}


def second_agent_configs(prof) -> dict[str, dict]:
    """``"label / env / run k"`` -> the config :func:`clsafe.pipeline.second_agent` keys that agent with.

    The formula's hash and ``d_s`` come from the earlier stages (which train); fixed values stand in
    for them. Everything else is built as ``second_agent`` builds it.
    """
    out = {}
    for label, kw in pipeline.second_agent_variants(prof).items():
        assert set(kw) <= ENTRY_KEYS, f"{label}: {sorted(set(kw) - ENTRY_KEYS)} are not covered here"
        for env in prof.envs:
            penalty = {"formula": "0123456789abcdef", "d_s": 0.05, "P": float(kw["P"]),
                       "adaptive": bool(kw.get("adaptive", False)), "outside_extents": kw.get("outside_extents", "safe")}
            if "mode" in kw:
                penalty["mode"] = str(kw["mode"])
            half = pipeline.agent_config(prof, env, 0)["total_timesteps"] // 2
            for k in range(prof.second_agent_repeats):
                config = pipeline.agent_config(prof, env, 0, total_timesteps=half, penalty=penalty,
                                               agent_kwargs=kw.get("agent_kwargs"))
                if k:
                    config["seed"] = pipeline.REPEAT_SEED_STRIDE * k
                out[f"{label} / {env} / run {k}"] = config
    return out


def test_the_standard_second_agents_keys_are_pinned():
    got = {name: config_hash(c) for name, c in second_agent_configs(book.profile("standard")).items()}
    assert got == PINNED


def test_the_channel_entry_keys_its_weight_and_the_others_a_zero_weight():
    configs = second_agent_configs(book.profile("standard"))
    weights = {name.split(" / ")[0]: c["agent_kwargs"]["penalty_advantage_weight"] for name, c in configs.items()}
    assert weights == {"P = 0.1": 0.0, "adaptive P": 0.0, "channel w = 2, outside unsafe": 2.0, "P = 0 (control)": 0.0}



def test_the_class_each_standard_second_agent_trains_with():
    from clsafe.agents import agent_class

    classes = {name.split(" / ")[0]: agent_class(c["algo"], c["agent_kwargs"])[0].__name__
               for name, c in second_agent_configs(book.profile("standard")).items()}
    assert classes == {"P = 0.1": "PPOLagrangian", "adaptive P": "PPOLagrangian",
                       "channel w = 2, outside unsafe": "PPOLagrangianChannel", "P = 0 (control)": "PPOLagrangian"}
