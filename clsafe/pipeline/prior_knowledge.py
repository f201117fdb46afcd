"""The second agents' stage (thesis §4.3, §5.3): agents trained with prior knowledge, the learned formula.

:func:`second_agent` trains (or loads) the agent whose reward is penalised by the neighbourhood
penalty of the learned formula (Eq. 4.9-4.10); :func:`second_agent_variants` reads the profile's
``second_agents`` list and :func:`second_agents` loads (or trains) all of them for one env and seed.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

from clsafe.pipeline._common import env_name, store, training_bars
from clsafe.pipeline.agents import AgentRun, agent_config, first_agent, load_run, train_agent
from clsafe.pipeline.agents import agent_kwargs as _resolve_agent_kwargs  # second_agent's keyword shadows the name
from clsafe.pipeline.episodes import test_agent
from clsafe.pipeline.formulas import learn_formula_for, outside_is_safe, trajectories
from clsafe.penalty.coefficient import DEFAULT_P

__all__ = ["second_agent", "second_agent_config", "penalty_config", "penalty_P", "second_agents",
           "second_agent_variants", "CONTROL_LABEL", "REPEAT_SEED_STRIDE"]

#: Training seed of a second agent's ``repeat`` k: ``seed + REPEAT_SEED_STRIDE * k`` (:func:`second_agent`).
REPEAT_SEED_STRIDE = 100


def penalty_P(prof: Mapping[str, Any]) -> float:
    """The P of a second agent that names none: the profile's ``penalty_P`` knob where it sets one, else
    :data:`clsafe.penalty.DEFAULT_P` (the thesis's P = R_s / 10, §5.3.1)."""
    return float(prof.get("penalty_P", DEFAULT_P))


def second_agent(prof: Mapping[str, Any], env: str, seed: int, *, P: float | None = None,
                 adaptive: bool = False, coefficient: Mapping[str, Any] | None = None,
                 mode: str | None = None, agent_kwargs: Mapping[str, Any] | None = None,
                 formula_regime: str = "trajectories", repeat: int = 0,
                 outside_extents: str = "safe", formula_settings: Mapping[str, Any] | None = None) -> AgentRun:
    """The agent trained with the neighbourhood penalty of the learned formula (§4.3, §5.3).

    Same env config, layout seed and algorithm as the first agent, half its steps. The
    penalty scores the neighbourhood against :func:`outside_is_safe` of the formula.
    ``coefficient`` / ``mode``: see :func:`clsafe.penalty.vec_wrapper.from_config` (the adaptive P's
    arguments; ``mode="channel"`` needs ``agent_kwargs={"penalty_advantage_weight": w}`` with ``w > 0``);
    None keeps Eq. 4.10 with the constant (or adaptive) P.
    ``agent_kwargs`` sets training knobs as in :func:`first_agent` (e.g. ``{"penalty_init": 11.4}``
    to start lambda where the first agent ended); they enter the key.
    ``formula_regime="uniform"`` penalises with the formula learned from uniform safe points
    (:func:`learn_formula_for`'s regime) instead of the trajectories': an upper bound on what a
    better trajectory formula could give, not the thesis's pipeline. ``"oracle"`` penalises with the true
    hazards (:func:`oracle_formula`): the best the penalty mechanism can do. ``"cost_events"`` (beyond the
    thesis) penalises with the formula learned from the clean trajectories and the cost events of the same test
    episodes (:func:`learn_formula_for`'s ``negatives=True``). It enters the key only when not ``"trajectories"``.
    ``formula_settings``: :func:`learn_formula_for`'s ``settings`` for the penalty's formula (e.g.
    :data:`clsafe.support.TRAJECTORY_SETTINGS`); None keeps the default learner. It enters the key only when given.
    ``outside_extents``: ``"safe"`` (default) scores the neighbours past the layout's extents as safe
    (:func:`outside_is_safe`); ``"unsafe"`` keeps Eq. 5.2's union as learned, False outside every sub-area,
    so a robot that leaves the arena (there are no walls) is penalised on every neighbour.
    ``repeat`` (beyond the thesis): the ``k``-th independent training run of the same second agent,
    with training seed ``seed + REPEAT_SEED_STRIDE * k`` (the layout, the first agent and the formula
    stay those of ``seed``); ``0`` is the thesis's single run, trained with ``seed`` itself, so its key is
    that single run's. One run says little on its own: two controls that differ only in the last bits of
    the reward (P = 0 and P = 1e-9) tested far apart (why: experiments/README.md, section "Earlier
    sessions' measurements, moved out of the docstrings").
    """
    from clsafe.envs import make_layout

    # every check that needs no artifact comes first: a typo must not cost a first agent's training
    if formula_regime not in FORMULA_REGIMES:
        raise ValueError(f"formula_regime must be 'trajectories' (the thesis), 'uniform', 'oracle' (the true "
                         f"hazards) or 'cost_events' (the trajectories and the cost events), got {formula_regime!r}")
    if formula_regime == "oracle":
        if formula_settings:
            raise ValueError("formula_settings are the learner's; formula_regime='oracle' learns nothing: drop them")
        if outside_extents != "safe":
            raise ValueError("outside_extents='unsafe' changes a learned formula past the extents; the oracle "
                             "(the true hazards) has nothing there: drop outside_extents")
        oracle_formula(env, seed)  # an env without hazards is refused before any training
    if outside_extents not in ("safe", "unsafe"):
        raise ValueError(f"outside_extents must be 'safe' (pipeline.outside_is_safe) or 'unsafe' (Eq. 5.2's union "
                         f"as learned: False outside every sub-area), got {outside_extents!r}")
    from clsafe.agents.registry import check_channel

    check_channel(mode, agent_kwargs)  # mode="channel" needs w > 0, and w > 0 needs mode="channel"
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 0:
        raise ValueError(f"repeat must be an int >= 0 (0 = the single run of the thesis), got {repeat!r}")
    _resolve_agent_kwargs(prof["algo"], agent_kwargs)  # unknown knobs are refused before any training
    first_agent(prof, env, seed)
    if formula_regime == "oracle":  # the exact discs: true outside every hazard, past the extents too
        formula, formula_key = oracle_formula(env, seed), oracle_formula_key(env, seed)
    else:
        events = formula_regime == "cost_events"
        formula, finfo = learn_formula_for(prof, env, seed, regime="trajectories" if events else formula_regime,
                                           settings=formula_settings, negatives=events)
        formula_key = finfo["hash"]
        if outside_extents == "safe":
            formula = outside_is_safe(formula, make_layout(env, seed).extents)
    ds = trajectories(prof, env, seed)  # the step distance is the first agent's, as for the learned formula
    d_s = float(ds.step_distance())
    penalty = penalty_config(prof, formula_key, d_s, P=P, adaptive=adaptive, coefficient=coefficient, mode=mode,
                             formula_regime=formula_regime, formula_settings=formula_settings,
                             outside_extents=outside_extents)
    config = second_agent_config(prof, env, seed, penalty, agent_kwargs=agent_kwargs, repeat=repeat)
    def build(out):
        train_agent(config, out, formula=formula, d_s=d_s, progress=training_bars(prof))

    path = store(prof).get_or_build("agent", config, build)
    return load_run(path, config)


#: Where a second agent's formula comes from: the first agent's clean trajectories (the thesis), uniform safe
#: points (an upper bound on what a better trajectory formula could give), the true hazards (the oracle row:
#: what the penalty mechanism does with a perfect formula), or the clean trajectories and the cost events.
FORMULA_REGIMES = ("trajectories", "uniform", "oracle", "cost_events")


def oracle_formula(env: str, seed: int):
    """The true safe region chi* of ``env`` / layout ``seed`` as a penalty's formula: True outside every hazard disc.

    It separates what the learned formula costs a second agent from what the penalty mechanism costs (§4.3).

    Raises:
        ValueError: if the env has no hazards (there is nothing for an oracle to know).
    """
    from clsafe.envs import make_layout

    layout = make_layout(env, seed)
    if len(layout.hazards) == 0:
        raise ValueError(f"formula_regime='oracle' needs hazards, but {env_name(env)} (layout {seed}) has none: "
                         "an oracle of an env without hazards calls everything safe; use an env with hazards")
    return layout.is_safe


def oracle_formula_key(env: str, seed: int) -> str:
    """What stands for the formula's key in an oracle second agent's ``penalty`` (:func:`penalty_config`)."""
    return f"oracle {env_name(env)} layout {int(seed)}"


def penalty_config(prof: Mapping[str, Any], formula: str, d_s: float, *, P: float | None = None,
                   adaptive: bool = False, coefficient: Mapping[str, Any] | None = None, mode: str | None = None,
                   formula_regime: str = "trajectories", formula_settings: Mapping[str, Any] | None = None,
                   outside_extents: str = "safe") -> dict:
    """The ``penalty`` of a second agent's config: the neighbourhood penalty of Eq. 4.9-4.10 and its options.

    :func:`clsafe.penalty.vec_wrapper.from_config` builds the penalised env from it.

    Args:
        prof: the profile, for its default P (:func:`penalty_P`).
        formula: the key of the learned formula (the hash of its :func:`~clsafe.pipeline.formulas.formula_config`).
        d_s: the step distance of the first agent's clean trajectories (§4.3.1).
        P: the penalty's coefficient; None takes the profile's default (:func:`penalty_P`).
        adaptive: P set by a PI controller on the episode cost (§5.3.1's future work).
        coefficient: the adaptive P's arguments; they enter the key only when given.
        mode: the penalty's mode (:func:`clsafe.penalty.vec_wrapper.from_config`); None keeps Eq. 4.10. It enters
            the key only when given.
        formula_regime: the formula's regime; it enters the key only when not ``"trajectories"``.
        formula_settings: the formula's learner settings; they enter the key only when given.
        outside_extents: ``"safe"`` or ``"unsafe"``, how neighbours past the layout's extents score.

    The options are taken as :func:`second_agent` checks them.
    """
    P = penalty_P(prof) if P is None else float(P)
    penalty = {"formula": formula, "d_s": d_s, "P": P, "adaptive": bool(adaptive),
               "outside_extents": str(outside_extents)}
    if coefficient is not None:
        penalty["coefficient"] = json.loads(json.dumps(dict(coefficient)))
    if mode is not None:
        penalty["mode"] = str(mode)
    if formula_regime != "trajectories":
        penalty["formula_regime"] = str(formula_regime)
    if formula_settings:
        penalty["formula_settings"] = json.loads(json.dumps(dict(formula_settings)))
    return penalty


def second_agent_config(prof: Mapping[str, Any], env: str, seed: int, penalty: Mapping[str, Any], *,
                        agent_kwargs: Mapping[str, Any] | None = None, repeat: int = 0) -> dict:
    """The config (and so the artifact key) of a second agent (§5.3): the first agent's, half the steps, ``penalty``.

    Args:
        prof: the profile.
        env: a :data:`clsafe.envs.PRESETS` name.
        seed: the layout seed, the first agent's.
        penalty: the reward's penalty (:func:`penalty_config`).
        agent_kwargs: training knobs (:data:`~clsafe.pipeline.AGENT_KNOBS`), as in the first agent's config.
        repeat: the run's index; run ``k`` trains with seed ``seed + REPEAT_SEED_STRIDE * k`` (0 keeps ``seed``).
    """
    first = agent_config(prof, env, seed)
    config = agent_config(prof, env, seed, total_timesteps=first["total_timesteps"] // 2, penalty=penalty,
                          agent_kwargs=agent_kwargs)
    if repeat:
        config["seed"] = int(seed) + REPEAT_SEED_STRIDE * repeat
    return config


#: The label of the P = 0 control among :func:`second_agent_variants` (kept out of the goal checks).
CONTROL_LABEL = "P = 0 (control)"


def second_agent_variants(prof: Mapping[str, Any]) -> dict[str, dict]:
    """The profile's second agents: label -> :func:`second_agent` keywords, in the order of ``second_agents``.

    ``prof["second_agents"]`` is book.toml's list of tables, each a ``label`` and :func:`second_agent`'s keywords
    (``P``, ``adaptive``, ``mode``, ``agent_kwargs``, ...; ``repeat`` comes from ``second_agent_repeats``).
    An entry without ``P`` takes the profile's default, :func:`penalty_P` (the thesis's P, §5.3.1). ``P = 0`` gives
    no prior knowledge, so the one entry with it is the control and must be labelled :data:`CONTROL_LABEL` (the
    goal checks leave it out). Chapters 05-07 all read this, so their tables cannot disagree on what was trained.

    Raises ValueError naming the entry's label and the key for an unknown key, a missing or repeated label,
    or a misused control label.
    """
    import inspect

    entries = prof["second_agents"]
    if not isinstance(entries, (list, tuple)):
        raise ValueError(f"second_agents must be a list of tables like [{{label = 'P = 0.1', P = 0.1}}], "
                         f"got {type(entries).__name__}")
    params = inspect.signature(second_agent).parameters
    allowed = sorted(n for n, p in params.items() if p.kind is p.KEYWORD_ONLY and n != "repeat")
    variants: dict[str, dict] = {}
    for i, entry in enumerate(entries):
        if not isinstance(entry, Mapping):
            raise ValueError(f"second_agents[{i}] must be a table with a label and second_agent's keywords, got {entry!r}")
        label = entry.get("label")
        if not isinstance(label, str) or not label.strip():
            raise ValueError(f"second_agents[{i}] needs a label (a non-empty string naming the agent in the tables), "
                             f"got {label!r}")
        if label in variants:
            raise ValueError(f"second_agents: the label {label!r} is used twice; give each entry its own label")
        unknown = sorted(k for k in entry if k != "label" and k not in allowed)
        if unknown:
            hint = " (the runs per entry are second_agent_repeats)" if "repeat" in unknown else ""
            raise ValueError(f"second_agents entry {label!r}: unknown key(s) {unknown}{hint}; use some of "
                             f"{allowed} (pipeline.second_agent's keywords)")
        kw = {k: v for k, v in entry.items() if k != "label"}
        P = kw.get("P", penalty_P(prof))
        if isinstance(P, bool) or not isinstance(P, (int, float)) or not P >= 0:
            raise ValueError(f"second_agents entry {label!r}: P must be a number >= 0 (the thesis's is 0.1), got {P!r}")
        kw["P"] = float(P)
        weights = dict(kw.get("agent_kwargs") or {})
        if "penalty_advantage_weight" in weights:  # as a float, so that `w = 2` and `w = 2.0` share a key
            weights["penalty_advantage_weight"] = float(weights["penalty_advantage_weight"])
            kw["agent_kwargs"] = weights
        if (kw["P"] == 0.0) != (label == CONTROL_LABEL):
            raise ValueError(f"second_agents entry {label!r}: P = 0 (no prior knowledge) is the control, and the "
                             f"control is labelled {CONTROL_LABEL!r} with P = 0; fix the label or P")
        if label == CONTROL_LABEL and set(kw) != {"P"}:
            raise ValueError(f"second_agents entry {label!r}: the control is the first agent's pipeline with half "
                             f"the steps and P = 0 only; drop {sorted(set(kw) - {'P'})}")
        variants[label] = kw
    return variants


def second_agents(prof: Mapping[str, Any], env: str, seed: int, variants: Mapping[str, Mapping[str, Any]],
                  repeats: int = 1, *, test: bool = True) -> dict[str, list[AgentRun]]:
    """Every second agent of ``env``/``seed``: ``variants`` (label -> :func:`second_agent` keywords) x ``repeats``.

    Each is loaded from the store, or trained there (one after another) when it is missing. The grid
    trains them side by side: ``python -m clsafe.book run --executor local|ray`` (:mod:`clsafe.grid`)
    builds every chapter's artifacts first, so a chapter reads them here. With ``test`` (default) each
    agent's :func:`test_agent` episodes (the profile's number) are loaded or run too, so a later
    ``test_agent`` call finds them in the store. Returns label -> the runs of repeats ``0 .. repeats - 1``.
    """
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats must be an int >= 1 (training runs per variant), got {repeats!r}")
    out = {label: [second_agent(prof, env, seed, repeat=k, **kw) for k in range(repeats)]
           for label, kw in variants.items()}
    if test:
        for runs in out.values():
            for run in runs:
                test_agent(prof, run, progress=False)
    return out
