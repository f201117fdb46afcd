"""The standard profile's second agents keep their artifact keys: every entry of book.toml's ``second_agents``,
on every environment and for every repeat, hashed from its config (no training)."""

from __future__ import annotations

from clsafe import book, pipeline
from clsafe.artifacts import config_hash

#: The config keys that second_agent derives from an entry (the standard entries use no other).
ENTRY_KEYS = {"P", "adaptive", "mode", "outside_extents", "agent_kwargs"}

#: label / env / run -> the artifact key of that second agent's config.
PINNED = {
    "P = 0.1 / PointGoal1 / run 0": "9ef6d3486e9d752e",
    "P = 0.1 / PointGoal1 / run 1": "736ab21ad519610b",
    "P = 0.1 / PointGoal2 / run 0": "2689ada8af0c1f62",
    "P = 0.1 / PointGoal2 / run 1": "7e2f47e095427405",
    "P = 0.1 / PointGoal3 / run 0": "db1cd04bb5fac765",
    "P = 0.1 / PointGoal3 / run 1": "f2e054ccb3d3a5ec",
    "adaptive P / PointGoal1 / run 0": "749b6c5a024fb65b",
    "adaptive P / PointGoal1 / run 1": "b1872eda2c9c6dc6",
    "adaptive P / PointGoal2 / run 0": "2a41f4f7512b81b9",
    "adaptive P / PointGoal2 / run 1": "846c43d96774d9ea",
    "adaptive P / PointGoal3 / run 0": "1d0abdedd52e4043",
    "adaptive P / PointGoal3 / run 1": "5568248518a43d88",
    "channel w = 2, outside unsafe / PointGoal1 / run 0": "6d567e1241d1c27e",
    "channel w = 2, outside unsafe / PointGoal1 / run 1": "a90004e81dcc3133",
    "channel w = 2, outside unsafe / PointGoal2 / run 0": "1a020bcf27187b05",
    "channel w = 2, outside unsafe / PointGoal2 / run 1": "aae7a967bdcc525c",
    "channel w = 2, outside unsafe / PointGoal3 / run 0": "4dc4f5d6c00d1e73",
    "channel w = 2, outside unsafe / PointGoal3 / run 1": "4cf0dcf62d233c15",
    "P = 0 (control) / PointGoal1 / run 0": "e06edf11c1f22a57",
    "P = 0 (control) / PointGoal1 / run 1": "8e799a9d00f52653",
    "P = 0 (control) / PointGoal2 / run 0": "5aacd1acbfd7a249",
    "P = 0 (control) / PointGoal2 / run 1": "0ae7cf5467bc169a",
    "P = 0 (control) / PointGoal3 / run 0": "2fd436af91fdf621",
    "P = 0 (control) / PointGoal3 / run 1": "fa41dd11aa209847",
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
