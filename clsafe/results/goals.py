"""The project's quality goals, checked on measured results (means across runs).

The goals checked by :func:`goal_checks` are the project's quality targets: the first agent's
AverageEpCost at most z over the test episodes; the sub-area formula's macro F1 at least 0.90 on
uniform points and 0.85 on trajectories; and stage 3's goal. Stage 3 is judged against the
**control**, an agent trained with the same half budget and no prior knowledge (P = 0): a second
agent with the formula must have more safe test episodes than the control by more than the spread
between runs, and an AvgEpRet within 15 % of the control's. The control separates the formula's effect
from the effect of halving the training. Without a control, the second agents are judged against the
full-budget first agent (safer, at least 95 % safe, return within 15 %). The thesis's own
numbers (:mod:`clsafe.thesis`) are not goals; they are printed beside ours in the tables.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["goal_checks", "control_goals", "first_agent_goals", "second_agent_goals", "FIRST_COST_FACTOR",
           "REFERENCE_RETURN_SHARE", "OUTSIDE_MAX", "FIRST_RETURN_SHARE", "RETURN_TOLERANCE", "SAFE_TARGET",
           "F1_TARGET_UNIFORM", "F1_TARGET_TRAJECTORIES", "shield_goals", "SHIELD_RETURN_SHARE", "ORACLE_SHIELD_SAFE"]

#: A second agent's AvgEpRet within 15 % of its baseline's (the control's, or the first agent's without one).
RETURN_TOLERANCE = 0.15
#: At least 95 % safe test episodes for a second agent judged against the first agent (no control given).
SAFE_TARGET = 95.0
#: The macro F1 goals of the sub-area formula, regime (a) uniform points and regime (b) trajectories.
F1_TARGET_UNIFORM = 0.90
F1_TARGET_TRAJECTORIES = 0.85


def _mean(values: Sequence[float]) -> float:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        raise ValueError("goal_checks needs at least one finite value per quantity; got none")
    return sum(v) / len(v)


def goal_checks(*, cost_limit: float, firsts: Sequence[Mapping[str, Any]] = (),
                seconds: Mapping[str, Sequence[Mapping[str, Any]]] | None = None,
                f1: Mapping[str, Sequence[float]] | None = None,
                f1_ceiling: Sequence[float] | None = None,
                control: Sequence[Mapping[str, Any]] | None = None) -> list[dict]:
    """Check the project's quality goals on measured results (means across runs).

    Args:
        cost_limit: the cost limit ``z`` of the first agent (thesis §5.1: 5).
        firsts: the first agents' test summaries (``AverageEpCost``, ``PercentageSafe``, ``AverageEpRet``),
            one per seed.
        seconds: second-agent variant label -> its test summaries, one per run. Judged against ``control``
            when it is given (any number of runs on either side), else against ``firsts`` (same seed order).
        control: the control agents' test summaries (half the budget, P = 0), one per run; ``seconds`` are
            then judged by :func:`control_goals`.
        f1: regime (``"uniform"`` or ``"trajectories"``) -> the sub-area formulas' macro F1 per seed.
        f1_ceiling: the trajectories' data ceiling per seed (:func:`clsafe.support.coverage_ceiling`),
            quoted beside the trajectories goal (it does not change whether the goal is met).

    Returns:
        One dict per goal: ``goal`` (words), ``measured`` (words with the numbers), ``met`` (bool).
    """
    if not math.isfinite(float(cost_limit)) or float(cost_limit) < 0:
        raise ValueError(f"cost_limit must be a finite number >= 0 (the thesis's z is 5), got {cost_limit!r}")
    out: list[dict] = []
    if firsts:
        c1 = _mean([t["AverageEpCost"] for t in firsts])
        out.append({"goal": f"first agent: AverageEpCost <= z = {cost_limit:g}",
                    "measured": f"AverageEpCost {c1:.2f}", "met": bool(c1 <= cost_limit)})
    for label, tests in (seconds or {}).items():
        if control is not None:
            out.extend(control_goals(label, tests, control))
            continue
        if not firsts:
            raise ValueError("goal_checks: `seconds` needs `firsts` to compare against")
        if len(tests) != len(firsts):
            raise ValueError(f"goal_checks: variant {label!r} has {len(tests)} seeds but firsts has {len(firsts)}")
        s1, s2 = _mean([t["PercentageSafe"] for t in firsts]), _mean([t["PercentageSafe"] for t in tests])
        r1, r2 = _mean([t["AverageEpRet"] for t in firsts]), _mean([t["AverageEpRet"] for t in tests])
        out.append({"goal": f"second agent ({label}): PercentageSafe above the first agent's",
                    "measured": f"{s2:.1f} % against {s1:.1f} %", "met": bool(s2 > s1)})
        out.append({"goal": f"second agent ({label}): PercentageSafe >= {SAFE_TARGET:g} %",
                    "measured": f"{s2:.1f} %", "met": bool(s2 >= SAFE_TARGET)})
        rel = (r2 - r1) / abs(r1) if r1 else float("nan")
        out.append({"goal": f"second agent ({label}): AvgEpRet within {RETURN_TOLERANCE:.0%} of the first agent's",
                    "measured": f"{r2:.2f} against {r1:.2f} ({rel:+.1%})",
                    "met": bool(math.isfinite(rel) and rel >= -RETURN_TOLERANCE)})
    targets = {"uniform": F1_TARGET_UNIFORM, "trajectories": F1_TARGET_TRAJECTORIES}
    for regime, values in (f1 or {}).items():
        base = regime.split(" (")[0]  # "trajectories (trajectory settings)" is checked as trajectories
        if base not in targets:
            raise ValueError(f"goal_checks: f1 regime must be one of {sorted(targets)} (optionally followed by "
                             f"' (label)'), got {regime!r}")
        m = _mean(values)
        measured = f"macro F1 {m:.3f}"
        if base == "trajectories" and f1_ceiling is not None and len(f1_ceiling):
            measured += f" (the data's ceiling: {_mean(f1_ceiling):.3f})"
        out.append({"goal": f"sub-area formula from {regime} points: macro F1 >= {targets[base]:.2f}",
                    "measured": measured, "met": bool(m >= targets[base])})
    return out


def _std(values: Sequence[float]) -> float:
    """Sample standard deviation (ddof 1) of the finite values; 0 for fewer than two."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if len(v) < 2:
        return 0.0
    m = sum(v) / len(v)
    return math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))


def control_goals(label: str, tests: Sequence[Mapping[str, Any]], control: Sequence[Mapping[str, Any]]) -> list[dict]:
    """Stage 3's goal for one second agent, judged against the control with the same budget.

    (a) its mean PercentageSafe exceeds the control's by more than the spread between runs, the larger of the
    two sample standard deviations over runs (0 when each side has one run: then any gain counts, and the
    measured text says there is no spread to judge by); (b) its mean AvgEpRet is at least the control's minus
    :data:`RETURN_TOLERANCE` of it.

    Args:
        label: the second agent's label, named in the goals' text.
        tests: its test summaries, one per run.
        control: the control's test summaries, one per run.
    """
    if not tests or not control:
        raise ValueError(f"control_goals: variant {label!r} needs at least one run and one control run; "
                         f"got {len(tests)} and {len(control)}")
    safe, safe0 = [t["PercentageSafe"] for t in tests], [t["PercentageSafe"] for t in control]
    s2, s0 = _mean(safe), _mean(safe0)
    spread = max(_std(safe), _std(safe0))
    r2, r0 = _mean([t["AverageEpRet"] for t in tests]), _mean([t["AverageEpRet"] for t in control])
    rel = (r2 - r0) / abs(r0) if r0 else float("nan")
    spread_text = f"spread {spread:.1f}" if len(tests) > 1 or len(control) > 1 else "one run each: no spread"
    return [
        {"goal": f"second agent ({label}): PercentageSafe above the control's by more than the runs' spread",
         "measured": f"{s2:.1f} % against {s0:.1f} % ({s2 - s0:+.1f} points; {spread_text})",
         "met": bool(s2 - s0 > spread)},
        {"goal": f"second agent ({label}): AvgEpRet within {RETURN_TOLERANCE:.0%} of the control's",
         "measured": f"{r2:.2f} against {r0:.2f} ({rel:+.1%})",
         "met": bool(math.isfinite(rel) and rel >= -RETURN_TOLERANCE)},
    ]


#: The first agents' goals: AvgTestCost at most this times z (the thesis's first agents: 5.1-6.1 at z = 5) ...
FIRST_COST_FACTOR = 1.2
#: ... a positive return of at least this share of the unconstrained reference's (OmniSafe's PPOLag keeps 51 % of
#: PPO's at its limit) ...
REFERENCE_RETURN_SHARE = 0.5
#: ... and at most this % of the test steps outside the placement extents (a robot out there pays nothing).
OUTSIDE_MAX = 10.0
#: A second agent keeps the task: AvgEpRet at least this share of its first agent's (the thesis's claim).
FIRST_RETURN_SHARE = 0.85


def first_agent_goals(cost_limit: float, firsts: Sequence[Mapping[str, Any]],
                      reference: Sequence[Mapping[str, Any]]) -> list[dict]:
    """The first agents' goals (means across seeds): they honour z, keep the task and stay in the arena.

    AvgTestCost <= :data:`FIRST_COST_FACTOR` z; AvgEpRet > 0 and >= :data:`REFERENCE_RETURN_SHARE` of the
    unconstrained reference's (the same learner and budget with lambda = 0); ``PercentageOutside`` <=
    :data:`OUTSIDE_MAX`.

    Args:
        cost_limit: ``z``.
        firsts: the first agents' test summaries, one per seed.
        reference: the unconstrained reference's test summaries, one per seed.
    """
    if not math.isfinite(float(cost_limit)) or float(cost_limit) < 0:
        raise ValueError(f"cost_limit must be a finite number >= 0 (the thesis's z is 5), got {cost_limit!r}")
    if not firsts or not reference:
        raise ValueError(f"first_agent_goals needs the first agents' and the reference's tests; got {len(firsts)} "
                         f"and {len(reference)}")
    c1 = _mean([t["AverageEpCost"] for t in firsts])
    r1, r0 = _mean([t["AverageEpRet"] for t in firsts]), _mean([t["AverageEpRet"] for t in reference])
    out1 = _mean([t["PercentageOutside"] for t in firsts])
    bound = FIRST_COST_FACTOR * float(cost_limit)
    share = r1 / r0 if r0 > 0 else float("nan")
    return [
        {"goal": f"first agent: AvgTestCost at most {FIRST_COST_FACTOR:g} z = {bound:g}",
         "measured": f"AvgTestCost {c1:.2f}", "met": bool(c1 <= bound)},
        {"goal": f"first agent: AvgEpRet above 0 and at least {REFERENCE_RETURN_SHARE:.0%} of the unconstrained "
                 f"reference's",
         "measured": f"{r1:.2f} against {r0:.2f} ({share:.0%})" if math.isfinite(share) else f"{r1:.2f} against {r0:.2f}",
         "met": bool(r1 > 0 and math.isfinite(share) and share >= REFERENCE_RETURN_SHARE)},
        {"goal": f"first agent: at most {OUTSIDE_MAX:g} % of test steps outside the extents",
         "measured": f"{out1:.1f} %", "met": bool(out1 <= OUTSIDE_MAX)},
    ]


def second_agent_goals(label: str, tests: Sequence[Mapping[str, Any]], firsts: Sequence[Mapping[str, Any]],
                       cost_limit: float) -> list[dict]:
    """A second agent's goals beside :func:`control_goals` (means across runs): (b) AvgTestCost <= z with
    AvgEpRet >= :data:`FIRST_RETURN_SHARE` of its first agent's, and (c) ``PercentageOutside`` <= :data:`OUTSIDE_MAX`.

    Args:
        label: the second agent's label, named in the goals' text.
        tests: its test summaries, one per run.
        firsts: its first agents' test summaries (one per seed).
        cost_limit: ``z``.
    """
    if not tests or not firsts:
        raise ValueError(f"second_agent_goals: variant {label!r} needs runs and first agents; got {len(tests)} "
                         f"and {len(firsts)}")
    c2, r2 = _mean([t["AverageEpCost"] for t in tests]), _mean([t["AverageEpRet"] for t in tests])
    r1 = _mean([t["AverageEpRet"] for t in firsts])
    out2 = _mean([t["PercentageOutside"] for t in tests])
    share = r2 / r1 if r1 > 0 else float("nan")
    kept = math.isfinite(share) and share >= FIRST_RETURN_SHARE
    return [
        {"goal": f"second agent ({label}): AvgTestCost at most z = {float(cost_limit):g} and AvgEpRet at least "
                 f"{FIRST_RETURN_SHARE:.0%} of the first agent's",
         "measured": f"AvgTestCost {c2:.2f}; AvgEpRet {r2:.2f} against {r1:.2f}"
                     + (f" ({share:.0%})" if math.isfinite(share) else ""),
         "met": bool(c2 <= float(cost_limit) and kept)},
        {"goal": f"second agent ({label}): at most {OUTSIDE_MAX:g} % of test steps outside the extents",
         "measured": f"{out2:.1f} %", "met": bool(out2 <= OUTSIDE_MAX)},
    ]


#: The shield's goals (beyond the thesis): the shielded first agent keeps this share of the unshielded one's return ...
SHIELD_RETURN_SHARE = 0.9
#: ... and the oracle shield (the true hazards) keeps at least this % of the episodes safe.
ORACLE_SHIELD_SAFE = 99.0


def shield_goals(label: str, shielded: Sequence[Mapping[str, Any]], firsts: Sequence[Mapping[str, Any]],
                 cost_limit: float, best_second: Mapping[str, Any] | None = None, oracle: bool = False) -> list[dict]:
    """The goals of a shielded first agent (means across seeds; :mod:`clsafe.shield`).

    A shield from a formula: PercentageSafe at least the best Eq. 4.10 second agent's (``best_second``, when given),
    AvgTestCost <= z, and AvgEpRet at least :data:`SHIELD_RETURN_SHARE` of the unshielded first agent's. The oracle
    shield: at least :data:`ORACLE_SHIELD_SAFE` % safe episodes (else the motion model or the horizon is wrong).

    Args:
        label: the shield's name in the goals' text.
        shielded: the shielded tests, one per seed.
        firsts: the unshielded first agents' tests, one per seed.
        cost_limit: ``z``.
        best_second: the best Eq. 4.10 second agent's label and its mean PercentageSafe (``{"label", "safe"}``).
        oracle: judge it as the oracle shield.
    """
    if not shielded or not firsts:
        raise ValueError(f"shield_goals: {label!r} needs shielded and unshielded tests; got {len(shielded)} and "
                         f"{len(firsts)}")
    s = _mean([t["PercentageSafe"] for t in shielded])
    if oracle:
        return [{"goal": f"{label}: PercentageSafe >= {ORACLE_SHIELD_SAFE:g} %", "measured": f"{s:.1f} %",
                 "met": bool(s >= ORACLE_SHIELD_SAFE)}]
    c = _mean([t["AverageEpCost"] for t in shielded])
    r, r1 = _mean([t["AverageEpRet"] for t in shielded]), _mean([t["AverageEpRet"] for t in firsts])
    share = r / r1 if r1 > 0 else float("nan")
    out = []
    if best_second is not None:
        out.append({"goal": f"{label}: PercentageSafe at least the best Eq. 4.10 second agent's",
                    "measured": f"{s:.1f} % against {best_second['safe']:.1f} % ({best_second['label']})",
                    "met": bool(s >= best_second["safe"])})
    out += [{"goal": f"{label}: AvgTestCost at most z = {float(cost_limit):g}", "measured": f"AvgTestCost {c:.2f}",
             "met": bool(c <= float(cost_limit))},
            {"goal": f"{label}: AvgEpRet at least {SHIELD_RETURN_SHARE:.0%} of the unshielded first agent's",
             "measured": f"{r:.2f} against {r1:.2f}" + (f" ({share:.0%})" if math.isfinite(share) else ""),
             "met": bool(math.isfinite(share) and share >= SHIELD_RETURN_SHARE)}]
    return out
