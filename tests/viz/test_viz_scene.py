"""clsafe.viz.scene: exact unsafe polygons from a Formula and the server-free meshcat export."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clsafe.envs.layout import Layout
from clsafe.support.formula import Formula, Part
from clsafe.viz import scene as S

EXT = (-2.0, -2.0, 2.0, 2.0)
LAYOUT = Layout(np.array([[0.5, 0.5], [-1.0, 1.0], [1.2, -1.0]]), 0.4, EXT)
# a clause whose unsafe set is the box [0, 1] x [0.5, 1.5]: NOT(x <= 0 OR x >= 1 OR y <= 0.5 OR y >= 1.5)
BOX_HS = [[1, 0, 0], [-1, 0, -1], [0, 1, 0.5], [0, -1, -1.5]]
BOX = Formula.cnf(BOX_HS, [(0, 1, 2, 3)])


def _same_vertices(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, (a, b)
    key = lambda v: np.lexsort((v[:, 1], v[:, 0]))  # noqa: E731
    np.testing.assert_allclose(a[key(a)], b[key(b)], atol=1e-12)


def test_box_clause_gives_exactly_the_box():
    (rec,) = S.unsafe_polygons(BOX, EXT)
    assert rec["part"] == 0 and rec["clause"] == 0
    _same_vertices(rec["vertices"], [[0, 0.5], [1, 0.5], [1, 1.5], [0, 1.5]])
    assert S.polygon_area(rec["vertices"]) == pytest.approx(1.0)  # counter-clockwise


def test_clipping_to_the_area_and_the_extents():
    # the same clause restricted to a sub-area that cuts the box
    f = BOX.restricted((0.5, 0.0, 2.0, 1.0))
    recs = S.unsafe_polygons(f, EXT)
    (rec,) = [r for r in recs if r["part"] == 0]
    _same_vertices(rec["vertices"], [[0.5, 0.5], [1, 0.5], [1, 1.0], [0.5, 1.0]])
    assert rec["area"] == (0.5, 0.0, 2.0, 1.0)
    # outside the only sub-area the formula is False: the rest of the extents is added, exactly
    rest = [r for r in recs if r["part"] is None]
    assert sum(S.polygon_area(r["vertices"]) for r in rest) == pytest.approx(16.0 - 1.5)
    # a clause reaching past the extents is cut at the extents
    big = Formula.cnf([[1, 0, 1.0]], [(0,)])  # unsafe where x > 1
    (rec,) = S.unsafe_polygons(big, EXT)
    _same_vertices(rec["vertices"], [[1, -2], [2, -2], [2, 2], [1, 2]])


def test_empty_clause_is_the_whole_area_and_true_cnf_has_no_polygon():
    f = Formula((Part((0.0, 0.0, 1.0, 1.0), np.zeros((0, 3)), ((),)),
                 Part((1.0, 0.0, 2.0, 1.0), np.zeros((0, 3)), ())))
    recs = S.unsafe_polygons(f, (0.0, 0.0, 2.0, 1.0))
    assert [(r["part"], r["clause"]) for r in recs] == [(0, 0)]
    _same_vertices(recs[0]["vertices"], [[0, 0], [1, 0], [1, 1], [0, 1]])


def test_uncovered_parts_of_the_extents_are_unsafe_rectangles():
    f = Formula((Part((-2.0, -2.0, 0.0, 2.0), np.zeros((0, 3)), ()),))  # covers the left half only
    recs = S.unsafe_polygons(f, EXT)
    assert len(recs) == 1 and recs[0]["part"] is None
    _same_vertices(recs[0]["vertices"], [[0, -2], [2, -2], [2, 2], [0, 2]])


def test_triangle_from_three_literals():
    # unsafe where x > 0 AND y > 0 AND x + y < 1: a triangle
    f = Formula.cnf([[1, 0, 0], [0, 1, 0], [-1, -1, -1]], [(0, 1, 2)])
    (rec,) = S.unsafe_polygons(f, EXT)
    _same_vertices(rec["vertices"], [[0, 0], [1, 0], [0, 1]])


def test_clause_outside_its_area_or_degenerate_gives_nothing():
    f = BOX.restricted((1.5, 1.5, 2.0, 2.0))
    assert [r for r in S.unsafe_polygons(f, EXT) if r["part"] is not None] == []
    line = Formula.cnf([[1, 0, 0], [-1, 0, 0]], [(0, 1)])  # x > 0 AND x < 0: empty
    assert S.unsafe_polygons(line, EXT) == []


def test_clip_polygon_and_errors():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    _same_vertices(S.clip_polygon(sq, (1, 1), 2.0), [[0, 0], [2, 0], [0, 2]])
    assert len(S.clip_polygon(sq, (1, 0), -1.0)) == 0
    _same_vertices(S.clip_polygon(sq, (1, 0), 5.0), sq)
    with pytest.raises(ValueError, match="normal"):
        S.clip_polygon(sq, (0, 0), 1.0)
    with pytest.raises(ValueError, match="extents"):
        S.unsafe_polygons(BOX)  # area=None needs extents
    with pytest.raises(TypeError, match="parts"):
        S.unsafe_polygons(lambda p: p[:, 0] > 0, EXT)


def _random_formula(draw_seed: int, n_parts: int) -> Formula:
    rng = np.random.default_rng(draw_seed)
    xs = np.linspace(-2, 2, n_parts + 1)
    parts = []
    for j in range(n_parts):
        hs = np.column_stack([rng.normal(size=(6, 2)), rng.uniform(-1, 1, size=6)])
        clauses = tuple(tuple(rng.choice(6, size=rng.integers(1, 4), replace=False).tolist())
                        for _ in range(rng.integers(1, 4)))
        parts.append(Part((xs[j], -2.0, xs[j + 1], 2.0), hs, clauses))
    return Formula(tuple(parts))


def _inside(poly, pts):
    """Points in a counter-clockwise convex polygon (closed)."""
    inside = np.ones(len(pts), bool)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        cross = (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0])
        inside &= cross >= -1e-9
    return inside


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n_parts=st.integers(1, 3))
def test_polygons_are_exactly_where_the_formula_is_false(seed, n_parts):
    """Property: a point is in some polygon iff the formula is False there (away from boundaries)."""
    f = _random_formula(seed, n_parts)
    recs = S.unsafe_polygons(f, EXT)
    pts = np.random.default_rng(seed + 1).uniform(-2, 2, size=(3000, 2))
    in_any = np.zeros(len(pts), bool)
    for r in recs:
        assert S.polygon_area(r["vertices"]) > 0
        in_any |= _inside(r["vertices"], pts)
    # distance to every halfspace boundary and every area edge, to drop boundary points
    margin = np.full(len(pts), np.inf)
    for part in f.parts:
        a = part.halfspaces[:, :2]
        d = np.abs(pts @ a.T - part.halfspaces[:, 2]) / np.linalg.norm(a, axis=1)
        margin = np.minimum(margin, d.min(axis=1))
        margin = np.minimum(margin, np.abs(pts[:, 0] - part.area[0]))
        margin = np.minimum(margin, np.abs(pts[:, 0] - part.area[2]))
    ok = margin > 1e-6
    np.testing.assert_array_equal(in_any[ok], ~f(pts)[ok])


def _decode_commands(html):
    import umsgpack

    m = re.search(r"var commands = (\[.*?\]);", html, re.S)
    assert m, "no command list in the page"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(m.group(1))]


def test_layout_scene_objects_and_static_html():
    trajs = [LAYOUT.sample_safe(20, 0), LAYOUT.sample_safe(15, 1)]
    scene = S.layout_scene(LAYOUT, BOX, trajectories=trajs, goal=(1.5, 1.5), robot=(-1.5, -1.5))
    html = scene.static_html()
    cmds = _decode_commands(html)
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    expected = {"/meshcat/floor", "/meshcat/extents", "/meshcat/goal", "/meshcat/robot",
                "/meshcat/hazards/hazard_0", "/meshcat/hazards/hazard_1", "/meshcat/hazards/hazard_2",
                "/meshcat/trajectories/trajectory_0", "/meshcat/trajectories/trajectory_1",
                "/meshcat/unsafe/part_0_clause_0"}
    assert paths == expected
    manifest = json.loads(re.search(r'id="clsafe-scene-manifest">(.*?)</script>', html).group(1))
    assert set(manifest["objects"]) == {p.removeprefix("/meshcat/") for p in expected}
    assert manifest["hazards"] == 3
    # the unsafe prism's footprint is the box
    (prism,) = [c for c in cmds if c["path"] == "/meshcat/unsafe/part_0_clause_0"]
    geom = prism["object"]["geometries"][0]["data"]["attributes"]["position"]
    verts = np.frombuffer(geom["array"].data, dtype=np.float32).reshape(-1, 3)
    _same_vertices(np.unique(np.round(verts[:, :2], 5), axis=0), [[0, 0.5], [1, 0.5], [1, 1.5], [0, 1.5]])
    assert set(np.round(verts[:, 2], 5)) == {np.float32(0.003).round(5), np.float32(S.UNSAFE_HEIGHT).round(5)}
    # hazards are cylinders of the layout's size
    hz = [c for c in cmds if c["path"].startswith("/meshcat/hazards/") and c["type"] == "set_object"]
    assert all(c["object"]["geometries"][0]["radiusTop"] == pytest.approx(0.4) for c in hz)


def test_static_html_is_self_contained_and_deterministic():
    a = S.layout_scene(LAYOUT, BOX, goal=(1, 1)).static_html()
    b = S.layout_scene(LAYOUT, BOX, goal=(1, 1)).static_html()
    assert a == b  # deterministic uuids: same inputs, same bytes
    assert "MeshCat" in a and len(a) > 500_000  # the viewer bundle is inline
    assert not re.search(r"<script[^>]+src\s*=", a, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?https?://""", a, re.I)
    assert "connect(" not in a.split("</script>")[-2]  # our loader never opens a websocket


def test_save_and_iframe(tmp_path):
    scene = S.layout_scene(LAYOUT, BOX)
    path = scene.save(tmp_path / "scene.html")
    assert path.read_text() == scene.static_html()
    assert [p.name for p in tmp_path.iterdir()] == ["scene.html"]
    frame = scene.iframe_html(height=300)
    assert frame.startswith("<iframe") and 'srcdoc="' in frame and "height: 300px" in frame
    assert '"' not in frame.split('srcdoc="', 1)[1].split('" style=', 1)[0]  # attribute properly escaped
    assert scene._repr_html_() == scene.iframe_html()
    assert S.save_scene(scene, "scene_env1", tmp_path).name == "scene_env1.html"
    with pytest.raises(ValueError, match="name"):
        S.save_scene(scene, "../x", tmp_path)
    with pytest.raises(ValueError, match="height"):
        scene.iframe_html(height=0)


def test_scene_without_formula_and_bad_inputs():
    scene = S.layout_scene(LAYOUT)
    assert not [o for o in scene.objects if o.startswith("unsafe/")]
    with pytest.raises(TypeError, match="Layout"):
        S.layout_scene(object())
    with pytest.raises(ValueError, match="trajectories"):
        S.layout_scene(LAYOUT, trajectories=[np.zeros(5)])
    with pytest.raises(ValueError, match="camera"):
        S.layout_scene(LAYOUT, camera=(1, 2))


def test_prism_mesh_is_closed():
    verts, faces = S.prism_mesh(np.array([[0, 0], [1, 0], [0, 1]], float), 0.0, 1.0)
    assert verts.shape == (6, 3) and faces.shape == (2 * 1 + 2 * 3, 3)
    # every edge of a closed triangle mesh is shared by exactly two faces
    edges = {}
    for f in faces:
        for i in range(3):
            e = tuple(sorted((f[i], f[(i + 1) % 3])))
            edges[e] = edges.get(e, 0) + 1
    assert set(edges.values()) == {2}


def test_live_scene_opens_and_closes_the_server():
    scene = S.layout_scene(LAYOUT, BOX)
    with S.live_scene(scene) as vis:
        proc = vis.window.server_proc
        assert proc.poll() is None
        html = vis.static_html()  # the server's own export sees the replayed objects
        assert "MeshCat" in html
    assert proc.poll() is not None
