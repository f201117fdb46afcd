"""clsafe.results' tables (Tables 5.2-5.5, Summary, goals, discussion) from measured tests, without any stage.

A :class:`~clsafe.results.Measurements` loads each group of artifacts when a table first reads it; here every
group is given, so the tables are checked on numbers we know. The smoke book (``test_chapters.py``) runs the same
builders on real artifacts through chapters 05-07."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from clsafe import pipeline, results

CONTROL = pipeline.CONTROL_LABEL


def _t(cost, safe, ret, outside=1.0, goals=2.0):
    return {"AverageEpCost": cost, "PercentageSafe": safe, "AverageEpRet": ret, "PercentageOutside": outside,
            "AverageEpGoals": goals}


def _measured(name="standard", with_control=True):
    prof = SimpleNamespace(name=name, envs=["PointGoal1"], seeds=[0], second_agent_repeats=2, cost_limit=5.0,
                           total_timesteps=1000, test_episodes=10)
    variants = {"P = 0.1": {"P": 0.1}, **({CONTROL: {"P": 0.0}} if with_control else {})}
    m = results.Measurements(prof, variants)
    first = _t(40.0, 50.0, 10.0)
    m.__dict__.update(  # what the cached properties would load
        firsts={"PointGoal1": [first]}, references={"PointGoal1": [_t(80.0, 20.0, 16.0)]},
        ceilings={("PointGoal1", 0): 0.8},
        subareas={("PointGoal1", r): [{"score": {"f1": 0.7, "recall_neg": 0.6, "precision_neg": 0.5},
                                       "wall_seconds": 3.0}] for r in pipeline.FORMULA_DATA},
        second={("PointGoal1", "P = 0.1"): {"firsts": [first, first], "tests": [_t(2.0, 92.0, 9.0), _t(4.0, 88.0, 7.0)],
                                            "seeds": [0, 100]},
                **({("PointGoal1", CONTROL): {"firsts": [first, first], "tests": [_t(30.0, 60.0, 9.5),
                                                                                   _t(34.0, 58.0, 10.5)],
                                              "seeds": [0, 100]}} if with_control else {})})
    return m


def _column(t, name):
    i = t.header.index(name)
    return [r[i] for r in t.rows]


def test_table_5_5_against_the_first_agent_and_the_control():
    m = _measured()
    t = results.table_5_5(m)
    assert t.title.startswith("Table 5.5") and _column(t, "second agent") == ["P = 0.1", CONTROL]
    assert _column(t, "second %Safe")[0] == "90.0 \u00b1 2.8" and _column(t, "&Delta; %Safe")[0] == "+40.0 \u00b1 2.8"
    assert _column(t, "first %Safe") == ["50.0", "50.0"]  # the first agent once per seed, not per repeat
    c = results.table_5_5_control(m)
    assert _column(c, "&Delta; %Safe vs control") == ["+31.0", "&ndash;"]
    assert _column(c, "AvgEpRet vs control") == ["-20.0%", "&ndash;"]
    assert _column(c, "%Safe, every run")[0] == "92.0 (seed 0), 88.0 (seed 100)"


def test_without_a_control_the_tables_and_goals_still_build():
    m = _measured(with_control=False)
    assert _column(results.table_5_5_control(m), "&Delta; %Safe vs control") == ["&ndash;"]
    goals = results.book_goals(m, shields=False)
    assert not any("control" in g["goal"] for g in goals)
    assert any("P = 0.1" in g["goal"] for g in goals)
    assert "against the full-budget first agent +40.0 points" in "\n".join(results.discussion(m))


def test_summary_puts_the_control_first_and_judges_the_others_against_it():
    s = results.summary(_measured())
    agents = _column(s, "agent")
    assert agents == ["unconstrained reference (lambda = 0)", "first agent", CONTROL, "P = 0.1"]
    assert _column(s, "against the control")[-1] == "safer yes, return no"
    assert _column(s, "against the control")[1] == "formula F1 0.700 (data ceiling 0.800)"


def test_book_goals_and_discussion_follow_the_numbers():
    m = _measured()
    goals = {g["goal"]: g for g in results.book_goals(m, shields=False)}
    safer = goals["Environment-1: second agent (P = 0.1): PercentageSafe above the control's by more than the runs' spread"]
    assert safer["met"] is True and "+31.0 points" in safer["measured"]
    text = "\n".join(results.discussion(m))
    assert "31.0 points, more than the runs' spread of 2.8" in text.replace("+31.0", "31.0")
    # the same agent with the control as safe: the sentence turns, with no hand-typed verdict
    m.second[("PointGoal1", CONTROL)]["tests"] = [_t(3.0, 91.0, 9.5), _t(3.0, 90.0, 10.5)]
    assert "not more than the runs' spread" in "\n".join(results.discussion(m))
    assert "smoke" not in text and "smoke" in "\n".join(results.discussion(_measured(name="smoke")))


def test_write_results_takes_the_tables_with_their_titles(tmp_path):
    m = _measured()
    tables = [results.table_5_5(m), results.summary(m)]
    _, md = results.write_results(tmp_path, profile="standard", tables=tables, goals=results.book_goals(m, shields=False),
                                  context=results.context(m))
    text = md.read_text()
    assert "## Table 5.5: the agents with prior knowledge, against the first agent" in text and "## Summary" in text
    assert "environments: PointGoal1; seeds: 0; first-agent steps: 1,000; test episodes: 10" in text
    with pytest.raises(ValueError, match="no title"):
        results.write_results(tmp_path, profile="standard", tables=[results.table(["a"], [[1]])])


def _with_shields(m):
    m.__dict__["shielded"] = {
        ("PointGoal1", "trajectories"): [{**_t(44.0, 96.0, 8.0), "ShieldedStepShare": 0.32, "WallSeconds": 20.7}],
        ("PointGoal1", "cost_events"): [{**_t(0.0, 100.0, 9.5), "ShieldedStepShare": 0.30, "WallSeconds": 20.1}],
        ("PointGoal1", "oracle"): [{**_t(0.3, 99.6, 9.8), "ShieldedStepShare": 0.24, "WallSeconds": 21.8}]}
    return m


def test_shield_table_and_goals():
    m = _with_shields(_measured())
    t = results.shield_table(m)
    assert _column(t, "agent") == ["first agent, no shield", *results.SHIELD_LABELS.values(),
                                   "second agent, P = 0.1 (2 runs)"]  # the control is not an Eq. 4.10 agent
    assert _column(t, "% steps changed")[1:4] == ["32.0", "30.0", "24.0"]
    assert _column(t, "% safe")[-1] == "90.0 \u00b1 2.8"
    goals = [g for g in results.book_goals(m) if "shield" in g["goal"]]
    by = {g["goal"].split(": ", 1)[1]: g for g in goals}
    learned = "first agent with the shield from the learned formula"
    assert by[f"{learned}: PercentageSafe at least the best Eq. 4.10 second agent's"]["met"] is True  # 96 >= 90
    assert by[f"{learned}: AvgTestCost at most z = 5"]["met"] is False
    assert by[f"{learned}: AvgEpRet at least 90% of the unshielded first agent's"]["met"] is False  # 8.0 / 10.0
    events = "first agent with the shield from the formula learned with the cost events"
    assert by[f"{events}: AvgTestCost at most z = 5"]["met"] is True
    assert by["first agent with the oracle shield (true hazards): PercentageSafe >= 99 %"]["met"] is True
    assert not [g for g in results.book_goals(m, shields=False) if "shield" in g["goal"]]


def test_shield_goals_judge_the_return_against_the_unshielded_agent():
    first, shielded = [_t(40.0, 50.0, 10.0)], [_t(1.0, 99.0, 9.0)]
    kept = results.shield_goals("s", shielded, first, 5.0)
    assert [g["met"] for g in kept] == [True, True]  # no second agent to beat: cost and return only
    lost = results.shield_goals("s", [_t(1.0, 99.0, 8.9)], first, 5.0)
    assert lost[-1]["met"] is False and "89%" in lost[-1]["measured"]
    assert results.shield_goals("o", [_t(9.0, 98.9, 1.0)], first, 5.0, oracle=True)[0]["met"] is False


def test_an_agent_without_cost_events_has_no_cost_events_shield_row_or_goal():
    m = _with_shields(_measured())
    m.shielded[("PointGoal1", "cost_events")] = [None]
    assert results.SHIELD_LABELS["cost_events"] not in _column(results.shield_table(m), "agent")
    assert not [g for g in results.book_goals(m) if "cost events" in g["goal"]]
    assert [g for g in results.book_goals(m) if "learned formula" in g["goal"]]
