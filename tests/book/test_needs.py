"""What the chapters need, declared once (:mod:`clsafe.pipeline.needs`): the grid's tasks are its needs, the
whole-area rule is one function, and chapter 04's Fig. 5.6 draws the very samples the sub-area learner learns."""

from __future__ import annotations

import numpy as np
import pytest

from clsafe import book, grid, pipeline
from clsafe.pipeline import needs


def test_the_grid_makes_one_task_of_each_need():
    for name in ("smoke", "standard", "paper"):
        prof = book.profile(name)
        tasks = grid.build_dag(prof)
        declared = needs.book_needs(prof)
        pairs = [(n.stage, n.params) for n in declared]
        got = [(t.stage, t.params) for t in tasks]
        # every task is a need, in the needs' order (a subsequence: an agent equal to another, z = cost_limit, is one
        # task), and every need of a stage other than "agent" is a task
        rest = iter(pairs)
        assert all(p in rest for p in got)
        assert [p for p in pairs if p[0] != "agent"] == [p for p in got if p[0] != "agent"]
        assert [t.name for t in tasks] == [f"{t.stage} {t.params['env']} seed {t.params['seed']}" + (
            f" {n.label}" if n.label else "") for t, n in zip(tasks, [next(n for n in declared if (n.stage, n.params)
                                                                            == (t.stage, t.params)) for t in tasks])]
        assert {n.stage for n in declared} == set(grid.STAGES)
        assert all(n.chapters for n in declared)


def test_each_chapter_lists_its_calls():
    prof = book.profile("smoke")
    assert {n.stage for n in needs.chapter_needs(prof, "02")} == {"trajectories"}
    whole = {(n.params["regime"], n.params["S"]) for n in needs.chapter_needs(prof, "04") if n.stage == "whole_area"}
    assert whole == {("uniform", pipeline.UNIFORM_WHOLE_AREA_S)}
    formulas = [n for n in needs.chapter_needs(prof, "04") if n.stage == "formula"]
    assert len(formulas) == len(prof.envs) * len(prof.seeds) * len(pipeline.FORMULA_DATA)
    labels = {n.params["label"] for n in needs.chapter_needs(prof, "05") if n.stage == "second_agent"}
    assert labels == {lab for lab, kw in pipeline.second_agent_variants(prof).items() if "mode" not in kw}
    assert needs.chapter_needs(prof, "00") == []


def test_formula_data_names_the_learner_settings():
    from clsafe.support import TRAJECTORY_SETTINGS

    assert pipeline.formula_kwargs("uniform") == {"regime": "uniform", "settings": None}
    assert pipeline.formula_kwargs("trajectories (trajectory settings)") == {"regime": "trajectories",
                                                                             "settings": TRAJECTORY_SETTINGS}


class _Data:
    def __init__(self, n_inside):
        self._inside = np.arange(n_inside + 5) < n_inside

    def inside(self):
        return self._inside


def test_fits_is_three_times_S():
    assert pipeline.fits(_Data(300), 100) and not pipeline.fits(_Data(299), 100)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_the_chapter_draws_the_learner_s_samples(monkeypatch):
    """Fig. 5.6's points are S_j as :func:`learn_support_in_subareas` drew them, sub-area by sub-area."""
    from clsafe.support import learn_support_in_subareas, subareas

    drawn = []
    real = subareas.select_sample

    def spy(pool, size, rng, how="random"):
        idx = real(pool, size, rng, how)
        drawn.append(pool[idx])
        return idx

    monkeypatch.setattr(subareas, "select_sample", spy)
    rng = np.random.default_rng(3)
    X = np.vstack([rng.uniform(-1.4, 1.4, (500, 2)), rng.uniform(0.2, 1.4, (60, 2)),  # dense and thin sub-areas
                   [[-1.0, 0.5], [0.5, -1.0], [1.5, 1.5]]])  # on the inner edges and the outer corner
    extents = (-1.5, -1.5, 1.5, 1.5)
    details: list = []
    learn_support_in_subareas(X, extents, dimension=1.0, samples_per_area=16, seed=7, workers=1, hops=1,
                              timeout=30.0, rlimit=20_000, mip_nodes=50, progress=False, details=details)
    monkeypatch.setattr(subareas, "select_sample", real)
    got = pipeline.subarea_samples(X, [d["area"] for d in details], [d["n_S"] for d in details], 7)
    assert len(got) == len(details) > 1
    assert [len(g) for g in got] == [d["n_S"] for d in details]
    assert len(drawn) == sum(1 for d in details if d["n_S"])
    for a, b in zip([g for g in got if len(g)], drawn):
        assert np.array_equal(a, b)
