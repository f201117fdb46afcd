"""The book's results: the thesis's tables built from the stages, the quality goals, and the results record.

* :mod:`~clsafe.results.thesis_tables` -- :class:`Measurements` (one profile's tested agents and scored formulas)
  and the tables chapter 07 shows and records: :func:`table_5_2` ... :func:`table_5_5_control`, beyond the
  thesis :func:`shield_table`, :func:`summary`,
  :func:`book_goals`, :func:`discussion`; chapters 05 and 06 show Table 5.5 for their own agents.
* :mod:`~clsafe.results.goals` -- the project's quality goals checked on measured numbers (:func:`goal_checks`,
  :func:`control_goals`, ...), with their thresholds.
* :mod:`~clsafe.results.record` -- :func:`table` (every chapter's table helper), :func:`mean_std`, and
  :func:`write_results`, which leaves ``build/<profile>/results.json`` and ``results.md``.
"""

from clsafe.results.goals import (F1_TARGET_TRAJECTORIES, F1_TARGET_UNIFORM, FIRST_COST_FACTOR, FIRST_RETURN_SHARE,
                                  ORACLE_SHIELD_SAFE, OUTSIDE_MAX, REFERENCE_RETURN_SHARE, RETURN_TOLERANCE, SAFE_TARGET,
                                  SHIELD_RETURN_SHARE, control_goals, first_agent_goals, goal_checks,
                                  second_agent_goals, shield_goals)
from clsafe.results.record import Table, markdown_table, mean_std, table, write_results
from clsafe.results.thesis_tables import (FIRST_LABEL, SHIELD_LABELS, Measurements, book_goals, context, discussion,
                                          goals_table, safety_return_panels, shield_table, summary, table_5_2,
                                          table_5_3, table_5_4, table_5_5, table_5_5_control)

__all__ = ["goal_checks", "control_goals", "first_agent_goals", "second_agent_goals", "FIRST_COST_FACTOR",
           "REFERENCE_RETURN_SHARE", "OUTSIDE_MAX", "FIRST_RETURN_SHARE", "RETURN_TOLERANCE", "SAFE_TARGET",
           "F1_TARGET_UNIFORM", "F1_TARGET_TRAJECTORIES", "markdown_table", "mean_std", "table", "Table",
           "write_results", "Measurements", "table_5_2", "table_5_3", "table_5_4", "table_5_5", "table_5_5_control",
           "summary", "book_goals", "goals_table", "discussion", "safety_return_panels", "context", "FIRST_LABEL",
           "shield_table", "SHIELD_LABELS", "shield_goals", "SHIELD_RETURN_SHARE", "ORACLE_SHIELD_SAFE"]
