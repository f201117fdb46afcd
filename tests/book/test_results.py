"""clsafe.results: the goal checks, the results record written by chapter 07, and the tables built from the stages."""

import json

import pytest

from clsafe import results
from clsafe.results import record


def _t(cost, safe, ret):
    return {"AverageEpCost": cost, "PercentageSafe": safe, "AverageEpRet": ret}


def test_goal_checks_first_agent_cost_against_z():
    met = results.goal_checks(cost_limit=5.0, firsts=[_t(4.0, 90, 7.0), _t(6.2, 80, 6.0)])
    assert len(met) == 1 and met[0]["met"] is False and "5.10" in met[0]["measured"]
    ok = results.goal_checks(cost_limit=5.0, firsts=[_t(4.0, 90, 7.0), _t(5.0, 80, 6.0)])
    assert ok[0]["met"] is True


def test_goal_checks_second_agent_safety_and_return():
    firsts = [_t(15.8, 91.0, 6.8)]
    g = results.goal_checks(cost_limit=5.0, firsts=firsts, seconds={"P = 0.1": [_t(2.1, 97.0, 1.74)]})
    by = {x["goal"].split(": ", 1)[1]: x for x in g if x["goal"].startswith("second")}
    assert by["PercentageSafe above the first agent's"]["met"] is True
    assert by["PercentageSafe >= 95 %"]["met"] is True
    ret = by["AvgEpRet within 15% of the first agent's"]
    assert ret["met"] is False and "-74.4%" in ret["measured"]
    # exactly 15 % below still counts as within; a higher return always does
    g2 = results.goal_checks(cost_limit=5.0, firsts=[_t(1, 90, 10.0)], seconds={"a": [_t(0, 99, 8.5)], "b": [_t(0, 89, 12.0)]})
    assert [x["met"] for x in g2[1:]] == [True, True, True, False, False, True]


def test_goal_checks_f1_targets_and_bad_input():
    g = results.goal_checks(cost_limit=5.0, f1={"uniform": [0.95, 0.86], "trajectories": [0.86]})
    assert [x["met"] for x in g] == [True, True]  # uniform mean 0.905 >= 0.90
    with pytest.raises(ValueError, match="regime"):
        results.goal_checks(cost_limit=5.0, f1={"grid": [0.9]})
    with_ceiling = results.goal_checks(cost_limit=5.0, f1={"trajectories": [0.75]}, f1_ceiling=[0.85, 0.87])
    assert with_ceiling[0]["measured"] == "macro F1 0.750 (the data's ceiling: 0.860)" and not with_ceiling[0]["met"]
    labelled = results.goal_checks(cost_limit=5.0, f1={"trajectories (trajectory settings)": [0.86]})
    assert labelled[0]["met"] and "trajectories (trajectory settings) points" in labelled[0]["goal"]
    with pytest.raises(ValueError, match="cost_limit"):
        results.goal_checks(cost_limit=float("nan"))
    with pytest.raises(ValueError, match="needs `firsts`"):
        results.goal_checks(cost_limit=5.0, seconds={"a": [_t(0, 1, 1)]})
    with pytest.raises(ValueError, match="2 seeds"):
        results.goal_checks(cost_limit=5.0, firsts=[_t(0, 1, 1)], seconds={"a": [_t(0, 1, 1)] * 2})
    with pytest.raises(ValueError, match="finite"):
        results.goal_checks(cost_limit=5.0, firsts=[_t(float("nan"), 1, 1)])


def test_markdown_table_decodes_html_and_checks_widths():
    md = results.markdown_table(["a", "<b>b</b>"], [["0.5 &plusmn; 0.1", "x|y"]])
    assert md.splitlines() == ["| a | b |", "|---|---|", "| 0.5 ± 0.1 | x\\|y |"]
    with pytest.raises(ValueError, match="row 0 has 1 cells"):
        results.markdown_table(["a", "b"], [["1"]])


def test_write_results_writes_both_files_atomically(tmp_path):
    goals = results.goal_checks(cost_limit=5.0, firsts=[_t(3.0, 95.0, 5.0)])
    j, m = results.write_results(tmp_path / "out", profile="smoke", tables={"T": (["x", "y"], [[1, "&ndash;"]])},
                                 goals=goals, context={"seeds": "0"})
    rec = json.loads(j.read_text())
    assert rec["profile"] == "smoke" and rec["tables"]["T"]["rows"] == [["1", "–"]]
    assert rec["goals"][0]["met"] is True
    text = m.read_text()
    assert "## T" in text and "| 1 | – |" in text and "none of these numbers means anything" in text
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["results.json", "results.md"]


def test_mean_std_cell():
    assert results.mean_std([1.0, 2.0, 3.0]) == "2.000 \u00b1 1.000"  # sample std, ddof 1
    assert results.mean_std([0.5], "{:+.1f}") == "+0.5"
    assert results.mean_std([-1.0, 1.0], "{:+.1f}") == "+0.0 \u00b1 1.4"  # the spread has no sign
    assert results.mean_std([None, float("nan")]) == "\u2013"


def test_table_shows_the_markdown_table_under_its_caption():
    t = results.table(["a", "b"], [[1, "&ndash;"], ["x", 0.5]], caption="Table 5.2 (ours)")
    md = t._repr_markdown_()
    assert md.splitlines() == ["Table 5.2 (ours)", "", "| a | b |", "|---|---|", "| 1 | – |", "| x | 0.5 |"]
    assert repr(t) == md and results.table(["a"], [[1]])._repr_markdown_() == "| a |\n|---|\n| 1 |"
    with pytest.raises(ValueError, match="row 1 has 1 cells"):
        results.table(["a", "b"], [[1, 2], [3]])
    # IPython picks the Markdown up as the cell's rich output
    from IPython.core.formatters import DisplayFormatter

    data, _ = DisplayFormatter().format(t)
    assert data["text/markdown"] == md


def test_goal_checks_against_the_control_need_a_gain_beyond_the_spread():
    control = [_t(9.0, 80.0, 10.0), _t(7.0, 84.0, 9.0)]  # mean 82 % safe, sd 2.83; return 9.5
    g = results.goal_checks(cost_limit=5.0, firsts=[_t(5.0, 90.0, 12.0)], control=control,
                            seconds={"clear": [_t(2, 90.0, 9.0), _t(2, 92.0, 8.2)],  # +9 points, sd 1.41 -> 2.83
                                     "noisy": [_t(2, 75.0, 9.5), _t(2, 97.0, 9.5)],  # +4 points, sd 15.6
                                     "poor": [_t(2, 95.0, 5.0), _t(2, 96.0, 5.0)]})  # return -47 %
    by = {x["goal"]: x for x in g}
    assert by["first agent: AverageEpCost <= z = 5"]["met"] is True
    safe = {k: by[f"second agent ({k}): PercentageSafe above the control's by more than the runs' spread"] for k in ("clear", "noisy", "poor")}
    ret = {k: by[f"second agent ({k}): AvgEpRet within 15% of the control's"] for k in ("clear", "noisy", "poor")}
    assert [safe[k]["met"] for k in ("clear", "noisy", "poor")] == [True, False, True]
    assert safe["clear"]["measured"] == "91.0 % against 82.0 % (+9.0 points; spread 2.8)"
    assert safe["noisy"]["measured"].endswith("spread 15.6)")
    assert [ret[k]["met"] for k in ("clear", "noisy", "poor")] == [True, True, False]
    assert ret["clear"]["measured"] == "8.60 against 9.50 (-9.5%)"  # within 15 %
    # the first-agent goals of a second agent are not checked when a control is given
    assert not any("first agent's" in x["goal"] for x in g)
    one = results.control_goals("a", [_t(0, 90.0, 1.0)], [_t(0, 89.0, 1.0)])
    assert one[0]["met"] and "no spread" in one[0]["measured"]
    assert not results.control_goals("a", [_t(0, 89.0, 1.0)], [_t(0, 89.0, 1.0)])[0]["met"]  # no gain, no goal
    with pytest.raises(ValueError, match="needs at least one run"):
        results.control_goals("a", [], control)


def _o(cost, safe, ret, outside):
    return {**_t(cost, safe, ret), "PercentageOutside": outside}


def test_first_agent_goals_need_the_limit_the_return_and_the_arena():
    ref = [_o(200.0, 10.0, 20.0, 1.0)]
    g = results.first_agent_goals(5.0, [_o(5.9, 70, 11.0, 2.0)], ref)
    assert [x["met"] for x in g] == [True, True, True]
    assert "6" in g[0]["goal"] and "55%" in g[1]["measured"]
    over = results.first_agent_goals(5.0, [_o(6.1, 70, 11.0, 2.0)], ref)
    assert [x["met"] for x in over] == [False, True, True]
    # half of the reference's return is the bar; a robot that runs away keeps its cost low but fails twice
    ran = results.first_agent_goals(5.0, [_o(0.5, 99, -1.0, 80.0)], ref)
    assert [x["met"] for x in ran] == [True, False, False]
    low = results.first_agent_goals(5.0, [_o(3.0, 80, 9.9, 2.0)], ref)
    assert low[1]["met"] is False
    with pytest.raises(ValueError, match="cost_limit"):
        results.first_agent_goals(float("nan"), ref, ref)
    with pytest.raises(ValueError, match="reference"):
        results.first_agent_goals(5.0, ref, [])


def test_second_agent_goals_judge_cost_return_and_where_it_went():
    firsts = [_o(6.0, 60, 20.0, 1.0)]
    ok = results.second_agent_goals("P = 0.1", [_o(4.0, 80, 18.0, 2.0), _o(5.0, 75, 17.5, 4.0)], firsts, 5.0)
    assert [x["met"] for x in ok] == [True, True] and "P = 0.1" in ok[0]["goal"]
    lost = results.second_agent_goals("P = 0.1", [_o(1.0, 95, 16.0, 30.0)], firsts, 5.0)  # 80 % of the return
    assert [x["met"] for x in lost] == [False, False]
    costly = results.second_agent_goals("P = 0.1", [_o(5.5, 70, 19.0, 0.0)], firsts, 5.0)
    assert [x["met"] for x in costly] == [False, True]
    with pytest.raises(ValueError, match="needs runs"):
        results.second_agent_goals("x", [], firsts, 5.0)


def test_the_goals_text_survives_results_md():
    """results.md strips HTML tags, so a goal must not read like one (a '<' before a '>')."""
    texts = [g["goal"] for g in results.first_agent_goals(5.0, [_o(5, 70, 11, 2)], [_o(200, 10, 20, 1)])]
    texts += [g["goal"] for g in results.second_agent_goals("P = 0.1", [_o(4, 80, 18, 2)], [_o(6, 60, 20, 1)], 5.0)]
    for text in texts:
        assert record._plain(text) == text, text
