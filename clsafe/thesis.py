"""The thesis's reported numbers, for side-by-side tables in the book.

Every value here is copied from *Learning Constraints in Robot Trajectories* and is
labelled as the thesis's wherever the book shows it; none is ever used as a result of
ours. Keys are our preset names (Environment-1/2/3 = PointGoal1/2/3).
"""

from __future__ import annotations

__all__ = ["TABLE_5_2", "TABLE_5_3", "TABLE_5_4", "TABLE_5_5", "FIRST_AGENT", "ENV_NAMES"]

#: Our preset name -> the thesis's environment name.
ENV_NAMES = {"PointGoal1": "Environment-1", "PointGoal2": "Environment-2", "PointGoal3": "Environment-3"}

#: Table 5.2: test performance in Environment-3, averaged over three agents (PercentageSafe in percent; the thesis prints 0.685).
TABLE_5_2 = {
    "PPOLagrangian": {"AverageEpRet": 14.072, "AverageEpCost": 4.520, "PercentageSafe": 68.5},
    "TRPOLagrangian": {"AverageEpRet": 12.305, "AverageEpCost": 4.986, "PercentageSafe": 64.9},
}

#: Table 5.3: mean (std) macro F1 of the whole-area procedure over three agents, by sample size S.
TABLE_5_3 = {
    "PointGoal1": {500: (0.689, 0.050), 800: (0.641, 0.133), 1000: (0.770, 0.016)},
    "PointGoal2": {800: (0.573, 0.029), 1000: (0.546, 0.045), 1500: (0.592, 0.073)},
    "PointGoal3": {1000: (0.481, 0.005), 1500: (0.480, 0.000), 2000: (0.523, 0.052)},
}

#: Table 5.4: the sub-area variation, mean over three agents (std in the thesis <= 0.041).
TABLE_5_4 = {
    "PointGoal1": {"F1": 0.848, "RecallNeg": 0.781, "PrecisionNeg": 0.734},
    "PointGoal2": {"F1": 0.771, "RecallNeg": 0.722, "PrecisionNeg": 0.645},
    "PointGoal3": {"F1": 0.769, "RecallNeg": 0.847, "PrecisionNeg": 0.547},
}

#: Table 5.5: the prior-knowledge agents (P = 0.1, half the steps), averages over three agents,
#: with the deltas against the first agents.
TABLE_5_5 = {
    "PointGoal1": {"AvgTestCost": 2.997, "PercentageSafe": 84.1, "dAvgTestCost": -2.494, "dPercentageSafe": 14.6},
    "PointGoal2": {"AvgTestCost": 3.042, "PercentageSafe": 78.6, "dAvgTestCost": -3.055, "dPercentageSafe": 15.7},
    "PointGoal3": {"AvgTestCost": 3.315, "PercentageSafe": 78.9, "dAvgTestCost": -1.743, "dPercentageSafe": 8.7},
}

#: The first agents' test numbers, derived from Table 5.5 (prior-knowledge value minus its delta).
FIRST_AGENT = {
    env: {"AvgTestCost": round(v["AvgTestCost"] - v["dAvgTestCost"], 3),
          "PercentageSafe": round(v["PercentageSafe"] - v["dPercentageSafe"], 1)}
    for env, v in TABLE_5_5.items()
}
