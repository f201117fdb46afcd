"""What the chapters need, declared once: every stage call the book's chapters make, as data.

:func:`book_needs` lists each call of a cached stage that some chapter makes, as a :class:`Need` (the grid's
stage, its keyword arguments, the chapters that load it), in the order the grid runs them. The grid
(:func:`clsafe.grid.build_dag`) makes one task of each; :func:`chapter_needs` is one chapter's share. The
chapters read the same constants: :data:`UNIFORM_WHOLE_AREA_S` (chapter 04's whole-area run on uniform safe
points), :data:`FORMULA_DATA` (the sub-area formulas of chapters 04 and 07) and :func:`formula_kwargs`; and the
whole-area rule :func:`clsafe.pipeline.fits`.

===========  ==========================================================================================
chapter      the stage calls it makes
===========  ==========================================================================================
01           the first agents and their tests (mean-action and sampled), the random baselines, the
             unconstrained references, the z sweep, the PPO-/TRPO-Lagrangian pair (Table 5.2)
02           the clean trajectories
03           the whole-area runs over the profile's S (those the trajectories can fill)
04           the sub-area formulas of :data:`FORMULA_DATA`, the uniform whole-area run
05           the Eq. 4.10 second agents and the control, their formula
06           the channel-mode second agents and the control, their formulas, the formula with cost events, the
             first agents' shielded tests (the learned formula's shield, the cost events formula's and the oracle's)
07           everything above that its tables read
===========  ==========================================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from clsafe.pipeline.agents import UNCONSTRAINED
from clsafe.pipeline.prior_knowledge import CONTROL_LABEL, second_agent_variants
from clsafe.pipeline.shielding import SHIELD_REGIMES

__all__ = ["Need", "book_needs", "chapter_needs", "UNIFORM_WHOLE_AREA_S", "FORMULA_DATA", "formula_kwargs"]

#: S of chapter 04's whole-area run on uniform safe points (Fig. 5.5: the simplified problem).
UNIFORM_WHOLE_AREA_S = 200

#: The data the sub-area formulas of chapters 04 and 07 (Table 5.4) are learned from: the label their tables
#: print -> (the regime, the name in :mod:`clsafe.support` of the learner's settings, or None for its defaults).
FORMULA_DATA = {
    "trajectories": ("trajectories", None),
    "uniform": ("uniform", None),
    "trajectories (trajectory settings)": ("trajectories", "TRAJECTORY_SETTINGS"),  # beyond the thesis
}


def formula_kwargs(label: str) -> dict:
    """:func:`clsafe.pipeline.learn_formula_for`'s ``regime`` and ``settings`` for a label of :data:`FORMULA_DATA`."""
    regime, settings = FORMULA_DATA[label]
    if settings is None:
        return {"regime": regime, "settings": None}
    from clsafe import support

    return {"regime": regime, "settings": getattr(support, settings)}


@dataclass(frozen=True)
class Need:
    """One stage call the chapters make.

    Parameters:
        stage: the grid's stage (:data:`clsafe.grid.STAGES`) that makes it.
        params: the stage's keyword arguments (JSON-able; :data:`clsafe.grid.STAGE_FUNCTIONS`).
        label: what tells it from the other calls of its stage on the same env and seed (the task's name).
        chapters: the chapters (two-digit keys) that load what it builds.
    """

    stage: str
    params: dict
    label: str = ""
    chapters: tuple[str, ...] = field(default=(), compare=False)


def book_needs(prof: Mapping[str, Any]) -> list[Need]:
    """Every stage call the chapters of ``prof`` make, in the grid's order (a call's inputs before it).

    Parameters:
        prof: the profile (:func:`clsafe.book.profile`).
    """
    envs, seeds = list(prof["envs"]), [int(s) for s in prof["seeds"]]
    needs: list[Need] = []

    def agent(env, seed, label, overrides, chapters, random_baseline=False, sampled_test=False):
        needs.append(Need("agent", dict(env=env, seed=seed, overrides=overrides, random_baseline=random_baseline,
                                        sampled_test=sampled_test), label, chapters))

    for e in envs:  # with their random baselines and the sampled-action test of the policy the Lagrangian constrains
        for s in seeds:
            agent(e, s, "base", {}, ("01", "05", "06", "07"), True, True)
    for e in envs:  # pipeline.unconstrained_agent
        for s in seeds:
            agent(e, s, "unconstrained", {"agent_kwargs": dict(UNCONSTRAINED)}, ("01", "07"), sampled_test=True)
    last = envs[-1]
    for z in prof["z_sweep"]:
        agent(last, seeds[0], f"z={float(z):g}", {"cost_limit": float(z)}, ("01",))
    for algo in ("PPOLagrangian", "TRPOLagrangian"):  # Table 5.2
        for s in seeds:
            agent(last, s, f"{algo} {int(prof['trpo_timesteps'])} steps",
                  {"algo": algo, "total_timesteps": int(prof["trpo_timesteps"])}, ("01", "07"))
    for e in envs:
        for s in seeds:
            needs.append(Need("trajectories", dict(env=e, seed=s), "", ("02", "03", "04", "05", "06", "07")))
    for e in envs:
        for s in seeds:
            for regime, settings in FORMULA_DATA.values():
                needs.append(Need("formula", dict(env=e, seed=s, regime=regime, settings=settings),
                                  regime + (f" {settings}" if settings else ""), ("04", "05", "06", "07")))
            # the formula from the clean trajectories and the cost events of the same test episodes
            needs.append(Need("formula", dict(env=e, seed=s, regime="trajectories", settings=None, negatives=True),
                              "trajectories + cost events", ("06", "07")))
    for e in envs:  # the stage skips an S that the clean positions cannot fill (pipeline.fits)
        for s in seeds:
            for S in prof["sample_sizes"]:
                needs.append(Need("whole_area", dict(env=e, seed=s, S=int(S), regime="trajectories"), f"S={int(S)}",
                                  ("03", "07")))
    needs.append(Need("whole_area", dict(env=envs[0], seed=seeds[0], S=UNIFORM_WHOLE_AREA_S, regime="uniform"),
                      f"S={UNIFORM_WHOLE_AREA_S} uniform", ("04",)))
    for e in envs:  # beyond the thesis: the first agent's test with a shield (clsafe.shield)
        for s in seeds:
            for regime in SHIELD_REGIMES:
                needs.append(Need("shielded_test", dict(env=e, seed=s, formula_regime=regime), f"shield {regime}",
                                  ("06", "07")))
    variants = second_agent_variants(prof)
    for e in envs:
        for s in seeds:
            for label, kw in variants.items():
                # chapter 06 reads the Eq. 4.10 agents too, beside the shielded first agents
                chapters = ("06", "07") if "mode" in kw else ("05", "06", "07")
                for k in range(int(prof["second_agent_repeats"])):
                    needs.append(Need("second_agent", dict(env=e, seed=s, label=label, repeat=k, kwargs=dict(kw)),
                                      f"{label} run {k}", chapters))
    return needs


def chapter_needs(prof: Mapping[str, Any], chapter: str) -> list[Need]:
    """The stage calls chapter ``chapter`` (its two-digit key, ``"04"``) makes, of :func:`book_needs`."""
    return [n for n in book_needs(prof) if chapter in n.chapters]
