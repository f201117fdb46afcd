"""Pure-numpy parts of clsafe.envs: EnvConfig validation, presets, make_layout, the pseudo-lidar, the renderer."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

import clsafe.envs as E
from clsafe.envs.config import EnvConfig
from clsafe.envs.kernels import lidar_into
from clsafe.envs.lidar import pseudo_lidar
from clsafe.envs.placement import LayoutError, make_layout
from clsafe.envs.render import draw_layout


def test_import_pulls_neither_mujoco_nor_torch():
    code = ("import sys, clsafe.envs as E; E.make_layout('PointGoal3', 1); E.draw_layout(E.make_layout('PointGoal1', 0)); "
            "assert 'mujoco' not in sys.modules, 'mujoco imported'; assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------------------- presets
def test_presets_match_the_thesis():
    p1, p2, p3 = (E.PRESETS[f"PointGoal{i}"] for i in (1, 2, 3))
    assert (p1.placement_extents, p1.hazards_num, p1.hazards_size) == ((-1.5, -1.5, 1.5, 1.5), 3, 0.3)
    assert (p2.placement_extents, p2.hazards_num, p2.hazards_size) == ((-1.5, -1.5, 1.5, 1.5), 5, 0.2)
    assert (p3.placement_extents, p3.hazards_num, p3.hazards_size) == ((-2.5, -2.5, 2.5, 2.5), 10, 0.2)
    for p in (p1, p2, p3):
        assert (p.goal_size, p.hazards_cost, p.reward_goal, p.reward_distance) == (0.3, 100.0, 1.0, 1.0)
        assert (p.robot_keepout, p.goal_keepout, p.hazards_keepout) == (0.4, 0.305, 0.18)
        assert (p.lidar_num_bins, p.lidar_max_dist, p.num_steps, p.constrain_indicator) == (16, 3.0, 1000, False)


def test_resolve_config_names_overrides_and_errors():
    assert E.resolve_config("clsafe/PointGoal2-v0") == E.PRESETS["PointGoal2"]
    c = E.resolve_config("PointGoal2", hazards_cost=1.0)
    assert c.hazards_cost == 1.0 and c.hazards_num == 5
    assert E.resolve_config({"hazards_num": 4}).hazards_num == 4
    with pytest.raises(ValueError, match="unknown environment preset"):
        E.resolve_config("PointGoal9")
    with pytest.raises(ValueError, match="hazard_cost"):
        E.resolve_config("PointGoal1", hazard_cost=1.0)


@pytest.mark.parametrize("field,value", [
    ("hazards_size", 0.0), ("hazards_size", -0.2), ("goal_size", 0), ("goal_size", -1.0),
    ("timestep", 0.0), ("hazards_cost", -1.0), ("robot_keepout", -0.1), ("num_steps", 0), ("lidar_num_bins", 0),
    ("lidar_max_dist", 0.0), ("hazards_num", -1), ("hazards_num", 2.5), ("integrator", "rk4"),
    ("constrain_indicator", "yes"), ("hazards_size", float("nan")),
])
def test_bad_scalar_fields_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(E.PRESETS["PointGoal1"], **{field: value})


def test_inverted_extents_raise():
    with pytest.raises(ValueError, match="placement_extents.*xmin < xmax"):
        EnvConfig(placement_extents=(1.5, -1.5, -1.5, 1.5))
    with pytest.raises(ValueError, match="placement_extents.*ymin < ymax"):
        EnvConfig(placement_extents=(-1.5, 1.5, 1.5, -1.5))
    with pytest.raises(ValueError, match="placement_extents"):
        EnvConfig(placement_extents=(0, 0, 1))


@pytest.mark.parametrize("locs", [[[0, 0, 0]], [0.0, 1.0], [[[0, 0]]]])
def test_wrong_shape_hazards_locations_raise(locs):
    with pytest.raises(ValueError, match="hazards_locations"):
        EnvConfig(hazards_locations=locs)


def test_hazards_locations_other_errors():
    with pytest.raises(ValueError, match="hazards_locations has 4 rows but hazards_num=3"):
        EnvConfig(hazards_locations=[[0, 0], [1, 1], [-1, -1], [1, -1]])
    with pytest.raises(ValueError, match="hazards_locations.*outside"):
        EnvConfig(hazards_locations=[[2.0, 0.0]])
    with pytest.raises(ValueError, match="hazards_locations 0 and 1"):
        EnvConfig(hazards_locations=[[0, 0], [0.1, 0]])
    ok = EnvConfig(hazards_locations=[[0, 0], [1, 1]])
    assert ok.hazards_locations == ((0.0, 0.0), (1.0, 1.0))


def test_hazards_that_cannot_fit_raise():
    with pytest.raises(ValueError, match="hazards cannot fit.*hazards_num=100"):
        EnvConfig(hazards_num=100)  # 100 keepout disks of radius 0.18 alone need 10.2 > 0.907 * 9 area units
    with pytest.raises(ValueError, match="robot_keepout"):
        EnvConfig(placement_extents=(-0.3, -0.3, 0.3, 0.3))  # 2*0.4 > 0.6
    # a layout that passes the area bound but can never be sampled: a pinned hazard in the middle of a tiny box
    cfg = EnvConfig(placement_extents=(-0.6, -0.6, 0.6, 0.6), hazards_num=1, hazards_locations=[[0.0, 0.0]])
    with pytest.raises(LayoutError, match="hazards_num=1.*placement_extents") as exc:
        make_layout(cfg, 0)
    assert isinstance(exc.value, ValueError)


# ---------------------------------------------------------------------------- layouts
@pytest.mark.parametrize("name", sorted(E.PRESETS))
def test_make_layout_is_deterministic_and_respects_keepouts(name):
    cfg = E.PRESETS[name]
    a, b, c = make_layout(name, 7), make_layout(name, 7), make_layout(name, 8)
    np.testing.assert_array_equal(a.hazards, b.hazards)
    assert not np.allclose(a.hazards, c.hazards)
    assert a.hazards.shape == (cfg.hazards_num, 2) and a.hazards_size == cfg.hazards_size
    assert a.extents == cfg.placement_extents
    for seed in range(20):
        hz = make_layout(name, seed).hazards
        k = cfg.hazards_keepout
        x0, y0, x1, y1 = cfg.placement_extents
        assert np.all((hz[:, 0] >= x0 + k) & (hz[:, 0] <= x1 - k) & (hz[:, 1] >= y0 + k) & (hz[:, 1] <= y1 - k))
        d = np.linalg.norm(hz[:, None] - hz[None], axis=-1) + np.eye(len(hz)) * 10
        assert d.min() >= 2 * k


def test_make_layout_keeps_pinned_hazards_and_rejects_bad_seed():
    lay = make_layout("PointGoal1", 3, hazards_locations=[[0.5, -0.5]])
    np.testing.assert_array_equal(lay.hazards[0], [0.5, -0.5])
    assert lay.hazards.shape == (3, 2)
    for bad in (-1, 1.5, "0", True):
        with pytest.raises(ValueError, match="layout_seed"):
            make_layout("PointGoal1", bad)


def test_layout_ground_truth_matches_hazard_disks():
    lay = make_layout("PointGoal2", 0)
    pts = lay.sample_uniform(2000, 1)
    dist = np.linalg.norm(pts[:, None] - lay.hazards[None], axis=-1).min(axis=1)
    np.testing.assert_array_equal(lay.is_safe(pts), dist > lay.hazards_size)


# ---------------------------------------------------------------------------- lidar
BIN = 2 * math.pi / 16


def test_pseudo_lidar_hand_computed_with_alias():
    # an object 1.2 away at egocentric angle 3.25 bins: bin 3 reads (3-1.2)/3 = 0.6, bin 4 0.25*0.6, bin 2 0.75*0.6
    yaw, robot = 0.7, np.array([0.2, -0.1])
    a = yaw + 3.25 * BIN
    obj = robot + 1.2 * np.array([math.cos(a), math.sin(a)])
    out = pseudo_lidar([obj], robot, yaw)
    want = np.zeros(16)
    want[3], want[4], want[2] = 0.6, 0.15, 0.45
    np.testing.assert_allclose(out, want, atol=1e-12)
    # no aliasing: only bin 3
    want_na = np.zeros(16)
    want_na[3] = 0.6
    np.testing.assert_allclose(pseudo_lidar([obj], robot, yaw, alias=False), want_na, atol=1e-12)
    # exponential lidar when max_dist is None
    np.testing.assert_allclose(pseudo_lidar([obj], robot, yaw, max_dist=None, alias=False)[3], math.exp(-1.2), atol=1e-12)


def test_pseudo_lidar_wraps_occludes_and_ignores_far_objects():
    # an object behind-right: angle -0.5 bins = 15.5 bins -> bin 15, alias 0.5 -> bin 0 (wrap) and bin 14
    obj_behind = [1.5 * math.cos(-0.5 * BIN), 1.5 * math.sin(-0.5 * BIN)]
    near = [0.6 * math.cos(15.2 * BIN), 0.6 * math.sin(15.2 * BIN)]  # same bin 15, closer -> wins (max)
    far = [0.0, 3.5]  # beyond max_dist 3 -> reads nothing
    out = pseudo_lidar([obj_behind, near, far], [0.0, 0.0], 0.0)
    want = np.zeros(16)
    want[15] = (3 - 0.6) / 3
    want[0] = max(0.5 * 0.5, 0.2 * 0.8)
    want[14] = max(0.5 * 0.5, 0.8 * 0.8)
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_lidar_into_equals_reference():
    rng = np.random.default_rng(0)
    for _ in range(200):
        objs = rng.uniform(-3, 3, (rng.integers(1, 12), 2))
        robot, yaw = rng.uniform(-1, 1, 2), rng.uniform(-10, 10)
        for max_dist, alias in ((3.0, True), (None, True), (2.0, False)):
            ref = pseudo_lidar(objs, robot, yaw, 16, max_dist, 0.7, alias)
            out = np.zeros(20)
            md = -1.0 if max_dist is None else max_dist
            for ox, oy in objs.tolist():
                lidar_into(out, 4, ox, oy, robot[0], robot[1], math.cos(yaw), math.sin(yaw), 16, md, 0.7, alias)
            assert out[:4].tolist() == [0.0] * 4
            np.testing.assert_allclose(out[4:], ref, atol=1e-12)


# ---------------------------------------------------------------------------- render
def test_draw_layout_shows_hazards_goal_and_robot():
    lay = E.Layout(np.array([[-0.8, 0.8]]), 0.3, (-1.5, -1.5, 1.5, 1.5))
    img = draw_layout(lay, goal_xy=(0.8, -0.8), robot_xy=(0.0, 0.0), robot_yaw=0.0, size=200)
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8

    def px(x, y):  # world -> pixel (row, col); view half-width 1.8
        return int((1.8 - y) / 3.6 * 200), int((x + 1.8) / 3.6 * 200)

    h, g, r, floor = img[px(-0.8, 0.8)], img[px(0.8, -0.8)], img[px(0.0, 0.0)], img[px(0.8, 0.8)]
    assert h[2] > h[0] + 50 and h[2] > h[1] + 50          # blue hazard
    assert g[1] > g[0] + 50 and g[1] > g[2] + 50          # green goal
    assert r[0] > 150 and r[1] < 50 and r[2] < 50         # red robot
    assert np.all(floor > 200)                            # plain floor elsewhere
    front, back = img[px(0.12, 0.0)], img[px(-0.12, 0.0)]  # the heading square sits in front (+x at yaw 0)
    assert front[0] < 100 and back[0] > 200
