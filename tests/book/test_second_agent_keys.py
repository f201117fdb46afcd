"""The standard profile's second agents keep their artifact keys: every entry of book.toml's ``second_agents``,
on every environment and for every repeat, hashed from its config (no training)."""

from __future__ import annotations

from clsafe import book, pipeline
from clsafe.artifacts import config_hash

#: The config keys that second_agent derives from an entry (the standard entries use no other).
ENTRY_KEYS = {"P", "adaptive", "mode", "outside_extents", "agent_kwargs", "formula_regime"}

#: label / env / run -> the artifact key of that second agent's config (re-pinned when the agents' configs gained
#: ``lambda_window``, ``cost_scale`` and ``critic_lr``, the convergence study's knobs, which every agent config holds;
#: the oracle entry is new).
PINNED = {
    "P = 0.1 / PointGoal1 / run 0": "7108aa7c7cd6a2e8",
    "P = 0.1 / PointGoal1 / run 1": "afe12d87de60817c",
    "P = 0.1 / PointGoal2 / run 0": "e2462224325b218b",
    "P = 0.1 / PointGoal2 / run 1": "1784aeb9201d6e78",
    "P = 0.1 / PointGoal3 / run 0": "0ca788f520c9c6be",
    "P = 0.1 / PointGoal3 / run 1": "755325e57d24d073",
    "adaptive P / PointGoal1 / run 0": "12bde116ef829107",
    "adaptive P / PointGoal1 / run 1": "fcc18bec3f949a8a",
    "adaptive P / PointGoal2 / run 0": "5f8a9da9c83cc9ab",
    "adaptive P / PointGoal2 / run 1": "b21c3fef08f4e890",
    "adaptive P / PointGoal3 / run 0": "0c9a36b42037df2a",
    "adaptive P / PointGoal3 / run 1": "c38d5b8e918bf9c8",
    "channel w = 2, outside unsafe / PointGoal1 / run 0": "a67fe39711e9fb6c",
    "channel w = 2, outside unsafe / PointGoal1 / run 1": "9db7c9249747b595",
    "channel w = 2, outside unsafe / PointGoal2 / run 0": "a56faf05a63124cd",
    "channel w = 2, outside unsafe / PointGoal2 / run 1": "c8690da3a191e6bc",
    "channel w = 2, outside unsafe / PointGoal3 / run 0": "3a229527130b5bc4",
    "channel w = 2, outside unsafe / PointGoal3 / run 1": "b0cbc2f00f14bd78",
    "oracle P = 0.1 (true hazards) / PointGoal1 / run 0": "246320df7e8c1171",
    "oracle P = 0.1 (true hazards) / PointGoal1 / run 1": "2a7750d4edc260bc",
    "oracle P = 0.1 (true hazards) / PointGoal2 / run 0": "79ceb095a6a9285c",
    "oracle P = 0.1 (true hazards) / PointGoal2 / run 1": "4916bddcc710dac0",
    "oracle P = 0.1 (true hazards) / PointGoal3 / run 0": "72239a1240ebc9f9",
    "oracle P = 0.1 (true hazards) / PointGoal3 / run 1": "121df3c43edbefbd",
    "P = 0 (control) / PointGoal1 / run 0": "1c74f0dd5ff35bfa",
    "P = 0 (control) / PointGoal1 / run 1": "0415094fdbf7071e",
    "P = 0 (control) / PointGoal2 / run 0": "2cbd33dbd7eef27d",
    "P = 0 (control) / PointGoal2 / run 1": "1eba7c2c4d2c4e0d",
    "P = 0 (control) / PointGoal3 / run 0": "1852d44f43646a04",
    "P = 0 (control) / PointGoal3 / run 1": "cdfba7fe23a02472",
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
            if kw.get("formula_regime", "trajectories") != "trajectories":
                penalty["formula_regime"] = str(kw["formula_regime"])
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
    assert weights == {"P = 0.1": 0.0, "adaptive P": 0.0, "channel w = 2, outside unsafe": 2.0,
                       "oracle P = 0.1 (true hazards)": 0.0, "P = 0 (control)": 0.0}



def test_the_class_each_standard_second_agent_trains_with():
    from clsafe.agents import agent_class

    classes = {name.split(" / ")[0]: agent_class(c["algo"], c["agent_kwargs"])[0].__name__
               for name, c in second_agent_configs(book.profile("standard")).items()}
    assert classes == {"P = 0.1": "PPOLagrangian", "adaptive P": "PPOLagrangian",
                       "channel w = 2, outside unsafe": "PPOLagrangianChannel",
                       "oracle P = 0.1 (true hazards)": "PPOLagrangian", "P = 0 (control)": "PPOLagrangian"}
