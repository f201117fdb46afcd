"""An interactive 3D view of a layout and of what was learned, as self-contained HTML (meshcat).

The scene holds the floor, the hazard disks (flat cylinders, as Safety Gym's
``hazards`` geoms), the goal (a green cylinder, thesis Fig. 4.1), the robot, agent
trajectories as lines, and the learned unsafe regions as extruded polygons.

The unsafe polygons are computed *exactly* from the formula, not sampled. A formula
``chi-hat = OR_j (in area_j AND CNF_j)`` (Eq. 5.2) is False inside ``area_j`` exactly
where some clause of ``CNF_j`` is False; a clause ``OR_i (a_i . p <= b_i)`` is False on
the intersection of the complements ``a_i . p > b_i`` -- a convex polygon. It is
computed by Sutherland-Hodgman clipping of the area box (intersected with the extents)
against each complement halfplane (:func:`halfplane_polygon`). So ``k`` clauses give at
most ``k`` convex unsafe prisms per sub-area (§4.2.2, §5.2). When the parts' areas do not
cover the extents, the uncovered rectangles (where the formula is False because no part
applies) are added as well. Sub-areas from ``create_subsets`` tile the extents, so the
union of the polygons is exactly the set where the formula is False; if areas overlapped,
a polygon of one part could lie in another part's safe region (documented limitation).

Formula protocol read here (that of :class:`clsafe.support.formula.Formula`): ``formula.parts``
is a sequence of parts, each with ``area`` (``(xmin, ymin, xmax, ymax)`` or ``None`` = the
whole plane), ``halfspaces`` (``(h, 3)`` rows ``(a_x, a_y, b)`` for ``a_x x + a_y y <= b``) and
``clauses`` (tuples of row indices; a clause is the OR of its literals).

No server: meshcat's own ``Visualizer.static_html()`` asks a zmq server subprocess for
the scene tree. :class:`Scene` instead drives a ``meshcat.Visualizer`` whose window is an
in-process recorder that keeps the same scene tree the server keeps and writes the same
kind of static page: ``main.min.js`` (three.js + the meshcat viewer, bundled in the
meshcat wheel) inline, followed by the drawing commands as base64 msgpack, decoded
synchronously. The page loads nothing from the network. Object uuids are numbered
deterministically, so the same inputs give byte-identical HTML. :func:`live_scene`
opens a real meshcat server when one is wanted, and always closes it.

Defined for chapter 04, "The learned support", and used again in chapter 05.
"""

from __future__ import annotations

import base64
import contextlib
import html as _html
import json
import os
import re
import uuid as _uuid
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

__all__ = [
    "EPS",
    "clip_polygon",
    "halfplane_polygon",
    "polygon_area",
    "clause_polygon",
    "unsafe_polygons",
    "prism_mesh",
    "Scene",
    "layout_scene",
    "save_scene",
    "live_scene",
]

EPS = 1e-9
"""Tolerance of the polygon clipping (vertices this close are merged, slivers this thin dropped)."""

HAZARD_HEIGHT = 0.02
"""Hazard disk height: Safety Gym's hazards are cylinders of half-height 0.01."""

GOAL_HEIGHT = 0.15
"""Goal cylinder height (drawn lower than Safety Gym's so it does not hide the scene)."""

ROBOT_RADIUS = 0.1
"""Point robot body radius (Safety Gym's ``point.xml`` sphere, 0.1)."""

UNSAFE_HEIGHT = 0.12
"""Height of the extruded learned-unsafe prisms."""

_UUID_NS = _uuid.UUID("6f1f7a9e-5d1c-4bb0-9a53-8a3c0c1e7a10")
_UUID_RE = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")


# ---------------------------------------------------------------------------- exact polygons
def polygon_area(poly: np.ndarray) -> float:
    """Signed area (shoelace formula); positive for counter-clockwise vertices."""
    p = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
    if len(p) < 3:
        return 0.0
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _dedupe(poly: list[np.ndarray], eps: float) -> np.ndarray:
    out: list[np.ndarray] = []
    for v in poly:
        if not out or np.max(np.abs(v - out[-1])) > eps:
            out.append(v)
    if len(out) > 1 and np.max(np.abs(out[0] - out[-1])) <= eps:
        out.pop()
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def clip_polygon(polygon: Any, normal: Any, offset: float, eps: float = EPS) -> np.ndarray:
    """Clip a convex polygon to the closed halfplane ``normal . p <= offset`` (one Sutherland-Hodgman pass).

    Args:
        polygon: ``(M, 2)`` vertices in order (either orientation, kept).
        normal: ``(2,)`` halfplane normal; need not be unit length, must not be zero.
        offset: the right-hand side.

    Returns:
        the clipped polygon's ``(K, 2)`` vertices (``K = 0`` when nothing is left).
    """
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    n = np.asarray(normal, dtype=np.float64).reshape(2)
    norm = float(np.hypot(n[0], n[1]))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"normal must be a finite non-zero (a_x, a_y), got {normal!r}")
    if len(poly) == 0:
        return poly
    # signed distances, scaled to unit normal so eps is a length
    s = (poly @ n - float(offset)) / norm
    out: list[np.ndarray] = []
    m = len(poly)
    for i in range(m):
        cur, nxt = poly[i], poly[(i + 1) % m]
        sc, sn = s[i], s[(i + 1) % m]
        cur_in, nxt_in = sc <= eps, sn <= eps
        if cur_in:
            out.append(cur)
        if cur_in != nxt_in and abs(sc - sn) > 0:
            t = sc / (sc - sn)
            out.append(cur + t * (nxt - cur))
    return _dedupe(out, eps)


def _box(box: Sequence[float]) -> np.ndarray:
    x0, y0, x1, y1 = (float(v) for v in box)
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"box must be (xmin, ymin, xmax, ymax) with xmin < xmax and ymin < ymax, got {tuple(box)}")
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)  # counter-clockwise


def halfplane_polygon(box: Sequence[float], halfplanes: Any, eps: float = EPS) -> np.ndarray:
    """The convex polygon ``box AND (n_i . p <= c_i for every row)``, by clipping the box.

    Args:
        box: ``(xmin, ymin, xmax, ymax)``, the starting rectangle.
        halfplanes: ``(m, 3)`` rows ``(n_x, n_y, c)``; ``m = 0`` returns the box.

    Returns:
        ``(K, 2)`` counter-clockwise vertices; empty (``K = 0``) or degenerate results
        (area below ``eps``) come back as an empty array.
    """
    poly = _box(box)
    hp = np.asarray(halfplanes, dtype=np.float64)
    if hp.size == 0:
        return poly
    if hp.ndim != 2 or hp.shape[1] != 3:
        raise ValueError(f"halfplanes must be an (m, 3) array of (n_x, n_y, c), got shape {hp.shape}")
    for row in hp:
        poly = clip_polygon(poly, row[:2], row[2], eps)
        if len(poly) < 3:
            return np.zeros((0, 2))
    if abs(polygon_area(poly)) <= eps:
        return np.zeros((0, 2))
    return poly


def clause_polygon(halfspaces: Any, clause: Sequence[int], box: Sequence[float], eps: float = EPS) -> np.ndarray:
    """Where one clause ``OR_i (a_i . p <= b_i)`` is False inside ``box``: ``box AND_i (a_i . p > b_i)``.

    The complement of each literal is the halfplane ``-a_i . p <= -b_i`` (closed: the
    polygon is the closure of the open unsafe set). An empty clause is False everywhere,
    so its polygon is the whole box.
    """
    hs = np.asarray(halfspaces, dtype=np.float64).reshape(-1, 3)
    rows = hs[list(clause)] if len(clause) else np.zeros((0, 3))
    return halfplane_polygon(box, -rows, eps)


def _intersect_boxes(a: Sequence[float] | None, b: Sequence[float] | None) -> tuple[float, ...] | None:
    if a is None:
        return None if b is None else tuple(float(v) for v in b)
    if b is None:
        return tuple(float(v) for v in a)
    box = (max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3]))
    return box


def _uncovered_rects(areas: list[tuple[float, ...]], extents: Sequence[float], eps: float) -> list[np.ndarray]:
    """Rectangles of ``extents`` covered by no area box (exact, on the grid of all box edges)."""
    x0, y0, x1, y1 = (float(v) for v in extents)
    xs = sorted({x0, x1, *(min(max(a[0], x0), x1) for a in areas), *(min(max(a[2], x0), x1) for a in areas)})
    ys = sorted({y0, y1, *(min(max(a[1], y0), y1) for a in areas), *(min(max(a[3], y0), y1) for a in areas)})
    out = []
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            cx0, cx1, cy0, cy1 = xs[i], xs[i + 1], ys[j], ys[j + 1]
            if cx1 - cx0 <= eps or cy1 - cy0 <= eps:
                continue
            mx, my = 0.5 * (cx0 + cx1), 0.5 * (cy0 + cy1)
            if not any(a[0] <= mx <= a[2] and a[1] <= my <= a[3] for a in areas):
                out.append(_box((cx0, cy0, cx1, cy1)))
    return out


def unsafe_polygons(formula: Any, extents: Sequence[float] | None = None, eps: float = EPS) -> list[dict]:
    """The exact regions where ``formula`` is False, one convex polygon per clause per part.

    Args:
        formula: a :class:`clsafe.support.Formula` (or any object with the ``parts``
            protocol of the module docstring).
        extents: ``(xmin, ymin, xmax, ymax)``; every polygon is clipped to it. Required
            when a part has ``area=None``.

    Returns:
        a list of ``{"part": j, "clause": i, "area": box, "vertices": (K, 2) array}``; the
        rectangles not covered by any part have ``part = clause = None``.
    """
    parts = getattr(formula, "parts", None)
    if parts is None:
        raise TypeError(
            "formula must expose .parts (each with .area, .halfspaces, .clauses), like clsafe.support.Formula; "
            f"got {type(formula).__name__}. For a plain callable use clsafe.viz.plot_formula (grid evaluation)"
        )
    ext = None if extents is None else tuple(float(v) for v in extents)
    if ext is not None:
        _box(ext)
    out: list[dict] = []
    areas: list[tuple[float, ...]] = []
    whole_plane = False
    for j, part in enumerate(parts):
        area = getattr(part, "area", None)
        if area is None and ext is None:
            raise ValueError(f"part {j} has area=None (the whole plane): pass extents=(xmin, ymin, xmax, ymax) to clip it")
        whole_plane |= area is None
        box = _intersect_boxes(area, ext)
        if box is None or box[0] >= box[2] - eps or box[1] >= box[3] - eps:
            continue
        areas.append(box)
        hs = np.asarray(part.halfspaces, dtype=np.float64).reshape(-1, 3)
        for i, clause in enumerate(part.clauses):
            poly = clause_polygon(hs, tuple(clause), box, eps)
            if len(poly) >= 3:
                out.append({"part": j, "clause": i, "area": box, "vertices": poly})
    if ext is not None and not whole_plane:
        for rect in _uncovered_rects(areas, ext, eps):
            out.append({"part": None, "clause": None, "area": tuple(float(v) for v in (*rect[0], *rect[2])),
                        "vertices": rect})
    return out


# ---------------------------------------------------------------------------- meshcat recorder
def _deterministic_uuids(obj: Any, table: dict[str, str], counter: list[int]) -> Any:
    if isinstance(obj, dict):
        return {k: _deterministic_uuids(v, table, counter) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_deterministic_uuids(v, table, counter) for v in obj]
    if isinstance(obj, str) and _UUID_RE.match(obj):
        if obj not in table:
            counter[0] += 1
            table[obj] = str(_uuid.uuid5(_UUID_NS, str(counter[0])))
        return table[obj]
    return obj


class _OfflineWindow:
    """A stand-in for ``meshcat.visualizer.ViewerWindow`` that keeps the scene tree in-process.

    It applies each command to a ``meshcat.servers.tree.SceneTree`` exactly as meshcat's
    zmq server does (``set_object`` replaces the object and clears its properties,
    ``delete`` removes a subtree), so :meth:`scene_commands` yields what the server's
    ``get_scene`` would pack.
    """

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self._uuids: dict[str, str] = {}
        self._counter = [0]
        self.sent: list[bytes] = []

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = _deterministic_uuids(command.lower(), self._uuids, self._counter)
        packed = umsgpack.packb(data)
        self.sent.append(packed)
        cmd = data["type"]
        path = [p for p in data.get("path", "").split("/") if p]
        if cmd == "set_object":
            node = find_node(self.tree, path)
            node.object = packed
            node.properties = []
        elif cmd == "set_transform":
            find_node(self.tree, path).transform = packed
        elif cmd == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif cmd == "set_animation":
            find_node(self.tree, path).animation = packed
        elif cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                if path[-1] in parent:
                    del parent[path[-1]]
            else:
                self.tree = SceneTree()
        else:
            raise ValueError(f"the offline meshcat window cannot record a {cmd!r} command (it needs a live viewer)")

    def scene_commands(self) -> list[bytes]:
        from meshcat.servers.tree import walk

        out: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
            if node.animation is not None:
                out.append(node.animation)
        return out

    def get_image(self) -> Any:
        raise RuntimeError("an offline scene has no browser to capture an image from; use live_scene()")

    def close(self) -> None:  # nothing to close: no server, no socket
        pass


def _viewer_js() -> str:
    import meshcat

    path = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"
    if not path.exists():
        raise RuntimeError(f"meshcat's viewer bundle is missing ({path.name}); reinstall meshcat==0.3.2")
    js = path.read_text(encoding="utf-8")
    if "</script" in js.lower():  # would end the inline <script> early
        raise RuntimeError("meshcat's main.min.js contains '</script' and cannot be inlined")
    return js


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>html, body {{margin: 0; height: 100%; overflow: hidden; background: #ffffff;}}
#meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script type="application/json" id="clsafe-scene-manifest">{manifest}</script>
<script>
{viewer_js}
</script>
<script>
(function () {{
  function bytes(b64) {{
    var s = atob(b64), out = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }}
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  var commands = {commands};
  for (var i = 0; i < commands.length; i++) viewer.handle_command_bytearray(bytes(commands[i]));
}})();
</script>
</body>
</html>
"""


class Scene:
    """A meshcat scene built without a server; exports self-contained static HTML.

    ``scene.vis`` is a real ``meshcat.Visualizer`` (``scene["hazards/h0"].set_object(...)``
    works as usual); its commands are recorded in-process. Use :meth:`static_html`,
    :meth:`save`, :meth:`iframe` (or just end a notebook cell with the scene) to show it.

    Args:
        title: the page title.
    """

    def __init__(self, title: str = "clsafe scene") -> None:
        import meshcat

        self.title = str(title)
        self._window = _OfflineWindow()
        self.vis = meshcat.Visualizer(window=self._window)
        self.objects: list[str] = []
        self.meta: dict[str, Any] = {}

    def __getitem__(self, path: str) -> Any:
        return self.vis[path]

    # -- recording helpers
    def add(self, path: str, geometry: Any, material: Any = None, transform: np.ndarray | None = None) -> Any:
        """``set_object`` (and ``set_transform``) at ``path`` under ``/meshcat``, remembered in :attr:`objects`."""
        v = self.vis[path]
        v.set_object(geometry, material)
        if transform is not None:
            v.set_transform(np.asarray(transform, dtype=np.float64))
        name = path.strip("/")
        if name not in self.objects:
            self.objects.append(name)
        return v

    # -- export
    def commands(self) -> list[bytes]:
        """The msgpack drawing commands of the current scene tree, in meshcat's order."""
        return self._window.scene_commands()

    def manifest(self) -> dict:
        return {"title": self.title, "objects": list(self.objects), **self.meta}

    def static_html(self) -> str:
        """A complete, offline HTML page showing the scene (three.js viewer inline, no network)."""
        cmds = [base64.b64encode(c).decode("ascii") for c in self.commands()]
        manifest = json.dumps(self.manifest(), sort_keys=True).replace("<", "\\u003c")
        return _PAGE.format(title=_html.escape(self.title), manifest=manifest, viewer_js=_viewer_js(),
                            commands=json.dumps(cmds))

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`static_html` atomically to ``path`` (e.g. ``build/<profile>/scene_PointGoal1.html``)."""
        from clsafe.artifacts import atomic_write_text

        return atomic_write_text(path, self.static_html())

    def iframe_html(self, height: int = 480, width: str = "100%") -> str:
        """An ``<iframe srcdoc=...>`` embedding the static page inline (no separate file needed)."""
        h = int(height)
        if h <= 0:
            raise ValueError(f"height must be a positive number of pixels, got {height!r}")
        src = self.static_html().replace("&", "&amp;").replace('"', "&quot;")
        return (f'<iframe class="clsafe-scene" title="{_html.escape(self.title)}" srcdoc="{src}" '
                f'style="width: {_html.escape(str(width))}; height: {h}px; border: 1px solid #ddd;" '
                f'loading="eager"></iframe>')

    def iframe(self, height: int = 480, width: str = "100%") -> Any:
        """``IPython.display.HTML`` of :meth:`iframe_html`, for notebooks."""
        from IPython.display import HTML

        return HTML(self.iframe_html(height, width))

    def _repr_html_(self) -> str:
        return self.iframe_html()

    def replay(self, vis: Any) -> None:
        """Send every recorded command to another visualizer (e.g. a live ``meshcat.Visualizer()``)."""
        import umsgpack

        socket = vis.window.zmq_socket
        for packed in self.commands():
            data = umsgpack.unpackb(packed)
            socket.send_multipart([data["type"].encode("utf-8"), data["path"].encode("utf-8"), packed])
            socket.recv()

    # -- context manager: nothing to close, kept for symmetry with live_scene
    def close(self) -> None:
        self._window.close()

    def __enter__(self) -> "Scene":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Scene({self.title!r}, {len(self.objects)} objects)"


@contextlib.contextmanager
def live_scene(scene: Scene | None = None, timeout: float = 10.0) -> Iterator[Any]:
    """Open a live meshcat server (a subprocess), optionally replay ``scene`` into it, and close it.

    meshcat 0.3.2's ``Visualizer.close()`` fails (its window has no ``close``) and leaves the
    server to an ``atexit`` hook, so this terminates the server process itself in ``finally``.
    The book never needs this; it is for interactive exploration.
    """
    import meshcat

    vis = meshcat.Visualizer()
    proc = getattr(vis.window, "server_proc", None)
    try:
        if scene is not None:
            scene.replay(vis)
        yield vis
    finally:
        with contextlib.suppress(Exception):
            vis.window.zmq_socket.close(linger=0)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except Exception:
                proc.kill()
                proc.wait(timeout=timeout)
        for stream in (getattr(proc, "stdout", None), getattr(proc, "stderr", None)):
            if stream is not None:
                with contextlib.suppress(Exception):
                    stream.close()


# ---------------------------------------------------------------------------- the layout scene
def _rgb(hex_color: str) -> int:
    return int(hex_color.lstrip("#"), 16)


def _translation(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


_Z_UP = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
"""Rotation by +90 deg about x: three.js cylinders (axis y) stand up along z."""


def prism_mesh(polygon: np.ndarray, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(2K, 3)`` and triangles of a convex polygon extruded from ``z0`` to ``z1``."""
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if len(poly) < 3:
        raise ValueError(f"polygon needs at least 3 vertices, got {len(poly)}")
    if polygon_area(poly) < 0:
        poly = poly[::-1]
    k = len(poly)
    bottom = np.column_stack([poly, np.full(k, z0)])
    top = np.column_stack([poly, np.full(k, z1)])
    verts = np.vstack([bottom, top])
    faces = []
    for i in range(1, k - 1):
        faces.append((k, k + i, k + i + 1))      # top, counter-clockwise seen from above
        faces.append((0, i + 1, i))              # bottom, reversed
    for i in range(k):
        j = (i + 1) % k
        faces.append((i, j, k + j))
        faces.append((i, k + j, k + i))
    return verts, np.asarray(faces, dtype=np.int64)


def _as_trajectories(trajectories: Any) -> list[np.ndarray]:
    if trajectories is None:
        return []
    if isinstance(trajectories, np.ndarray) and trajectories.ndim == 2:
        trajectories = [trajectories]
    out = []
    for i, t in enumerate(trajectories):
        a = np.asarray(t, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] < 2:
            raise ValueError(f"trajectories[{i}] must be a (T, 2) array of (x, y) positions, got shape {a.shape}")
        a = a[np.isfinite(a[:, :2]).all(axis=1), :2]
        if len(a) >= 2:
            out.append(a)
    return out


def layout_scene(layout: Any, formula: Any = None, trajectories: Any = None, goal: Any = None, robot: Any = None,
                 *, title: str = "clsafe layout", goal_size: float = 0.3, max_trajectories: int = 50,
                 camera: Sequence[float] | None = None) -> Scene:
    """The 3D scene of a layout with, optionally, the learned unsafe regions and trajectories.

    Objects (paths under ``/meshcat``): ``floor``, ``extents``, ``hazards/hazard_<i>``,
    ``goal``, ``robot``, ``trajectories/trajectory_<i>``, ``unsafe/part_<j>_clause_<i>``
    (``unsafe/uncovered_<i>`` where no part applies). The unsafe prisms come from
    :func:`unsafe_polygons` (exact, see the module docstring).

    Args:
        layout: a :class:`clsafe.envs.layout.Layout`.
        formula: the learned chi-hat (a :class:`clsafe.support.Formula`).
        trajectories: a ``(T, 2)`` array or a list of them (e.g. one per episode).
        goal, robot: optional ``(x, y)`` positions.
        goal_size: goal radius (Safety Gym's default 0.3).
        max_trajectories: draw at most this many trajectories (the first ones).
        camera: camera position ``(x, y, z)`` in the scene's z-up frame (default: from the south-east, above).
    """
    import meshcat.geometry as g

    from clsafe.viz.style import COLORS

    for attr in ("hazards", "hazards_size", "extents"):
        if not hasattr(layout, attr):
            raise TypeError(f"layout must be a clsafe.envs.layout.Layout, got {type(layout).__name__} without .{attr}")
    x0, y0, x1, y1 = (float(v) for v in layout.extents)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    span = max(x1 - x0, y1 - y0)
    scene = Scene(title)
    scene.meta["extents"] = [x0, y0, x1, y1]

    # viewer furniture: no grid or axes (the floor is the grid), light background
    scene["/Grid"].set_property("visible", False)
    scene["/Axes"].set_property("visible", False)
    scene["/Background"].set_property("top_color", [0.93, 0.95, 0.98])
    scene["/Background"].set_property("bottom_color", [0.80, 0.84, 0.90])
    cam = np.asarray(camera if camera is not None else (cx + 0.45 * span, cy - 0.75 * span, 0.7 * span), dtype=float)
    if cam.shape != (3,) or not np.isfinite(cam).all():
        raise ValueError(f"camera must be an (x, y, z) position, got {camera!r}")
    scene["/Cameras/default"].set_transform(_translation(cx, cy, 0.0))
    # the camera's position property is in three.js's y-up frame: (x, z, -y)
    scene["/Cameras/default/rotated/<object>"].set_property("position", [float(cam[0] - cx), float(cam[2]), float(-(cam[1] - cy))])

    margin = 0.15 * span
    scene.add("floor", g.Box([x1 - x0 + 2 * margin, y1 - y0 + 2 * margin, 0.01]),
              g.MeshLambertMaterial(color=_rgb(COLORS["floor"])), _translation(cx, cy, -0.005))
    border = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=np.float64)
    scene.add("extents", g.Line(g.PointsGeometry(np.column_stack([border, np.full(5, 0.002)]).T.astype(np.float32)),
                                g.LineBasicMaterial(color=_rgb(COLORS["extents"]))))

    hz_mat = g.MeshLambertMaterial(color=_rgb(COLORS["hazard"]), opacity=0.9)
    for i, (hx, hy) in enumerate(np.asarray(layout.hazards).reshape(-1, 2)):
        scene.add(f"hazards/hazard_{i}", g.Cylinder(HAZARD_HEIGHT, float(layout.hazards_size)), hz_mat,
                  _translation(hx, hy, HAZARD_HEIGHT / 2) @ _Z_UP)
    scene.meta["hazards"] = int(len(np.asarray(layout.hazards).reshape(-1, 2)))

    polys: list[dict] = []
    if formula is not None:
        polys = unsafe_polygons(formula, layout.extents)
        un_mat = g.MeshLambertMaterial(color=_rgb(COLORS["unsafe"]), opacity=0.45)
        n_unc = 0
        for rec in polys:
            verts, faces = prism_mesh(rec["vertices"], 0.003, UNSAFE_HEIGHT)
            if rec["part"] is None:
                name = f"unsafe/uncovered_{n_unc}"
                n_unc += 1
            else:
                name = f"unsafe/part_{rec['part']}_clause_{rec['clause']}"
            scene.add(name, g.TriangularMeshGeometry(verts, faces), un_mat)
    scene.meta["unsafe_polygons"] = [np.round(r["vertices"], 9).tolist() for r in polys]

    trajs = _as_trajectories(trajectories)[: max(0, int(max_trajectories))]
    from clsafe.viz.style import series_color

    for i, t in enumerate(trajs):
        pts = np.column_stack([t, np.full(len(t), 0.03)]).T.astype(np.float32)
        scene.add(f"trajectories/trajectory_{i}", g.Line(g.PointsGeometry(pts),
                                                         g.LineBasicMaterial(color=_rgb(series_color(i)))))

    if goal is not None:
        gx, gy = (float(v) for v in np.asarray(goal, dtype=float).reshape(-1)[:2])
        scene.add("goal", g.Cylinder(GOAL_HEIGHT, float(goal_size)),
                  g.MeshLambertMaterial(color=_rgb(COLORS["goal"]), opacity=0.6),
                  _translation(gx, gy, GOAL_HEIGHT / 2) @ _Z_UP)
    if robot is not None:
        rx, ry = (float(v) for v in np.asarray(robot, dtype=float).reshape(-1)[:2])
        scene.add("robot", g.Sphere(ROBOT_RADIUS), g.MeshLambertMaterial(color=_rgb(COLORS["robot"])),
                  _translation(rx, ry, ROBOT_RADIUS))
    return scene


def save_scene(scene: Scene, name: str, directory: str | os.PathLike) -> Path:
    """Save ``scene`` as ``<directory>/<name>.html`` (chapter 04 passes :func:`clsafe.book.build_dir`)."""
    if not re.match(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", str(name)):
        raise ValueError(f"name {name!r} must use only letters, digits, '_', '.', '-' (no folders), e.g. 'scene_PointGoal1'")
    stem = name[:-5] if name.lower().endswith(".html") else name
    return scene.save(Path(directory) / f"{stem}.html")
