"""clsafe.viz.plots and clsafe.viz.style: every helper on a real Layout and a real Formula."""

from __future__ import annotations

import os
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from clsafe.envs.layout import Layout  # noqa: E402
from clsafe.penalty.neighbourhood import neighbourhood  # noqa: E402
from clsafe.support.formula import Formula  # noqa: E402
from clsafe.viz import plots  # noqa: E402
from clsafe.viz.style import COLORS, RC, viz_style  # noqa: E402

LAYOUT = Layout(np.array([[0.5, 0.5], [-1.0, 1.0], [1.2, -1.0]]), 0.4, (-2.0, -2.0, 2.0, 2.0))
# unsafe exactly on the box [0, 1] x [0, 1]: one clause of four literals (x <= 0 OR x >= 1 OR y <= 0 OR y >= 1)
BOX = Formula.cnf([[1, 0, 0], [-1, 0, -1], [0, 1, 0], [0, -1, -1]], [(0, 1, 2, 3)])


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _gid(fig, gid):
    """All artists with this gid, over every axes of the figure."""
    out = []
    for ax in fig.axes:
        for a in [*ax.patches, *ax.collections, *ax.lines, *ax.texts, *ax.images]:
            if a.get_gid() == gid:
                out.append(a)
    return out


def test_import_is_light():
    code = ("import sys, clsafe.viz; "
            "bad = [m for m in ('matplotlib', 'meshcat', 'torch', 'mujoco') if m in sys.modules]; "
            "assert not bad, bad; print(clsafe.viz.plot_layout.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "clsafe.viz.plots"


def test_unknown_attribute_raises():
    import clsafe.viz

    with pytest.raises(AttributeError, match="no attribute"):
        clsafe.viz.plot_everything  # noqa: B018


def test_style_context_applies_and_restores():
    before = matplotlib.rcParams["axes.titlesize"]
    with viz_style():
        assert matplotlib.rcParams["axes.titlesize"] == RC["axes.titlesize"]
        assert matplotlib.rcParams["axes.spines.top"] is False
    assert matplotlib.rcParams["axes.titlesize"] == before


def test_plot_layout_draws_every_hazard_extents_goal_robot():
    fig = plots.plot_layout(LAYOUT, goal=(1.5, 1.5), robot=(0.0, -1.5), title="env")
    assert isinstance(fig, matplotlib.figure.Figure)
    hazards = _gid(fig, "hazard")
    assert len(hazards) == 3
    centres = sorted(tuple(np.round(h.center, 6)) for h in hazards)
    assert centres == sorted(tuple(c) for c in LAYOUT.hazards.tolist())
    assert all(h.radius == pytest.approx(0.4) for h in hazards)
    assert len(_gid(fig, "extents")) == 1 and len(_gid(fig, "goal")) == 1 and len(_gid(fig, "robot")) == 1
    ax = fig.axes[0]
    assert ax.get_title() == "env"
    x0, x1 = ax.get_xlim()
    assert x0 < -2 and x1 > 2  # the extents are in view


def test_plot_layout_on_given_axes_returns_its_figure():
    fig, (a, b) = plt.subplots(1, 2)
    assert plots.plot_layout(LAYOUT, ax=b) is fig
    assert len(_gid(fig, "hazard")) == 3 and not a.patches


def test_plot_layouts_side_by_side():
    other = Layout(np.array([[0.0, 0.0]]), 0.6, (-1.5, -1.5, 1.5, 1.5))
    fig = plots.plot_layouts([LAYOUT, other], ["Environment-1", "Environment-2"])
    assert [ax.get_title() for ax in fig.axes] == ["Environment-1", "Environment-2"]
    assert [len([p for p in ax.patches if p.get_gid() == "hazard"]) for ax in fig.axes] == [3, 1]
    with pytest.raises(ValueError, match="titles"):
        plots.plot_layouts([LAYOUT], ["a", "b"])
    with pytest.raises(ValueError, match="empty"):
        plots.plot_layouts([])


def test_plot_samples_one_panel_per_size_with_that_many_points():
    pts = LAYOUT.sample_safe(400, 0)
    fig = plots.plot_samples(LAYOUT, pts, sizes=[50, 100, 400], seed=1)
    assert [ax.get_title() for ax in fig.axes] == ["S = 50", "S = 100", "S = 400"]
    counts = [len(c.get_offsets()) for c in _gid(fig, "samples")]
    assert counts == [50, 100, 400]
    # subsets are drawn from the data itself
    shown = np.asarray(_gid(fig, "samples")[0].get_offsets())
    assert all(np.any(np.all(np.isclose(pts, s), axis=1)) for s in shown)
    with pytest.raises(ValueError, match="sizes"):
        plots.plot_samples(LAYOUT, pts, sizes=[500])


def test_plot_samples_deterministic_and_dataset_like():
    pts = LAYOUT.sample_safe(300, 0)
    a = np.asarray(_gid(plots.plot_samples(LAYOUT, pts, sizes=[40], seed=3), "samples")[0].get_offsets())
    b = np.asarray(_gid(plots.plot_samples(LAYOUT, pts, sizes=[40], seed=3), "samples")[0].get_offsets())
    np.testing.assert_array_equal(a, b)

    from clsafe.trajectories import TrajectoryDataset

    pos = LAYOUT.sample_safe(600, 5)
    ds = TrajectoryDataset(pos, np.repeat(np.arange(6), 100), np.tile(np.arange(1, 101), 6),
                           {"extents": list(LAYOUT.extents), "record_every": 1})
    fig = plots.plot_samples(LAYOUT, ds, sizes=[30, 60], seed=2)
    assert [len(c.get_offsets()) for c in _gid(fig, "samples")] == [30, 60]
    X, _ = ds.sample(60, seed=2)  # the panel shows the training set X of (X, V)
    np.testing.assert_allclose(np.asarray(_gid(fig, "samples")[1].get_offsets()), X)
    with pytest.raises(ValueError, match="sizes is required"):
        plots.plot_samples(LAYOUT, ds)


def test_error_areas_match_geometry():
    # box [0,1]^2 learned unsafe; hazard at (0.5, 0.5) r=0.4 lies inside it
    e = plots.error_areas(BOX, LAYOUT, resolution=400)
    assert e["area"] == pytest.approx(16.0)
    assert e["learned_unsafe"] == pytest.approx(1.0, abs=0.03)
    assert e["true_unsafe"] == pytest.approx(3 * np.pi * 0.16, abs=0.03)
    # false negatives: box minus its disk; false positives: the two disks outside the box
    assert e["false_negative"] == pytest.approx(1.0 - np.pi * 0.16, abs=0.03)
    assert e["false_positive"] == pytest.approx(2 * np.pi * 0.16, abs=0.03)
    perfect = plots.error_areas(LAYOUT.is_safe, LAYOUT, resolution=200)
    assert perfect["false_positive"] == 0.0 and perfect["false_negative"] == 0.0


def test_plot_formula_fills_unsafe_and_hatches_errors():
    fig = plots.plot_formula(BOX, LAYOUT, points=LAYOUT.sample_safe(80, 0), title="chi-hat")
    assert len(_gid(fig, "hazard")) == 3
    assert all(not h.get_fill() for h in _gid(fig, "hazard"))  # outlines over the learned region
    (unsafe,) = _gid(fig, "unsafe")
    (fn,) = _gid(fig, "false_negative")
    (fp,) = _gid(fig, "false_positive")
    assert fn.hatches and fn.hatches[0] and fp.hatches and fp.hatches[0]
    # the unsafe fill covers the box: its path extents are [0, 1]^2 up to one grid cell
    verts = np.vstack([p.vertices for p in unsafe.get_paths() if len(p.vertices)])
    cell = 4.0 / 299
    assert verts[:, 0].min() == pytest.approx(0.0, abs=cell) and verts[:, 0].max() == pytest.approx(1.0, abs=cell)
    assert len(_gid(fig, "samples")[0].get_offsets()) == 80
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(l.startswith("false negative") for l in labels) and any(l.startswith("false positive") for l in labels)


def test_plot_formula_perfect_formula_has_no_error_areas():
    fig = plots.plot_formula(LAYOUT.is_safe, LAYOUT, resolution=120)
    assert _gid(fig, "unsafe") and not _gid(fig, "false_negative") and not _gid(fig, "false_positive")


def test_plot_formula_rejects_bad_formula():
    with pytest.raises(TypeError, match="callable"):
        plots.plot_formula("x > 0", LAYOUT)
    with pytest.raises(ValueError, match="bool array"):
        plots.plot_formula(lambda p: np.ones((len(p), 2), bool), LAYOUT)
    with pytest.raises(TypeError, match="Layout"):
        plots.plot_formula(BOX, {"hazards": []})
    with pytest.raises(ValueError, match="resolution"):
        plots.plot_formula(BOX, LAYOUT, resolution=1)


def test_plot_validation_boxes_one_box_per_point_of_size_2theta():
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [-1.0, 0.5]])
    neg = np.array([[1.5, -1.5], [0.2, 0.9]])
    fig = plots.plot_validation_boxes(pts, (0.1, 0.2), negatives=neg, layout=LAYOUT)
    (boxes,) = _gid(fig, "boxes")
    paths = boxes.get_paths()
    assert len(paths) == 3
    for path, (x, y) in zip(paths, pts):
        bb = path.get_extents()
        assert (bb.x0, bb.y0, bb.x1, bb.y1) == pytest.approx((x - 0.1, y - 0.2, x + 0.1, y + 0.2))
    assert len(_gid(fig, "negatives")[0].get_offsets()) == 2
    with pytest.raises(ValueError, match="theta"):
        plots.plot_validation_boxes(pts, -0.1)
    with pytest.raises(ValueError, match="theta"):
        plots.plot_validation_boxes(pts, (0.1, 0.2, 0.3))


def _table(n, cost0=20.0, ret_slope=1.0, with_steps=True):
    rows = []
    for i in range(n):
        r = {"epoch": i, "AverageEpRet": ret_slope * i, "AverageEpCost": cost0 / (i + 1), "CostRate": 0.01}
        if with_steps:
            r["total_timesteps"] = (i + 1) * 1000
        rows.append(r)
    return rows


def test_training_curves_two_series_and_limit_line():
    fig = plots.plot_training_curves([_table(10), _table(10, 10.0, 2.0)], ["first agent", "second agent"],
                                     cost_limit=5.0)
    cost_ax, ret_ax = fig.axes
    assert cost_ax.get_title() == "AverageEpCost" and ret_ax.get_title() == "AverageEpRet"
    curves = [l for l in cost_ax.lines if str(l.get_gid()).startswith("curve:")]
    assert len(curves) == 2
    np.testing.assert_allclose(curves[0].get_xdata(), np.arange(1, 11) * 1000)  # total_timesteps preferred
    np.testing.assert_allclose(curves[1].get_ydata(), 10.0 / np.arange(1, 11))
    limit = [l for l in cost_ax.lines if l.get_gid() == "cost_limit"]
    assert len(limit) == 1 and set(limit[0].get_ydata()) == {5.0}
    assert not [l for l in ret_ax.lines if l.get_gid() == "cost_limit"]  # no limit on the reward panel
    assert cost_ax.get_xlabel() == "total_timesteps"
    assert [t.get_text() for t in cost_ax.get_legend().get_texts()][:2] == ["first agent", "second agent"]


def test_training_curves_with_many_series_share_one_legend_below():
    names = [f"variant {i}" for i in range(plots.SHARED_LEGEND_ABOVE + 2)]
    fig = plots.plot_training_curves([_table(8, 1.0 + i) for i in range(len(names))], names, cost_limit=5.0)
    assert all(a.get_legend() is None for a in fig.axes)  # no legend over the curves
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == names + ["limit z = 5"]  # each label once
    few = plots.plot_training_curves([_table(8), _table(8, 2.0)], ["a", "b"])
    assert not few.legends and few.axes[0].get_legend() is not None


def test_training_curves_tolerate_missing_keys_and_values():
    t = _table(6, with_steps=False)
    del t[2]["AverageEpCost"]
    t[3]["AverageEpCost"] = None
    fig = plots.plot_training_curves(t, keys=("AverageEpCost", "lambda"))
    cost_ax, lam_ax = fig.axes
    (curve,) = [l for l in cost_ax.lines if str(l.get_gid()).startswith("curve:")]
    np.testing.assert_allclose(curve.get_xdata(), [0, 1, 4, 5])  # falls back to "epoch", skips gaps
    assert [x.get_text() for x in lam_ax.texts] == ["no data for lambda"]


def test_training_curves_aggregate_runs_mean_and_band():
    runs = [_table(5, cost0=c) for c in (10.0, 20.0, 30.0)]
    fig = plots.plot_training_curves([runs], ["PPO-L (3 seeds)"], keys=("AverageEpCost",))
    ax = fig.axes[0]
    (curve,) = [l for l in ax.lines if str(l.get_gid()).startswith("curve:")]
    np.testing.assert_allclose(curve.get_ydata(), 20.0 / np.arange(1, 6))
    assert len(ax.collections) == 1  # the min-max band


def test_training_curves_bad_input():
    with pytest.raises(ValueError, match="labels"):
        plots.plot_training_curves([_table(3), _table(3)], ["only one"])
    with pytest.raises(TypeError, match="per-epoch dicts"):
        plots.plot_training_curves([_table(3), 5])
    with pytest.raises(TypeError, match="dict"):
        plots.plot_training_curves({"a": _table(3)})
    with pytest.raises(ValueError, match="one axes per key"):
        _, ax = plt.subplots()
        plots.plot_training_curves(_table(3), ax=ax)


def test_plot_neighbourhood_colours_the_32_points_by_the_formula():
    robot, d_s = np.array([0.1, 0.5]), 0.1
    fig = plots.plot_neighbourhood(LAYOUT, BOX, robot, d_s)
    (safe,) = _gid(fig, "neighbours_safe")
    (unsafe,) = _gid(fig, "neighbours_unsafe")
    s, u = np.asarray(safe.get_offsets()), np.asarray(unsafe.get_offsets())
    assert len(s) + len(u) == 32
    expected = neighbourhood(robot, d_s)
    np.testing.assert_allclose(np.sort(np.vstack([s, u]), axis=0), np.sort(expected, axis=0))
    assert BOX(s).all() and not BOX(u).any()
    assert len(u) == int((~BOX(expected)).sum()) and f"{len(u)} of 32" in fig.axes[0].get_title()
    assert len(_gid(fig, "ring")) == 2 and len(_gid(fig, "robot")) == 1


def test_plot_neighbourhood_ground_truth_and_bad_d_s():
    fig = plots.plot_neighbourhood(LAYOUT, None, (0.5, 0.1), 0.1, zoom=None)
    u = np.asarray(_gid(fig, "neighbours_unsafe")[0].get_offsets())
    assert len(u) and not LAYOUT.is_safe(u).any()
    with pytest.raises(ValueError, match="d_s"):
        plots.plot_neighbourhood(LAYOUT, BOX, (0, 0), -1.0)


def test_save_figure_writes_png_atomically(tmp_path):
    fig = plots.plot_layout(LAYOUT)
    saved = plots.save_figure(fig, "fig4_1_layout", directory=tmp_path)
    path = tmp_path / "fig4_1_layout.png"
    assert os.fspath(saved) == os.fspath(path)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert saved._repr_png_() == data  # shows inline in a notebook
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig4_1_layout.png"]  # no temp file left
    assert not plt.fignum_exists(fig.number)  # closed, so an inline backend does not show it twice
    # rewriting replaces the file in place
    plots.save_figure(plots.plot_layout(LAYOUT, goal=(1, 1)), "fig4_1_layout.png", directory=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig4_1_layout.png"]


def test_save_figure_writes_into_the_books_folder_the_chapter_passes(tmp_path, monkeypatch):
    """The chapters pass book.figures_dir(); save_figure itself names no folder (viz imports no book)."""
    from clsafe import book

    monkeypatch.setenv(book.BUILD_ENV, str(tmp_path / "build"))
    saved = plots.save_figure(plots.plot_layout(LAYOUT), "layout", directory=book.figures_dir())
    assert os.fspath(saved) == os.fspath(book.figures_dir() / "layout.png")
    assert (tmp_path / "build" / "figures" / "layout.png").stat().st_size > 0
    with pytest.raises(TypeError, match="directory"):
        plots.save_figure(plots.plot_layout(LAYOUT), "layout")


def test_save_figure_rejects_bad_names(tmp_path):
    fig = plots.plot_layout(LAYOUT)
    for bad in ("", "../up", "a/b", "sp ace", None):
        with pytest.raises(ValueError, match="name"):
            plots.save_figure(fig, bad, directory=tmp_path)
    assert not list(tmp_path.iterdir())


def test_show_figure_embeds_png():
    img = plots.show_figure(plots.plot_layout(LAYOUT))
    assert img.data[:4] == b"\x89PNG" and img.format == "png"


def test_colours_are_the_documented_code():
    assert COLORS["false_negative"] == COLORS["unsafe"]  # red hatch, Fig. 4.4
    assert COLORS["false_positive"] != COLORS["false_negative"]


def test_every_exported_name_resolves():
    import clsafe.viz

    for name in clsafe.viz.__all__:
        assert getattr(clsafe.viz, name) is not None, name


def test_plot_safety_return_puts_every_run_on_its_panel():
    t = lambda s, r: {"PercentageSafe": s, "AverageEpRet": r}  # noqa: E731
    panels = {"Env-1": {"first agent": [t(90, 10.0)], "P = 0.1": [t(95, 8.0), t(97, 7.0)], "control": [t(80, 9.0), t(84, 11.0)]},
              "Env-2": {"first agent": [t(60, 5.0)], "P = 0.1": [t(70, 4.0)], "control": [t(65, 4.5), t(55, 5.5)]}}
    fig = plots.plot_safety_return(panels, baseline="control", tolerance=0.15, stars=["first agent"])
    axes = [a for a in fig.axes if a.get_visible()]
    assert [a.get_title() for a in axes] == ["Env-1", "Env-2"]
    for ax, groups in zip(axes, panels.values()):
        runs = [c for c in ax.collections if c.get_gid() == "runs"]
        got = np.concatenate([c.get_offsets() for c in runs])
        want = np.array([[r["PercentageSafe"], r["AverageEpRet"]] for g in groups.values() for r in g])
        np.testing.assert_allclose(got, want)
        means = [c.get_offsets()[0].tolist() for c in ax.collections if c.get_gid() == "mean"]
        assert means == [np.mean([[r["PercentageSafe"], r["AverageEpRet"]] for r in g], axis=0).tolist()
                         for g in groups.values() if len(g) > 1]  # a ring at the mean of every group of several runs
        (v,) = [ln for ln in ax.lines if ln.get_gid() == "baseline_safe"]
        (h,) = [ln for ln in ax.lines if ln.get_gid() == "baseline_return"]
        base = np.mean([[r["PercentageSafe"], r["AverageEpRet"]] for r in groups["control"]], axis=0)
        assert v.get_xdata()[0] == pytest.approx(base[0]) and h.get_ydata()[0] == pytest.approx(base[1] * 0.85)
    stars = [c for c in axes[0].collections if c.get_gid() == "runs" and c.get_label() == "first agent"]
    assert len(stars) == 1 and stars[0].get_sizes()[0] > [c for c in axes[0].collections if c.get_label() == "control"][0].get_sizes()[0]
    assert sorted(t.get_text() for t in fig.legends[0].get_texts()) == ["P = 0.1", "control", "first agent"]
    with pytest.raises(ValueError, match="baseline 'nobody' is not a group of panel 'Env-1'"):
        plots.plot_safety_return(panels, baseline="nobody")
    with pytest.raises(ValueError, match="panels is empty"):
        plots.plot_safety_return({})


def test_plot_shielded_path_draws_each_path_and_marks_the_interventions(tmp_path):
    t = np.linspace(0, 1, 50)
    plain = {"xy": np.c_[t, t], "intervened": None, "cost": np.r_[np.zeros(40), np.ones(10)]}
    flags = np.zeros(50, dtype=bool)
    flags[[3, 7, 20]] = True
    shielded = {"xy": np.c_[t, -t], "intervened": flags, "cost": np.zeros(50)}
    fig = plots.plot_shielded_path(LAYOUT, BOX, {"no shield": plain, "shield": shielded}, title="one episode")
    (line0,) = _gid(fig, "path_0")
    np.testing.assert_allclose(np.c_[line0.get_xdata(), line0.get_ydata()], plain["xy"])
    (marks,) = _gid(fig, "interventions_1")
    np.testing.assert_allclose(marks.get_offsets(), shielded["xy"][flags])
    assert not _gid(fig, "interventions_0") and _gid(fig, "unsafe") and len(_gid(fig, "hazard")) == 3
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "no shield, cost 10.0" in labels and "shield intervened (3 steps)" in labels
    assert plots.save_figure(fig, "shielded", directory=tmp_path).path.exists()
    with pytest.raises(ValueError, match=r"paths\['shield'\]\['intervened'\] must be a \(50,\) bool array"):
        plots.plot_shielded_path(LAYOUT, None, {"shield": {**shielded, "intervened": flags[:10]}})
