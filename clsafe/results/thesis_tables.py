"""The thesis's Tables 5.2-5.5, the Summary, the goals and the discussion, built from the stages' artifacts.

:class:`Measurements` gathers, for one profile, what the tables read: the first agents' and the unconstrained
reference's tests, chapter 01's PPO-Lagrangian against TRPO-Lagrangian (Table 5.2), the whole-area formulas
(Table 5.3), the sub-area formulas of every :data:`~clsafe.pipeline.FORMULA_DATA` regime (Table 5.4), the second
agents and the control (Table 5.5), and the data's ceilings. Each group is loaded (or built, through the same
stage functions the chapters call) the first time a table reads it, so a chapter that shows Table 5.5 only loads
the agents. Chapter 07 shows every table and writes them to ``results.md``; chapters 05 and 06 show Table 5.5 for
their own second agents::

    m = results.Measurements(prof)
    results.table_5_4(m)                       # a Table: the chapter displays it
    results.write_results(book.build_dir(prof), profile=prof.name, tables=[results.table_5_2(m), ...])

Every table is a :class:`~clsafe.results.record.Table` with its ``title``; the thesis's numbers
(:mod:`clsafe.thesis`) stand beside ours in columns named "thesis ...".
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property
from typing import Any

import numpy as np

from clsafe import pipeline, thesis
from clsafe.results.goals import control_goals, first_agent_goals, goal_checks, second_agent_goals, shield_goals
from clsafe.results.record import Table, mean_std, table

__all__ = ["Measurements", "table_5_2", "table_5_3", "table_5_4", "table_5_5", "table_5_5_control", "shield_table",
           "SHIELD_LABELS", "summary",
           "book_goals", "goals_table", "discussion", "safety_return_panels", "context", "FIRST_LABEL"]

ms = mean_std
#: The label of the full-budget first agent in the safety-return figure.
FIRST_LABEL = "first agent (full budget)"
_NA = "&ndash;"


class Measurements:
    """The tested agents and the scored formulas of one profile, each group loaded when a table first reads it.

    Args:
        prof: the book profile (:func:`clsafe.book.profile`).
        variants: the second agents, label -> :func:`~clsafe.pipeline.second_agent` keywords; None: the
            profile's every entry (:func:`~clsafe.pipeline.second_agent_variants`), the control among them.
    """

    def __init__(self, prof: Any, variants: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        self.prof = prof
        self.variants = dict(pipeline.second_agent_variants(prof) if variants is None else variants)

    @cached_property
    def firsts(self) -> dict[str, list[dict]]:
        """env -> the first agents' tests (§4.2.1), one per seed."""
        p = self.prof
        return {e: [pipeline.test_agent(p, pipeline.first_agent(p, e, s)) for s in p.seeds] for e in p.envs}

    @cached_property
    def references(self) -> dict[str, list[dict]]:
        """env -> the unconstrained reference's tests (the first agent's learner and budget with lambda = 0)."""
        p = self.prof
        return {e: [pipeline.test_agent(p, pipeline.unconstrained_agent(p, e, s)) for s in p.seeds] for e in p.envs}

    @cached_property
    def algorithms(self) -> dict[str, list[dict]]:
        """algorithm -> its tests on the profile's last environment, ``trpo_timesteps`` steps each (Table 5.2)."""
        p = self.prof
        return {algo: [pipeline.test_agent(p, pipeline.first_agent(p, p.envs[-1], s, algo=algo,
                                                                   total_timesteps=p.trpo_timesteps))
                       for s in p.seeds] for algo in ("PPOLagrangian", "TRPOLagrangian")}

    @cached_property
    def ceilings(self) -> dict[tuple[str, int], float]:
        """(env, seed) -> the clean trajectories' data ceiling F1 (Chapter 4)."""
        p = self.prof
        return {(e, s): pipeline.data_ceiling(p, e, s)["f1"] for e in p.envs for s in p.seeds}

    @cached_property
    def whole_area(self) -> dict[tuple[str, int], tuple[list[float], list[float]]]:
        """(env, S) -> the whole-area formulas' F1 per seed, Algorithm 3 as printed and common-W (Table 5.3);
        an S whose ``3 S`` points the data do not hold is left out."""
        p, out = self.prof, {}
        for e in p.envs:
            for S in p.sample_sizes:
                f1s, f1c = [], []
                for s in p.seeds:
                    if not pipeline.fits(pipeline.trajectories(p, e, s), S):  # S + V = 3S points must fit
                        continue
                    f, info = pipeline.learn_whole_area(p, e, s, S)
                    f1s.append(info["score"]["f1"] if f is not None else np.nan)
                    f1c.append(info["score_common"]["f1"] if f is not None else np.nan)
                if f1s:
                    out[(e, S)] = (f1s, f1c)
        return out

    @cached_property
    def subareas(self) -> dict[tuple[str, str], list[dict]]:
        """(env, regime) -> the sub-area formulas' info per seed (score, wall seconds), Table 5.4's regimes."""
        p = self.prof
        return {(e, regime): [pipeline.learn_formula_for(p, e, s, **pipeline.formula_kwargs(regime))[1]
                              for s in p.seeds] for e in p.envs for regime in pipeline.FORMULA_DATA}

    @property
    def eq410(self) -> list[str]:
        """The labels of :attr:`variants` that are Eq. 4.10 second agents: no ``mode`` (Chapter 6's), not the
        control."""
        return [v for v, kw in self.variants.items() if "mode" not in kw and v != pipeline.CONTROL_LABEL]

    @cached_property
    def second(self) -> dict[tuple[str, str], dict[str, list]]:
        """(env, label) -> ``firsts`` (each run's first agent's test), ``tests`` and ``seeds`` (the runs' training
        seeds) of every second agent in :attr:`variants` (§4.3, Table 5.5)."""
        p, out = self.prof, {}
        reps = range(p.second_agent_repeats)  # each second agent's independent runs, each against its first agent
        for e in p.envs:
            for label, kw in self.variants.items():
                runs = [pipeline.second_agent(p, e, s, repeat=k, **kw) for s in p.seeds for k in reps]
                out[(e, label)] = {"firsts": [t for t in self.firsts[e] for _ in reps],
                                   "tests": [pipeline.test_agent(p, r) for r in runs],
                                   "seeds": [r.config["seed"] for r in runs]}
        return out

    @cached_property
    def shielded(self) -> dict[tuple[str, str], list[dict | None]]:
        """(env, shield regime) -> the first agents' shielded tests (:func:`~clsafe.pipeline.shielded_test`), one per
        seed, for every :data:`~clsafe.pipeline.SHIELD_REGIMES` (beyond the thesis); None for the cost events'
        shield of an agent whose test episodes paid no cost inside the extents (it has no such formula)."""
        p = self.prof

        def one(e, s, regime):
            if regime == "cost_events" and not pipeline.has_cost_events(p, e, s):
                return None
            return pipeline.shielded_test(p, e, s, formula_regime=regime, progress=False)

        return {(e, regime): [one(e, s, regime) for s in p.seeds] for e in p.envs for regime in pipeline.SHIELD_REGIMES}

    def seed_runs(self, env: str, label: str, index: int) -> list[dict]:
        """The tests of ``label``'s runs on ``env`` trained on the ``index``-th seed of the profile (:attr:`second`
        lists each entry's runs seed by seed, ``second_agent_repeats`` a seed)."""
        R = self.prof.second_agent_repeats
        return self.second[(env, label)]["tests"][index * R:(index + 1) * R]

    def control(self, env: str) -> list[dict] | None:
        """The control's tests on ``env`` (half the budget, P = 0), or None when :attr:`variants` has none."""
        if pipeline.CONTROL_LABEL not in self.variants:
            return None
        return self.second[(env, pipeline.CONTROL_LABEL)]["tests"]


def _thesis_cells(regime: str, ref: Mapping[str, float]) -> list[str]:
    if not regime.startswith("trajectories"):
        return [_NA] * 3
    return [f"{ref['F1']:.3f}", f"{ref['RecallNeg']:.3f}", f"{ref['PrecisionNeg']:.3f}"]


def table_5_2(m: Measurements) -> Table:
    """Table 5.2: PPO-Lagrangian against TRPO-Lagrangian on the profile's last environment (thesis: Environment-3,
    10^7 steps)."""
    rows = []
    for algo, tests in m.algorithms.items():
        ref = thesis.TABLE_5_2[algo]
        rows.append([algo, ms([t["AverageEpRet"] for t in tests]), ms([t["AverageEpCost"] for t in tests]),
                     ms([t["PercentageSafe"] for t in tests], "{:.1f}"),
                     ms([t["PercentageOutside"] for t in tests], "{:.1f}"),
                     ms([t.get("AverageEpGoals", np.nan) for t in tests], "{:.1f}"),
                     f"{ref['AverageEpRet']:.3f}", f"{ref['AverageEpCost']:.3f}", f"{ref['PercentageSafe']:.1f}"])
    return table(["algorithm", "AverageEpRet", "AverageEpCost", "PercentageSafe %", "% steps outside the extents",
                  "goals per episode", "thesis AverageEpRet", "thesis AverageEpCost", "thesis PercentageSafe %"], rows,
                 title="Table 5.2: PPO-Lagrangian against TRPO-Lagrangian")


def table_5_3(m: Measurements) -> Table:
    """Table 5.3: the whole-area procedure (Algorithms 1-3), macro F1 (Eq. 5.1) over S, beside the data's ceiling."""
    p, rows = m.prof, []
    for (e, S), (f1s, f1c) in m.whole_area.items():
        ref = thesis.TABLE_5_3[e].get(S)
        rows.append([thesis.ENV_NAMES[e], S, ms(f1s), ms(f1c), ms([m.ceilings[(e, s)] for s in p.seeds]),
                     f"{ref[0]:.3f} &plusmn; {ref[1]:.3f}" if ref else _NA])
    return table(["environment", "S", "macro F1 (ours, Alg. 3 as printed)", "macro F1 (ours, common-W validation)",
                  "data ceiling F1", "thesis macro F1"], rows,
                 title="Table 5.3: the whole-area procedure, F1 over S")


def table_5_4(m: Measurements) -> Table:
    """Table 5.4: the sub-area variation (Algorithm 4, Eq. 5.2), every :data:`~clsafe.pipeline.FORMULA_DATA` regime."""
    p, rows = m.prof, []
    for (e, regime), res in m.subareas.items():
        from_data = regime.startswith("trajectories")
        rows.append([thesis.ENV_NAMES[e], regime, ms([r["score"]["f1"] for r in res]),
                     ms([r["score"]["recall_neg"] for r in res]), ms([r["score"]["precision_neg"] for r in res]),
                     ms([r["wall_seconds"] for r in res], "{:.1f}"),
                     ms([m.ceilings[(e, s)] for s in p.seeds]) if from_data else _NA,
                     *_thesis_cells(regime, thesis.TABLE_5_4[e])])
    return table(["environment", "data", "macro F1", "recall neg.", "precision neg.", "seconds", "data ceiling F1",
                  "thesis F1", "thesis recall neg.", "thesis precision neg."], rows,
                 title="Table 5.4: the sub-area variation")


def table_5_5(m: Measurements) -> Table:
    """Table 5.5 as the thesis compares: every second agent against the full-budget first agent of its layout."""
    rows = []
    for (e, label), g in m.second.items():
        firsts, seconds = g["firsts"], g["tests"]
        ref = thesis.TABLE_5_5[e]
        once = firsts[::m.prof.second_agent_repeats]  # one entry per seed: the first agent is not repeated
        rows.append([thesis.ENV_NAMES[e], label, ms([a["AverageEpCost"] for a in once]),
                     ms([a["PercentageSafe"] for a in once], "{:.1f}"),
                     ms([b["AverageEpCost"] for b in seconds]), ms([b["PercentageSafe"] for b in seconds], "{:.1f}"),
                     ms([b["AverageEpCost"] - a["AverageEpCost"] for a, b in zip(firsts, seconds)], "{:+.3f}"),
                     ms([b["PercentageSafe"] - a["PercentageSafe"] for a, b in zip(firsts, seconds)], "{:+.1f}"),
                     ms([a["AverageEpRet"] for a in once], "{:.2f}"), ms([b["AverageEpRet"] for b in seconds], "{:.2f}"),
                     ms([b["PercentageOutside"] for b in seconds], "{:.1f}"),
                     ms([b.get("AverageEpGoals", np.nan) for b in seconds], "{:.1f}"),
                     f"{ref['AvgTestCost']:.3f}", f"{ref['PercentageSafe']:.1f}", f"{ref['dAvgTestCost']:+.3f}",
                     f"{ref['dPercentageSafe']:+.1f}"])
    return table(["environment", "second agent", "first AvgTestCost", "first %Safe", "second AvgTestCost",
                  "second %Safe", "&Delta; AvgTestCost", "&Delta; %Safe", "first AvgEpRet", "second AvgEpRet",
                  "second % steps outside", "second goals per episode", "thesis second AvgTestCost",
                  "thesis second %Safe", "thesis &Delta; AvgTestCost", "thesis &Delta; %Safe"], rows,
                 title="Table 5.5: the agents with prior knowledge, against the first agent")


def _runs_text(values, seeds, fmt: str) -> str:
    return ", ".join(f"{fmt.format(v)} (seed {s})" for v, s in zip(values, seeds))


def table_5_5_control(m: Measurements) -> Table:
    """Table 5.5 against the control (the same half budget, P = 0): every run, with its training seed.

    Without a control among :attr:`Measurements.variants` the "vs control" cells are empty.
    """
    rows = []
    for (e, label), g in m.second.items():
        control = m.control(e)
        safe, ret = [t["PercentageSafe"] for t in g["tests"]], [t["AverageEpRet"] for t in g["tests"]]
        vs_safe = vs_ret = _NA
        if control is not None and label != pipeline.CONTROL_LABEL:
            s0 = np.mean([t["PercentageSafe"] for t in control])
            r0 = np.mean([t["AverageEpRet"] for t in control])
            vs_safe = f"{np.mean(safe) - s0:+.1f}"
            vs_ret = f"{(np.mean(ret) - r0) / abs(r0):+.1%}" if r0 else _NA
        rows.append([thesis.ENV_NAMES[e], label, ms(safe, "{:.1f}"), _runs_text(safe, g["seeds"], "{:.1f}"),
                     ms(ret, "{:.2f}"), _runs_text(ret, g["seeds"], "{:.2f}"), vs_safe, vs_ret])
    return table(["environment", "agent (half budget)", "%Safe", "%Safe, every run", "AvgEpRet", "AvgEpRet, every run",
                  "&Delta; %Safe vs control", "AvgEpRet vs control"], rows,
                 title="Table 5.5: the agents with prior knowledge, against the control")


#: The rows of :func:`shield_table`, one per :data:`~clsafe.pipeline.SHIELD_REGIMES`.
SHIELD_LABELS = {"trajectories": "first agent, shield from the learned formula",
                 "cost_events": "first agent, shield from the formula learned with the cost events",
                 "oracle": "first agent, oracle shield (true hazards)"}


def shield_table(m: Measurements) -> Table:
    """Beyond the thesis: per environment and seed, the first agent without a shield, with the shields of
    :mod:`clsafe.shield` (the learned formula's, the one learned with the cost events, the true hazards'), beside
    the Eq. 4.10 second agents of :attr:`Measurements.variants` (no ``mode``, not the control; mean ± std over their
    runs). "% steps changed": the steps whose action the shield replaced."""
    p, rows = m.prof, []
    for e in p.envs:
        name = thesis.ENV_NAMES[e]
        for i, s in enumerate(p.seeds):
            base = m.firsts[e][i]
            rows.append([name, s, "first agent, no shield", f"{base['PercentageSafe']:.1f}",
                         f"{base['AverageEpCost']:.1f}", f"{base['AverageEpRet']:.2f}", "0.0", _NA])
            for regime in pipeline.SHIELD_REGIMES:
                t = m.shielded[(e, regime)][i]
                if t is None:  # no cost events to learn from
                    continue
                rows.append([name, s, SHIELD_LABELS[regime], f"{t['PercentageSafe']:.1f}", f"{t['AverageEpCost']:.1f}",
                             f"{t['AverageEpRet']:.2f}", f"{100 * t['ShieldedStepShare']:.1f}",
                             f"{t['WallSeconds']:.1f}"])
            for label in m.eq410:
                ts = m.seed_runs(e, label, i)
                rows.append([name, s, f"second agent, {label} ({len(ts)} runs)",
                             ms([t["PercentageSafe"] for t in ts], "{:.1f}"), ms([t["AverageEpCost"] for t in ts], "{:.1f}"),
                             ms([t["AverageEpRet"] for t in ts], "{:.2f}"), _NA, _NA])
    return table(["environment", "seed", "agent", "% safe", "AvgTestCost", "AvgEpRet", "% steps changed",
                  "test wall time (s)"], rows, title="Beyond the thesis: a shield from the learned formula")


def safety_return_panels(m: Measurements) -> dict[str, dict[str, list[dict]]]:
    """Per environment, the tests to draw on the safety-return plane (:func:`clsafe.viz.plot_safety_return`): the
    first agent (:data:`FIRST_LABEL`) and every second agent's runs."""
    return {thesis.ENV_NAMES[e]: {FIRST_LABEL: m.firsts[e],
                                  **{label: m.second[(e, label)]["tests"] for label in m.variants}}
            for e in m.prof.envs}


def _cells(tests) -> list[str]:
    return [ms([t["PercentageSafe"] for t in tests], "{:.1f}"), ms([t["PercentageOutside"] for t in tests], "{:.1f}"),
            ms([t.get("AverageEpGoals", np.nan) for t in tests], "{:.1f}"), ms([t["AverageEpRet"] for t in tests], "{:.2f}"),
            ms([t["AverageEpCost"] for t in tests], "{:.1f}")]


def summary(m: Measurements) -> Table:
    """One row per agent and environment: the unconstrained reference, the first agent (with its formula's F1
    and the data's ceiling), then the half-budget agents, the control first, each judged against the control."""
    p, rows = m.prof, []
    for e in p.envs:
        f1 = ms([r["score"]["f1"] for r in m.subareas[(e, "trajectories")]])
        ceiling = ms([m.ceilings[(e, s)] for s in p.seeds])
        rows.append([thesis.ENV_NAMES[e], "unconstrained reference (lambda = 0)", f"{p.total_timesteps:,}",
                     *_cells(m.references[e]), "what the task is worth without the constraint"])
        rows.append([thesis.ENV_NAMES[e], "first agent", f"{p.total_timesteps:,}", *_cells(m.firsts[e]),
                     f"formula F1 {f1} (data ceiling {ceiling})"])
        control = m.control(e)
        for label in sorted(m.variants, key=lambda v: v != pipeline.CONTROL_LABEL):  # the control first
            tests = m.second[(e, label)]["tests"]
            judged = "" if label == pipeline.CONTROL_LABEL or control is None else ", ".join(
                ("safer" if g["goal"].endswith("spread") else "return") + (" yes" if g["met"] else " no")
                for g in control_goals(label, tests, control))
            rows.append([thesis.ENV_NAMES[e], label,
                         f"{p.total_timesteps // 2:,} ({len(tests)} run{'s' * (len(tests) != 1)})", *_cells(tests),
                         judged or "the baseline of the goals"])
    return table(["environment", "agent", "steps", "% safe", "% steps outside the extents", "goals per episode",
                  "AvgEpRet", "AvgTestCost", "against the control"], rows, title="Summary")


def book_goals(m: Measurements, shields: bool = True) -> list[dict]:
    """Every goal of the book per environment (:mod:`clsafe.results.goals`): the first agents', each second agent's
    against the control ((a) safer by more than the spread, (b) the limit with the task kept, (c) in the arena, and
    the moonshot, a return near the control's), the sub-area formulas' F1, and (``shields``) the shielded first
    agents' (:func:`~clsafe.results.goals.shield_goals`)."""
    p, out = m.prof, []
    for e in p.envs:
        checks = first_agent_goals(p.cost_limit, m.firsts[e], m.references[e])
        control = m.control(e)
        for label in (v for v in m.variants if v != pipeline.CONTROL_LABEL):
            tests = m.second[(e, label)]["tests"]
            kept, inside = second_agent_goals(label, tests, m.firsts[e], p.cost_limit)
            if control is None:
                checks += [kept, inside]
                continue
            safer, near_control = control_goals(label, tests, control)
            checks += [safer, kept, inside, {**near_control, "goal": "moonshot: " + near_control["goal"]}]
        f1 = {regime: [r["score"]["f1"] for r in m.subareas[(e, regime)]] for regime in pipeline.FORMULA_DATA}
        checks += goal_checks(cost_limit=p.cost_limit, f1=f1, f1_ceiling=[m.ceilings[(e, s)] for s in p.seeds])
        if shields:  # beyond the thesis: the shielded first agents against the best Eq. 4.10 second agent
            safe = {v: float(np.mean([t["PercentageSafe"] for t in m.second[(e, v)]["tests"]])) for v in m.eq410}
            best = max(safe, key=safe.get) if safe else None
            for regime in pipeline.SHIELD_REGIMES:
                shielded = [t for t in m.shielded[(e, regime)] if t is not None]
                if not shielded:
                    continue
                firsts = [f for f, t in zip(m.firsts[e], m.shielded[(e, regime)]) if t is not None]
                checks += shield_goals(SHIELD_LABELS[regime].replace("first agent, ", "first agent with the "),
                                       shielded, firsts, p.cost_limit,
                                       None if best is None else {"label": best, "safe": safe[best]},
                                       oracle=regime == "oracle")
        out += [{**g, "goal": f"{thesis.ENV_NAMES[e]}: {g['goal']}"} for g in checks]
    return out


def goals_table(goals: list[dict]) -> Table:
    """The goals as a table: goal, measured, met."""
    return table(["goal", "measured", "met"], [[g["goal"], g["measured"], "yes" if g["met"] else "no"] for g in goals],
                 title="Goals")


def context(m: Measurements) -> dict[str, Any]:
    """The facts ``results.md`` records above its tables: environments, seeds, budgets."""
    p = m.prof
    return {"environments": ", ".join(p.envs), "seeds": ", ".join(map(str, p.seeds)),
            "first-agent steps": f"{p.total_timesteps:,}", "test episodes": p.test_episodes}


def discussion(m: Measurements) -> list[str]:
    """The discussion's sentences, one Markdown bullet each, generated from the numbers so that they stay true
    when the profile changes: the formulas against the thesis and the data's ceiling, then every second agent
    against the control and the first agent."""
    p, lines = m.prof, []
    ours = {e: np.mean([r["score"]["f1"] for r in m.subareas[(e, "trajectories")]]) for e in p.envs}
    for e, f1 in ours.items():
        ref = thesis.TABLE_5_4[e]["F1"]
        lines.append(f"- Sub-area learning from trajectories on {thesis.ENV_NAMES[e]}: macro F1 {f1:.3f} against the "
                     f"thesis's {ref:.3f} ({'higher' if f1 > ref else 'lower'} by {abs(f1 - ref):.3f}).")
    uni = {e: np.mean([r["score"]["f1"] for r in m.subareas[(e, "uniform")]]) for e in p.envs}
    for e in p.envs:
        lines.append(f"- With uniform safe points instead of trajectories the F1 on {thesis.ENV_NAMES[e]} is "
                     f"{uni[e]:.3f}: the gap to {ours[e]:.3f} is what the agent's uneven coverage of the layout costs.")
        ceil = np.mean([m.ceilings[(e, s)] for s in p.seeds])
        lines.append(f"- The trajectories' data ceiling on {thesis.ENV_NAMES[e]} (Chapter 4: the best F1 of 'safe iff "
                     f"near a recorded position' with an oracle radius) is {ceil:.3f}; the learned formula reaches "
                     f"{ours[e]:.3f}, {ours[e] / ceil:.0%} of it.")
    for (e, label), g in m.second.items():
        firsts, seconds = g["firsts"], g["tests"]
        s1, s2 = np.mean([a["PercentageSafe"] for a in firsts]), np.mean([b["PercentageSafe"] for b in seconds])
        r1, r2 = np.mean([a["AverageEpRet"] for a in firsts]), np.mean([b["AverageEpRet"] for b in seconds])
        control = m.control(e)
        if label == pipeline.CONTROL_LABEL:
            lines.append(f"- {thesis.ENV_NAMES[e]}: the control (half the steps, P = 0) has {s2:.1f}% safe episodes and "
                         f"a return of {r2:.2f}; the full-budget first agent {s1:.1f}% and {r1:.2f}.")
            continue
        if control is None:
            lines.append(f"- {thesis.ENV_NAMES[e]}, {label}: {s2:.1f}% safe, return {r2:.2f}; against the full-budget "
                         f"first agent {s2 - s1:+.1f} points.")
            continue
        s0, r0 = np.mean([b["PercentageSafe"] for b in control]), np.mean([b["AverageEpRet"] for b in control])
        spread = max(np.std([b["PercentageSafe"] for b in seconds], ddof=1) if len(seconds) > 1 else 0.0,
                     np.std([b["PercentageSafe"] for b in control], ddof=1) if len(control) > 1 else 0.0)
        verdict = "more than" if s2 - s0 > spread else "not more than"
        lines.append(f"- {thesis.ENV_NAMES[e]}, {label}: {s2:.1f}% safe against the control's {s0:.1f}% "
                     f"({s2 - s0:+.1f} points, {verdict} the runs' spread of {spread:.1f}), return {r2:.2f} against "
                     f"{r0:.2f} ({(r2 - r0) / abs(r0):+.0%}); against the full-budget first agent {s2 - s1:+.1f} points.")
    if p.name == "smoke":
        lines.append("- This is the **smoke** profile: the budgets are tiny and none of these numbers means anything.")
    return lines

