"""The standard profile's second agents keep their artifact keys: every entry of book.toml's ``second_agents``,
on every environment and for every repeat, hashed from its config (no training)."""

from __future__ import annotations

from clsafe import book, pipeline
from clsafe.artifacts import config_hash

#: The config keys that second_agent derives from an entry (the standard entries use no other).
ENTRY_KEYS = {"P", "adaptive", "mode", "outside_extents", "agent_kwargs"}

#: label / env / run -> the artifact key of that second agent's config (re-pinned when PPO-Lagrangian gained
#: ``cost_critic_update``, the fused update: every agent config holds it).
PINNED = {
    "P = 0.1 / PointGoal1 / run 0": "190aa5c3fbbf317e",
    "P = 0.1 / PointGoal1 / run 1": "6171ddf82089b5e8",
    "P = 0.1 / PointGoal2 / run 0": "7e6b07ed0c639388",
    "P = 0.1 / PointGoal2 / run 1": "a34f021bdf20b92d",
    "P = 0.1 / PointGoal3 / run 0": "2fd6f6c497722507",
    "P = 0.1 / PointGoal3 / run 1": "4fdc67b31d96293b",
    "adaptive P / PointGoal1 / run 0": "a3ba115654726b15",
    "adaptive P / PointGoal1 / run 1": "dbb0bf37b7a74c79",
    "adaptive P / PointGoal2 / run 0": "bea4ca7b5d2002b6",
    "adaptive P / PointGoal2 / run 1": "187a91ae42fb40c8",
    "adaptive P / PointGoal3 / run 0": "1eed93db0c122d79",
    "adaptive P / PointGoal3 / run 1": "a41f13a1c86a6abc",
    "channel w = 2, outside unsafe / PointGoal1 / run 0": "e4c0e4a84655091b",
    "channel w = 2, outside unsafe / PointGoal1 / run 1": "8f53fd7e2df6e9bd",
    "channel w = 2, outside unsafe / PointGoal2 / run 0": "a695bc1f172e33dd",
    "channel w = 2, outside unsafe / PointGoal2 / run 1": "b51de80503946c71",
    "channel w = 2, outside unsafe / PointGoal3 / run 0": "31d6d1762d6f4179",
    "channel w = 2, outside unsafe / PointGoal3 / run 1": "8c9d008dc552e7b6",
    "P = 0 (control) / PointGoal1 / run 0": "0d847c48c95bc44d",
    "P = 0 (control) / PointGoal1 / run 1": "730a250733ad5267",
    "P = 0 (control) / PointGoal2 / run 0": "58b07dd52afb4d65",
    "P = 0 (control) / PointGoal2 / run 1": "1fdf91d68e4c881d",
    "P = 0 (control) / PointGoal3 / run 0": "b80078cecce72832",
    "P = 0 (control) / PointGoal3 / run 1": "89607d6e10c1fc1c",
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
