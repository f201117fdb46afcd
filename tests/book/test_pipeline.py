"""clsafe.pipeline helpers that are not exercised by the chapters alone."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from clsafe.envs import make_layout
from clsafe.pipeline import learner_defaults, outside_is_safe
from clsafe.support import Formula, learn_support_in_subareas


def test_outside_is_safe_keeps_the_formula_inside_and_is_true_outside():
    layout = make_layout("PointGoal1", 0)
    # unsafe where x >= 0 inside the extents' left-bottom quarter only: one part with an area
    f = Formula.cnf(np.array([[1.0, 0.0, 0.0]]), [[0]], area=(-1.5, -1.5, 0.5, 0.0))
    g = outside_is_safe(f, layout.extents)
    pts = np.random.default_rng(0).uniform(-3, 3, (5000, 2))
    inside = layout.contains(pts)
    np.testing.assert_array_equal(f(pts[inside]), g(pts[inside]))
    assert not f(pts[~inside]).any() and g(pts[~inside]).all()
    assert len(g.parts) == len(f.parts) + 4


def test_learner_defaults_change_with_a_default():
    d = learner_defaults(learn_support_in_subareas)
    assert d["learn_support_in_subareas.rule"] == "alg4" and "learn_support_in_subareas.progress" not in d

    def other(X, extents, rule="thesis", progress=True):
        pass

    assert learner_defaults(other) == {"other.rule": "thesis"}


def test_importing_the_pipeline_does_not_import_torch():
    """book.toml's second_agents are checked through the pipeline, so loading the book stays light."""
    code = ("import sys, clsafe.pipeline as p; p.second_agent_variants, p.first_agent, p.trajectories; "
            "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules, 'torch was imported'")
    root = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(root)))


def test_training_shows_its_progress_through_the_bar(tmp_path, monkeypatch):
    """train_agent asks _common.progress_bar for its callback at each run that shows its progress."""
    from clsafe import book, checkpoint, pipeline
    from clsafe.pipeline import _common, agents

    class Stop(Exception):
        pass

    def no_training(ckpt_dir, build, total, callback=None, **kw):
        raise Stop(callback)

    asked = []
    monkeypatch.setattr(checkpoint, "resume_or_start", no_training)
    monkeypatch.setattr(_common, "progress_bar", lambda total, desc: asked.append((total, desc)) or "bar")
    config = pipeline.agent_config(book.profile("smoke"), "PointGoal1", 0)
    try:
        agents.train_agent(config, tmp_path / "out")
    except Stop as stop:
        assert stop.args == ("bar",)
    assert asked == [(config["total_timesteps"], "PPOLagrangian PointGoal1 seed 0")]


def test_a_grid_task_hands_its_stages_a_scratch_store_and_no_training_bars(monkeypatch):
    """The stage's profile names the task's scratch store and no bars; the caller's profile and environment stay."""
    from clsafe import book, config, executors, grid
    from clsafe.pipeline import _common

    seen = []
    monkeypatch.setattr(executors, "_task_setup", lambda seed: {})  # keeps this process's torch threads
    monkeypatch.setitem(grid.STAGE_FUNCTIONS, "probe", lambda prof: seen.append(
        (_common.training_bars(prof), _common.store(prof).root, os.environ.get(config.ARTIFACTS_ENV))))
    prof = book.profile("smoke")
    env_before = os.environ.get(config.ARTIFACTS_ENV)
    out = grid.run_task({"name": "probe", "stage": "probe", "params": {}, "seed": 0, "builds": []}, prof, {})
    assert "error" not in out, out.get("error")
    [(bars, root, env)] = seen
    assert bars is False and env == env_before == os.environ.get(config.ARTIFACTS_ENV)
    assert root.is_relative_to(grid.worker._scratch_root()) and root != config.store(prof).root
    assert _common.training_bars(prof) is True and prof.artifacts is None


def test_training_bar_keeps_the_last_measured_cost_when_no_episode_ended():
    """16 robots finish no episode in epoch 0: the bar says '-' then, and later marks a carried-over cost."""
    from clsafe.pipeline._common import bar_postfix

    nan = float("nan")
    first = [{"Epoch": 0, "AverageEpRet": nan, "AverageEpCost": nan, "Lambda": 0.0}]
    assert bar_postfix(first) == {"ret": "-", "cost": "-", "lam": "0.00"}
    rows = first + [{"Epoch": 1, "AverageEpRet": 3.25, "AverageEpCost": 41.0, "Lambda": 0.5}]
    assert bar_postfix(rows) == {"ret": "3.2", "cost": "41.0", "lam": "0.50"}
    rows.append({"Epoch": 2, "AverageEpRet": nan, "AverageEpCost": nan, "Lambda": 0.75})
    assert bar_postfix(rows) == {"ret": "3.2", "cost": "41.0 (epoch 1)", "lam": "0.75"}


def test_percentage_outside_counts_the_positions_past_the_placement_extents():
    """Where the robot went: positions on the boundary are inside, past it outside (hand-counted)."""
    import pytest

    from clsafe import pipeline

    x0, y0, x1, y1 = make_layout("PointGoal1", 0).extents
    pts = np.array([[x0, y0], [x1, y1], [0.5 * (x0 + x1), 0.5 * (y0 + y1)],  # inside (two on the boundary)
                    [x1 + 0.01, 0.0], [0.0, y0 - 5.0], [x0 - 1.0, y1 + 1.0], [10 * x1, 0.0], [0.0, 0.0]])
    assert pipeline.percentage_outside(pts, "PointGoal1", 0) == pytest.approx(100.0 * 4 / 8)
    assert np.isnan(pipeline.percentage_outside(np.zeros((0, 2)), "PointGoal1", 0))
