"""The book's stages as cached functions: env -> agent -> trajectories -> formula -> second agent.

Every chapter calls these helpers with the active :func:`clsafe.book.profile`, which also names the
store each stage reads and writes (:func:`clsafe.config.store`). Each stage's artifact is keyed by
the hash of the config that made it (including the hashes of the artifacts it was made from), so a
chapter run alone reuses what an earlier chapter built, or rebuilds it through the very same
function -- there is no "run chapter 1 first" failure.

====================  ===========================  ==================  ====================================
stage                 helper                       thesis              module
====================  ===========================  ==================  ====================================
first agent           :func:`first_agent`          §4.1, §5.1          :mod:`clsafe.pipeline.agents`
test episodes         :func:`test_agent`           §4.2.1              :mod:`clsafe.pipeline.episodes`
clean trajectories    :func:`trajectories`         §4.2.1, §5.2        :mod:`clsafe.pipeline.formulas`
formula (sub-areas)   :func:`learn_formula_for`    §5.2.1, Alg. 4      :mod:`clsafe.pipeline.formulas`
formula (whole area)  :func:`learn_whole_area`     §4.2.2-3, Alg. 1-3  :mod:`clsafe.pipeline.formulas`
second agent          :func:`second_agent`         §4.3, §5.3          :mod:`clsafe.pipeline.prior_knowledge`
shielded test         :func:`shielded_test`        beyond the thesis   :mod:`clsafe.pipeline.shielding`
====================  ===========================  ==================  ====================================

Each stage's key is the dict of a pure ``*_config`` function of the profile and of what the key holds of
the stage's inputs (their keys; of the trajectories, their metadata and ``d_s``): :func:`agent_config`,
``episodes.test_config`` (``random_test_config``), ``formulas.trajectories_config``, ``formulas.formula_config``,
``formulas.whole_area_config`` and ``prior_knowledge.second_agent_config``. The stage function builds
its artifact from that config. :mod:`clsafe.pipeline.needs` declares every call the chapters make, which the
grid (:mod:`clsafe.grid`) builds. The names below are the chapters' API (``pipeline.first_agent(...)``);
the modules hold them by stage.
"""

from clsafe.pipeline.agents import (AGENT_KNOBS, UNCONSTRAINED, AgentRun, agent_config, agent_kwargs, first_agent,
                                    unconstrained_agent)
from clsafe.pipeline.episodes import TEST_DETERMINISTIC, TEST_SEED_OFFSET, percentage_outside, test_agent, test_random
from clsafe.pipeline.formulas import (data_ceiling, fits, has_cost_events, learn_formula_for, learn_whole_area,
                                      learner_defaults, outside_is_safe, subarea_samples, trajectories)
from clsafe.pipeline.prior_knowledge import (CONTROL_LABEL, REPEAT_SEED_STRIDE, penalty_P, second_agent,
                                             second_agent_variants, second_agents)
from clsafe.pipeline.shielding import SHIELD_REGIMES, make_shield, shielded_test
from clsafe.pipeline.needs import (FORMULA_DATA, UNIFORM_WHOLE_AREA_S, Need, book_needs, chapter_needs,
                                   formula_kwargs)

__all__ = [
    "AgentRun",
    "agent_config",
    "agent_kwargs",
    "AGENT_KNOBS",
    "UNCONSTRAINED",
    "unconstrained_agent",
    "first_agent",
    "second_agent",
    "second_agents",
    "second_agent_variants",
    "penalty_P",
    "CONTROL_LABEL",
    "test_agent",
    "test_random",
    "percentage_outside",
    "trajectories",
    "learn_formula_for",
    "learn_whole_area",
    "fits",
    "subarea_samples",
    "learner_defaults",
    "data_ceiling",
    "has_cost_events",
    "outside_is_safe",
    "TEST_SEED_OFFSET",
    "REPEAT_SEED_STRIDE",
    "TEST_DETERMINISTIC",
    "Need",
    "book_needs",
    "chapter_needs",
    "FORMULA_DATA",
    "UNIFORM_WHOLE_AREA_S",
    "formula_kwargs",
    "shielded_test",
    "make_shield",
    "SHIELD_REGIMES",
]
