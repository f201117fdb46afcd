"""Matplotlib figures of the book: layouts, samples, learned formulas, boxes, curves, N(i).

Each helper takes the library's own objects -- a :class:`clsafe.envs.layout.Layout`,
an ``(N, 2)`` array or a dataset with ``sample(S, seed)``, a formula (any callable
mapping ``(N, 2)`` positions to an ``(N,)`` bool array, True = safe, such as
:class:`clsafe.support.Formula`) or a per-epoch metrics table -- so an outside study
can reuse them. Every helper draws in the style of :mod:`clsafe.viz.style`, accepts
``ax=None`` (a new figure) or an existing axes, and returns the
:class:`matplotlib.figure.Figure`.

Artists carry a ``gid`` ("hazard", "extents", "goal", "robot", "unsafe",
"false_positive", "false_negative", "boxes", "negatives", "samples",
"neighbours_safe", "neighbours_unsafe", "cost_limit", ...) so tests and readers can
find them.

Displaying and saving: the book's kernels run with the ``Agg`` backend, where a bare
``fig`` at the end of a cell shows only ``<Figure ...>``. End the cell with
``save_figure(fig, "name", directory=figures)`` (saves ``<figures>/name.png``; the chapters pass
:func:`clsafe.book.figures_dir`, ``build/<profile>/figures/``, and it shows the figure
inline as an embedded PNG, so it survives the offline HTML export) or with
``show_figure(fig)``.

Thesis figures covered: Fig. 4.1 (:func:`plot_layout`, :func:`plot_layouts`),
Fig. 4.3 / 5.3 (:func:`plot_samples`), Fig. 4.4 / 5.4 / 5.5 / 5.7
(:func:`plot_formula`, :func:`plot_validation_boxes`), Fig. 4.5
(:func:`plot_neighbourhood`), Fig. 5.1 / 5.2 / 5.8 (:func:`plot_training_curves`). Beyond the
thesis: :func:`plot_safety_return`, every tested run on the safety-return plane (Table 5.5's runs).

Defined for chapters 01-05.
"""

from __future__ import annotations

import functools
import math
import os
import re
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from clsafe.viz.style import COLORS, FIGSIZE, SERIES, series_color, viz_style

__all__ = [
    "GOAL_SIZE",
    "plot_layout",
    "plot_layouts",
    "plot_samples",
    "plot_formula",
    "error_areas",
    "plot_validation_boxes",
    "plot_training_curves",
    "plot_neighbourhood",
    "plot_shielded_path",
    "plot_safety_return",
    "save_figure",
    "show_figure",
    "figure_png",
    "SavedFigure",
]

GOAL_SIZE = 0.3
"""Radius of the goal disk drawn by :func:`plot_layout`: Safety Gym's ``goal_size`` default (0.3)."""

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


# ---------------------------------------------------------------------------- checks
def _check_layout(layout: Any) -> Any:
    for attr in ("hazards", "hazards_size", "extents", "is_safe"):
        if not hasattr(layout, attr):
            raise TypeError(
                f"layout must be a clsafe.envs.layout.Layout (with hazards, hazards_size, extents, is_safe); "
                f"got {type(layout).__name__} without .{attr}"
            )
    return layout


def _points(points: Any, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 2:
        p = p[None, :]
    if p.size == 0:
        return np.zeros((0, 2))
    if p.ndim != 2 or p.shape[1] < 2:
        raise ValueError(f"{name} must be an (N, 2) array of (x, y) positions, got shape {p.shape}")
    p = p[:, :2]
    finite = np.isfinite(p).all(axis=1)
    return p[finite]


def _xy(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape[0] < 2 or not np.isfinite(a[:2]).all():
        raise ValueError(f"{name} must be an (x, y) position, got {v!r}")
    return a[:2]


def _check_formula(formula: Any) -> Callable[[np.ndarray], np.ndarray]:
    if formula is None or not callable(formula):
        raise TypeError(
            "formula must be callable on an (N, 2) array of (x, y) points returning an (N,) bool array "
            f"(True = safe), e.g. a clsafe.support.Formula; got {type(formula).__name__}"
        )
    return formula


def _safe_mask(formula: Callable, pts: np.ndarray) -> np.ndarray:
    out = np.asarray(formula(pts))
    if out.shape != (len(pts),):
        raise ValueError(
            f"formula returned shape {out.shape} for {len(pts)} points; it must return an ({len(pts)},) "
            "bool array (True = safe)"
        )
    return out.astype(bool)


def _grid(extents: Sequence[float], resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    res = int(resolution)
    if res < 2:
        raise ValueError(f"resolution must be an int >= 2 (grid cells per side), got {resolution!r}")
    x0, y0, x1, y1 = (float(v) for v in extents)
    xs = np.linspace(x0, x1, res)
    ys = np.linspace(y0, y1, res)
    X, Y = np.meshgrid(xs, ys)
    return X, Y, np.column_stack([X.ravel(), Y.ravel()])


# ---------------------------------------------------------------------------- axes helpers
def _styled(fn: Callable) -> Callable:
    """Run a helper inside :func:`viz_style` so every artist it makes has the book's look."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with viz_style():
            return fn(*args, **kwargs)

    return wrapper


def _axes(ax: Any, figsize: tuple[float, float] = FIGSIZE) -> tuple[Any, Any]:
    if ax is None:
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=figsize)
        return fig, ax
    if not hasattr(ax, "figure") or not hasattr(ax, "add_patch"):
        raise TypeError(f"ax must be a matplotlib Axes or None, got {type(ax).__name__}")
    return ax.figure, ax


def _panels(n: int, ncols: int | None, size: float = 3.6) -> tuple[Any, list]:
    import matplotlib.pyplot as plt

    ncols = max(1, min(int(ncols or n), n))
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(size * ncols, size * nrows), squeeze=False)
    flat = list(axes.ravel())
    for extra in flat[n:]:
        extra.set_visible(False)
    return fig, flat[:n]


def _frame(ax: Any, extents: Sequence[float], margin: float = 0.1) -> None:
    x0, y0, x1, y1 = (float(v) for v in extents)
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    ax.set_xlim(x0 - mx, x1 + mx)
    ax.set_ylim(y0 - my, y1 + my)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def _draw_hazards(ax: Any, layout: Any, filled: bool = True) -> None:
    from matplotlib.patches import Circle

    for i, (hx, hy) in enumerate(np.asarray(layout.hazards).reshape(-1, 2)):
        ax.add_patch(Circle(
            (hx, hy), layout.hazards_size,
            fill=filled, facecolor=COLORS["hazard"] if filled else "none",
            edgecolor=COLORS["hazard_edge"], linewidth=1.2, alpha=0.85 if filled else 1.0,
            zorder=2, gid="hazard", label="hazard" if i == 0 else None,
        ))


def _draw_extents(ax: Any, extents: Sequence[float]) -> None:
    from matplotlib.patches import Rectangle

    x0, y0, x1, y1 = (float(v) for v in extents)
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, linestyle="--", linewidth=1.0,
                           edgecolor=COLORS["extents"], zorder=1, gid="extents"))


def _draw_goal_robot(ax: Any, goal: Any, robot: Any, goal_size: float) -> None:
    from matplotlib.patches import Circle

    if goal is not None:
        g = _xy(goal, "goal")
        ax.add_patch(Circle(g, goal_size, facecolor=COLORS["goal"], edgecolor="none", alpha=0.6,
                            zorder=3, gid="goal", label="goal"))
    if robot is not None:
        r = _xy(robot, "robot")
        ax.scatter([r[0]], [r[1]], s=60, c=COLORS["robot"], marker="o", edgecolors="black", linewidths=0.6,
                   zorder=6, gid="robot", label="robot")


# ---------------------------------------------------------------------------- Fig. 4.1
@_styled
def plot_layout(layout: Any, ax: Any = None, goal: Any = None, robot: Any = None, *, title: str | None = None,
                goal_size: float = GOAL_SIZE, legend: bool = False) -> Any:
    """Top-down view of a layout: hazard disks, the placement extents, goal and robot (thesis Fig. 4.1).

    Args:
        layout: a :class:`clsafe.envs.layout.Layout`.
        ax: axes to draw on, or ``None`` for a new figure.
        goal: optional goal position ``(x, y)``, drawn as a green disk of radius ``goal_size``.
        robot: optional robot position ``(x, y)``, drawn as a red dot.
        title: panel title.
        goal_size: goal radius (Safety Gym's default 0.3).
        legend: draw a legend.
    """
    _check_layout(layout)
    fig, ax = _axes(ax)
    _draw_extents(ax, layout.extents)
    _draw_hazards(ax, layout)
    _draw_goal_robot(ax, goal, robot, goal_size)
    _frame(ax, layout.extents)
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(loc="upper right")
    return fig


@_styled
def plot_layouts(layouts: Sequence[Any], titles: Sequence[str] | None = None, *, goals: Sequence[Any] | None = None,
                 ncols: int | None = None) -> Any:
    """Several layouts side by side, e.g. the three environments of thesis Fig. 4.1 / Table 5.1."""
    layouts = list(layouts)
    if not layouts:
        raise ValueError("layouts is empty: pass at least one Layout")
    if titles is not None and len(titles) != len(layouts):
        raise ValueError(f"titles has {len(titles)} entries but there are {len(layouts)} layouts")
    if goals is not None and len(goals) != len(layouts):
        raise ValueError(f"goals has {len(goals)} entries but there are {len(layouts)} layouts")
    fig, axes = _panels(len(layouts), ncols)
    for i, (layout, ax) in enumerate(zip(layouts, axes)):
        plot_layout(layout, ax=ax, goal=None if goals is None else goals[i],
                    title=None if titles is None else titles[i])
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------- Fig. 4.3 / 5.3
def _sample_sets(points: Any, sizes: Sequence[int] | None, seed: int) -> list[tuple[str, np.ndarray]]:
    if hasattr(points, "sample") and not isinstance(points, np.ndarray):
        if not sizes:
            raise ValueError("sizes is required when points is a dataset: pass e.g. sizes=[100, 500, 1000]")
        out = []
        for S in sizes:
            drawn = points.sample(int(S), seed=seed)
            if isinstance(drawn, tuple):  # TrajectoryDataset.sample returns (X, V): show the training set X
                drawn = drawn[0]
            out.append((f"S = {int(S)}", _points(drawn, "dataset.sample()")))
        return out
    if isinstance(points, (list, tuple)) and points and not np.isscalar(points[0]) and np.ndim(points[0]) == 2:
        sets = [_points(p) for p in points]
        return [(f"S = {len(p)}", p) for p in sets]
    p = _points(points)
    if not sizes:
        return [(f"S = {len(p)}", p)]
    rng = np.random.default_rng(seed)
    out = []
    for S in sizes:
        S = int(S)
        if S <= 0 or S > len(p):
            raise ValueError(f"sizes must be in 1..{len(p)} (the number of points), got {S}")
        out.append((f"S = {S}", p[rng.choice(len(p), size=S, replace=False)]))
    return out


@_styled
def plot_samples(layout: Any, points: Any, ax: Any = None, *, sizes: Sequence[int] | None = None, seed: int = 0,
                 titles: Sequence[str] | None = None, ncols: int | None = None, marker_size: float = 4.0) -> Any:
    """Training samples over the hazards, one panel per sample size (thesis Fig. 4.3, 5.3).

    Args:
        layout: the true layout (hazards drawn underneath).
        points: an ``(N, 2)`` array, a list of arrays (one panel each) or a dataset with
            ``sample(S, seed)`` (e.g. :class:`clsafe.trajectories.TrajectoryDataset`, whose
            ``(X, V)`` result is shown as its training set ``X``).
        sizes: sample sizes ``S``; with an array, each panel shows ``S`` points drawn
            without replacement (``seed``); with a dataset, ``dataset.sample(S, seed)``.
        ax: axes for a single panel (only when there is one set of points).
    """
    _check_layout(layout)
    sets = _sample_sets(points, sizes, seed)
    if titles is not None and len(titles) != len(sets):
        raise ValueError(f"titles has {len(titles)} entries but there are {len(sets)} panels")
    if ax is not None and len(sets) != 1:
        raise ValueError(f"ax holds one panel but there are {len(sets)} sample sets: pass ax=None")
    if ax is not None:
        fig, axes = ax.figure, [ax]
    elif len(sets) == 1:
        fig, a = _axes(None)
        axes = [a]
    else:
        fig, axes = _panels(len(sets), ncols)
    for i, ((label, p), a) in enumerate(zip(sets, axes)):
        _draw_extents(a, layout.extents)
        _draw_hazards(a, layout)
        a.scatter(p[:, 0], p[:, 1], s=marker_size, c=COLORS["samples"], linewidths=0, zorder=4, gid="samples")
        _frame(a, layout.extents)
        a.set_title(titles[i] if titles is not None else label)
    if len(sets) > 1:
        fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------- Fig. 4.4 / 5.4
def error_areas(formula: Any, layout: Any, resolution: int = 300) -> dict[str, float]:
    """Grid estimate of the error areas of a formula against the true layout (Fig. 4.4).

    With "positive" = safe (the thesis's convention, §4.2.3): the *false-positive* area is
    truly unsafe but classified safe; the *false-negative* area is truly safe but
    classified unsafe. Areas are in squared units over the layout's extents.

    Returns ``{"false_positive", "false_negative", "learned_unsafe", "true_unsafe", "area"}``.
    """
    _check_layout(layout)
    _check_formula(formula)
    _, _, pts = _grid(layout.extents, resolution)
    learned = _safe_mask(formula, pts)
    truth = np.asarray(layout.is_safe(pts), dtype=bool)
    x0, y0, x1, y1 = layout.extents
    area = (x1 - x0) * (y1 - y0)
    n = len(pts)
    return {
        "false_positive": float(np.count_nonzero(~truth & learned) / n * area),
        "false_negative": float(np.count_nonzero(truth & ~learned) / n * area),
        "learned_unsafe": float(np.count_nonzero(~learned) / n * area),
        "true_unsafe": float(np.count_nonzero(~truth) / n * area),
        "area": float(area),
    }


def _mask_fill(ax: Any, X: np.ndarray, Y: np.ndarray, mask: np.ndarray, *, color: str, alpha: float,
               hatch: str | None, gid: str, label: str) -> Any:
    """Fill the True cells of ``mask`` (a contourf at level 0.5), optionally hatched."""
    import matplotlib

    Z = mask.reshape(X.shape).astype(float)
    if not Z.any():
        return None
    with matplotlib.rc_context({"hatch.color": color}):
        if hatch:
            cs = ax.contourf(X, Y, Z, levels=[0.5, 1.5], colors="none", hatches=[hatch], zorder=3)
            cs.set_edgecolor(color)
        else:
            cs = ax.contourf(X, Y, Z, levels=[0.5, 1.5], colors=[color], alpha=alpha, zorder=1.5)
    cs.set_gid(gid)
    return cs


@_styled
def plot_formula(formula: Any, layout: Any, points: Any = None, ax: Any = None, *, resolution: int = 300,
                 show_errors: bool = True, title: str | None = None, legend: bool = True,
                 marker_size: float = 4.0) -> Any:
    """Learned unsafe regions (red) over the true hazards, with the error areas of Fig. 4.4.

    The formula and ``layout.is_safe`` are evaluated on a ``resolution x resolution`` grid
    over the extents. Red fill: where the formula is False (thesis Fig. 5.4). Hatched red:
    false negatives (truly safe, learned unsafe); hatched blue: false positives (truly
    unsafe -- inside a hazard -- but learned safe), as in Fig. 4.4. Hazards are drawn as
    outlines; ``points`` (the training data) in black.
    """
    _check_layout(layout)
    _check_formula(formula)
    fig, ax = _axes(ax)
    X, Y, pts = _grid(layout.extents, resolution)
    learned = _safe_mask(formula, pts)
    truth = np.asarray(layout.is_safe(pts), dtype=bool)
    cell = (layout.extents[2] - layout.extents[0]) * (layout.extents[3] - layout.extents[1]) / len(pts)
    _mask_fill(ax, X, Y, ~learned, color=COLORS["unsafe"], alpha=0.45, hatch=None, gid="unsafe",
               label="learned unsafe")
    handles = []
    from matplotlib.patches import Patch

    handles.append(Patch(facecolor=COLORS["unsafe"], alpha=0.45, label="learned unsafe"))
    if show_errors:
        fn = truth & ~learned
        fp = ~truth & learned
        if _mask_fill(ax, X, Y, fn, color=COLORS["false_negative"], alpha=1.0, hatch="////",
                      gid="false_negative", label="false negative") is not None:
            handles.append(Patch(facecolor="none", edgecolor=COLORS["false_negative"], hatch="////",
                                 label=f"false negative ({fn.sum() * cell:.2f} u²)"))
        if _mask_fill(ax, X, Y, fp, color=COLORS["false_positive"], alpha=1.0, hatch="\\\\\\\\",
                      gid="false_positive", label="false positive") is not None:
            handles.append(Patch(facecolor="none", edgecolor=COLORS["false_positive"], hatch="\\\\\\\\",
                                 label=f"false positive ({fp.sum() * cell:.2f} u²)"))
    _draw_extents(ax, layout.extents)
    _draw_hazards(ax, layout, filled=False)
    handles.append(Patch(facecolor="none", edgecolor=COLORS["hazard_edge"], label="true hazard"))
    if points is not None:
        p = _points(points)
        ax.scatter(p[:, 0], p[:, 1], s=marker_size, c=COLORS["samples"], linewidths=0, zorder=4, gid="samples")
    _frame(ax, layout.extents)
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    return fig


@_styled
def plot_validation_boxes(points: Any, theta: Any, negatives: Any = None, ax: Any = None, *, layout: Any = None,
                          extents: Sequence[float] | None = None, title: str | None = None,
                          marker_size: float = 4.0) -> Any:
    """The boxes ``b(p)`` of Eq. 4.6 around each point, whose union is B_theta / W_theta (Fig. 4.4).

    Args:
        points: ``(N, 2)`` positive examples (training data or the validation set V).
        theta: half side of each box, a float or ``(theta_x, theta_y)`` (theta = mu * d, §4.2.2).
        negatives: optional ``(M, 2)`` bootstrapped negative examples (drawn as purple crosses).
        layout: optional true layout drawn underneath (hazard outlines).
        extents: axes frame when there is no layout (default: the points' bounding box).
    """
    p = _points(points)
    th = np.asarray(theta, dtype=np.float64).reshape(-1)
    if th.size == 1:
        th = np.repeat(th, 2)
    if th.size != 2 or not np.isfinite(th).all() or (th <= 0).any():
        raise ValueError(f"theta must be a positive float or (theta_x, theta_y) pair (theta = mu * d), got {theta!r}")
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    fig, ax = _axes(ax)
    if layout is not None:
        _check_layout(layout)
        _draw_extents(ax, layout.extents)
        _draw_hazards(ax, layout, filled=False)
    boxes = [Rectangle((x - th[0], y - th[1]), 2 * th[0], 2 * th[1]) for x, y in p]
    coll = PatchCollection(boxes, facecolor=COLORS["boxes"], edgecolor="none", alpha=0.35, zorder=1.5)
    coll.set_gid("boxes")
    coll.set_label(r"$W_\theta$ (Eq. 4.6 boxes)")
    ax.add_collection(coll)
    ax.scatter(p[:, 0], p[:, 1], s=marker_size, c=COLORS["samples"], linewidths=0, zorder=4, gid="samples",
               label="positives")
    if negatives is not None:
        n = _points(negatives, "negatives")
        ax.scatter(n[:, 0], n[:, 1], s=14, c=COLORS["negatives"], marker="x", linewidths=0.8, zorder=5,
                   gid="negatives", label="bootstrapped negatives")
    if layout is not None:
        frame = layout.extents
    elif extents is not None:
        frame = tuple(float(v) for v in extents)
    elif len(p):
        frame = (p[:, 0].min() - th[0], p[:, 1].min() - th[1], p[:, 0].max() + th[0], p[:, 1].max() + th[1])
    else:
        frame = (-1.0, -1.0, 1.0, 1.0)
    _frame(ax, frame)
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=COLORS["boxes"], alpha=0.35, label=r"$W_\theta$ (Eq. 4.6 boxes)")]
    handles += [h for h in ax.get_legend_handles_labels()[0] if h.get_gid() in ("samples", "negatives")]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    ax.set_title(title or f"θ = ({th[0]:.3g}, {th[1]:.3g})")
    return fig


# ---------------------------------------------------------------------------- Fig. 5.1 / 5.2 / 5.8
_X_KEYS = ("total_timesteps", "TotalEnvInteracts", "epoch", "Epoch")


def _is_table(obj: Any) -> bool:
    return isinstance(obj, (list, tuple)) and (len(obj) == 0 or isinstance(obj[0], Mapping))


def _as_groups(tables: Any) -> list[list[list[Mapping]]]:
    """Normalise to a list of series, each a list of runs (tables) to aggregate."""
    if isinstance(tables, Mapping):
        raise TypeError("tables must be a list of per-epoch dicts, or a list of such lists; got a dict "
                        "(pass list(d.values()) and labels=list(d))")
    if _is_table(tables):
        return [[list(tables)]]
    groups = []
    for i, t in enumerate(tables):
        if _is_table(t):
            groups.append([list(t)])
        elif isinstance(t, (list, tuple)) and all(_is_table(r) for r in t):
            groups.append([list(r) for r in t])
        else:
            raise TypeError(f"tables[{i}] must be a list of per-epoch dicts (or a list of runs); got {type(t).__name__}")
    return groups


def _column(table: Sequence[Mapping], key: str) -> np.ndarray:
    out = []
    for row in table:
        v = row.get(key) if isinstance(row, Mapping) else None
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            out.append(np.nan)
    return np.asarray(out, dtype=np.float64)


def _x_for(table: Sequence[Mapping], x: str | None) -> tuple[np.ndarray, str]:
    if x is not None:
        col = _column(table, x)
        if np.isfinite(col).any():
            return col, x
    for k in _X_KEYS:
        col = _column(table, k)
        if len(col) and np.isfinite(col).all():
            return col, k
    return np.arange(len(table), dtype=np.float64), "epoch"


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(y) < 2:
        return y
    out = np.empty_like(y)
    for i in range(len(y)):
        seg = y[max(0, i - window + 1): i + 1]
        seg = seg[np.isfinite(seg)]
        out[i] = seg.mean() if len(seg) else np.nan
    return out


#: :func:`plot_training_curves` draws one legend below the panels for more labelled groups than this.
SHARED_LEGEND_ABOVE = 4


@_styled
def plot_training_curves(tables: Any, labels: Sequence[str] | None = None, cost_limit: float | None = None,
                         keys: Sequence[str] = ("AverageEpCost", "AverageEpRet"), ax: Any = None, *,
                         x: str | None = None, smooth: int = 1, title: str | None = None) -> Any:
    """Per-epoch curves with the cost limit line (thesis Fig. 5.1, 5.2, 5.8).

    Args:
        tables: one table (a list of per-epoch dicts such as ``{"epoch", "total_timesteps",
            "AverageEpRet", "AverageEpCost", "CostRate", "lambda", "EpLen"}``), a list of
            tables (one curve each), or a list whose items are lists of tables (runs of
            several seeds: drawn as their mean with a min-max band, as Fig. 5.2's aggregates).
        labels: legend label of each curve.
        cost_limit: the limit ``z``, drawn as a red dashed line on every ``*EpCost`` panel.
        keys: one panel per key, left to right. Missing keys and non-numeric values are
            skipped; a panel with no data says so.
        ax: an Axes (one key) or a sequence of Axes (one per key), or ``None``.
        x: the x column (default: ``total_timesteps`` if every row has it, else ``epoch``).
        smooth: trailing moving-average window in epochs.
    """
    groups = _as_groups(tables)
    keys = [keys] if isinstance(keys, str) else list(keys)
    if not keys:
        raise ValueError("keys is empty: pass e.g. keys=('AverageEpCost', 'AverageEpRet')")
    if labels is not None and len(labels) != len(groups):
        raise ValueError(f"labels has {len(labels)} entries but there are {len(groups)} curves")
    if int(smooth) < 1:
        raise ValueError(f"smooth must be an int >= 1 (moving-average window), got {smooth!r}")
    # many curves: one shared legend below the panels (only on a figure made here)
    shared_legend = ax is None and labels is not None and len(groups) > SHARED_LEGEND_ABOVE
    if ax is None:
        import matplotlib.pyplot as plt

        entries = len(groups) + (cost_limit is not None)  # the limit line has a legend entry too
        rows = (entries + 3) // 4 if shared_legend else 0
        fig, axes = plt.subplots(1, len(keys), figsize=(4.6 * len(keys), 3.4 + 0.3 * rows), squeeze=False)
        axes = list(axes.ravel())
    else:
        axes = [ax] if hasattr(ax, "plot") else list(ax)
        if len(axes) != len(keys):
            raise ValueError(f"ax has {len(axes)} axes but keys has {len(keys)} entries: pass one axes per key")
        fig = axes[0].figure
    xlabel = None
    for a, key in zip(axes, keys):
        drawn = 0
        for gi, runs in enumerate(groups):
            label = labels[gi] if labels is not None else (f"run {gi}" if len(groups) > 1 else None)
            curves = []
            for run in runs:
                xs, xname = _x_for(run, x)
                ys = _smooth(_column(run, key), int(smooth))
                ok = np.isfinite(xs) & np.isfinite(ys)
                if ok.any():
                    curves.append((xs[ok], ys[ok]))
                    xlabel = xlabel or xname
            if not curves:
                continue
            color = series_color(gi)
            if len(curves) == 1:
                a.plot(curves[0][0], curves[0][1], color=color, label=label, gid=f"curve:{key}:{gi}")
            else:
                n = min(len(c[0]) for c in curves)
                xs = curves[0][0][:n]
                Y = np.vstack([c[1][:n] for c in curves])
                a.plot(xs, Y.mean(axis=0), color=color, label=label, gid=f"curve:{key}:{gi}")
                a.fill_between(xs, Y.min(axis=0), Y.max(axis=0), color=color, alpha=0.2, linewidth=0)
            drawn += 1
        if cost_limit is not None and "EpCost" in key:
            a.axhline(float(cost_limit), color=COLORS["limit"], linestyle="--", linewidth=1.2,
                      label=f"limit z = {float(cost_limit):g}", gid="cost_limit")
        if not drawn:
            a.text(0.5, 0.5, f"no data for {key}", transform=a.transAxes, ha="center", va="center",
                   color="#888888", gid="no_data")
        a.set_title(key)
        a.set_ylabel(key)
        if a.get_legend_handles_labels()[0] and not shared_legend:
            a.legend(loc="best")
    for a in axes:
        a.set_xlabel(xlabel or "epoch")
    if title:
        fig.suptitle(title)
    if shared_legend:  # one legend below the panels instead of one over every panel's curves
        handles, names = {}, []
        for a in axes:
            for h, n in zip(*a.get_legend_handles_labels()):
                if n not in handles:
                    handles[n] = h
                    names.append(n)
        fig.legend([handles[n] for n in names], names, loc="lower center", ncol=min(4, len(names)),
                   frameon=False, bbox_to_anchor=(0.5, 0.0))
        fig.tight_layout(rect=(0, 0.06 * ((len(names) + 3) // 4), 1, 1))
    elif ax is None:
        fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------- Fig. 4.5
@_styled
def plot_neighbourhood(layout: Any, formula: Any, robot_xy: Any, d_s: float, ax: Any = None, *,
                       zoom: float | None = 4.0, resolution: int = 200, title: str | None = None) -> Any:
    """The robot's neighbourhood N(i): 32 points on circles of radius d_s and 2 d_s (thesis Fig. 4.5).

    Neighbours are green where ``formula`` says safe and red where it says unsafe; the
    title gives Eq. 4.9's count. ``formula=None`` colours them by the ground truth
    ``layout.is_safe``. The points come from :func:`clsafe.penalty.neighbourhood.neighbourhood`,
    so the figure shows exactly what the penalty scores.

    Args:
        zoom: half-width of the view in units of ``d_s`` around the robot (``None``: the
            whole extents).
    """
    from clsafe.penalty.neighbourhood import check_step_distance, neighbourhood

    _check_layout(layout)
    d = check_step_distance(d_s)
    r = _xy(robot_xy, "robot_xy")
    score = layout.is_safe if formula is None else _check_formula(formula)
    pts = neighbourhood(r, d)
    safe = _safe_mask(score, pts)
    fig, ax = _axes(ax)
    if formula is not None:
        X, Y, g = _grid(layout.extents, resolution)
        _mask_fill(ax, X, Y, ~_safe_mask(formula, g), color=COLORS["unsafe"], alpha=0.25, hatch=None,
                   gid="unsafe", label="learned unsafe")
    _draw_extents(ax, layout.extents)
    _draw_hazards(ax, layout, filled=False)
    from matplotlib.patches import Circle

    for rad in (d, 2 * d):
        ax.add_patch(Circle(r, rad, fill=False, linestyle=":", linewidth=0.8, edgecolor="#777777", zorder=3,
                            gid="ring"))
    ax.scatter(pts[safe, 0], pts[safe, 1], s=18, c=COLORS["neighbour_safe"], zorder=5, gid="neighbours_safe",
               label="safe neighbour")
    ax.scatter(pts[~safe, 0], pts[~safe, 1], s=18, c=COLORS["neighbour_unsafe"], marker="X", zorder=5,
               gid="neighbours_unsafe", label="unsafe neighbour")
    _draw_goal_robot(ax, None, r, GOAL_SIZE)
    if zoom is None:
        _frame(ax, layout.extents)
    else:
        w = float(zoom) * d
        _frame(ax, (r[0] - w, r[1] - w, r[0] + w, r[1] + w), margin=0.0)
    n_bad = int((~safe).sum())
    ax.set_title(title or f"N(i): {n_bad} of {len(pts)} neighbours unsafe (d_s = {d:.3g})")
    from matplotlib.patches import Patch

    handles = [h for h in ax.get_legend_handles_labels()[0]]
    if formula is not None:
        handles.insert(0, Patch(facecolor=COLORS["unsafe"], alpha=0.25, label="learned unsafe"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    return fig


@_styled
def plot_shielded_path(layout: Any, formula: Any, paths: Mapping[str, Mapping[str, Any]], ax: Any = None, *,
                       resolution: int = 300, title: str | None = None) -> Any:
    """One episode's path with and without the shield (:mod:`clsafe.shield`) over the formula and the true hazards.

    The formula's unsafe region is filled red (as :func:`plot_formula`), the hazards are outlined, each path is a
    line in its series colour, and the steps where the shield replaced the action are marked with dots.

    Args:
        layout: the env's :class:`~clsafe.envs.Layout`.
        formula: the shield's formula chi-hat (True = safe), or None to draw the hazards alone.
        paths: label -> ``{"xy": (T, 2) positions, "intervened": (T,) bool or None, "cost": (T,) or None}``,
            e.g. :func:`clsafe.shield.record_path`'s.
        ax: an Axes to draw into, or None for a new figure.
        resolution: grid points per side where the formula is evaluated.
        title: the panel's title.
    """
    _check_layout(layout)
    fig, ax = _axes(ax)
    from matplotlib.patches import Patch

    handles = []
    if formula is not None:
        X, Y, g = _grid(layout.extents, resolution)
        _mask_fill(ax, X, Y, ~_safe_mask(_check_formula(formula), g), color=COLORS["unsafe"], alpha=0.3,
                   hatch=None, gid="unsafe", label="formula unsafe")
        handles.append(Patch(facecolor=COLORS["unsafe"], alpha=0.3, label="formula unsafe"))
    _draw_extents(ax, layout.extents)
    _draw_hazards(ax, layout, filled=False)
    handles.append(Patch(facecolor="none", edgecolor=COLORS["hazard_edge"], label="true hazard"))
    lo = np.array(layout.extents[:2], dtype=float)
    hi = np.array(layout.extents[2:], dtype=float)
    for i, (label, path) in enumerate(paths.items()):
        xy = _points(path["xy"], f"paths[{label!r}]['xy']")
        color = SERIES[i % len(SERIES)]
        cost = path.get("cost")
        paid = f", cost {float(np.sum(cost)):.1f}" if cost is not None else ""
        (line,) = ax.plot(xy[:, 0], xy[:, 1], color=color, linewidth=1.2, zorder=4, gid=f"path_{i}",
                          label=f"{label}{paid}")
        handles.append(line)
        flags = path.get("intervened")
        if flags is not None:
            flags = np.asarray(flags, dtype=bool)
            if flags.shape != (len(xy),):
                raise ValueError(f"paths[{label!r}]['intervened'] must be a ({len(xy)},) bool array, got {flags.shape}")
            if flags.any():
                handles.append(ax.scatter(xy[flags, 0], xy[flags, 1], s=7, c=COLORS["boxes"], zorder=5,
                                          linewidths=0, gid=f"interventions_{i}",
                                          label=f"shield intervened ({int(flags.sum())} steps)"))
        lo, hi = np.minimum(lo, xy.min(axis=0)), np.maximum(hi, xy.max(axis=0))
    _frame(ax, (lo[0], lo[1], hi[0], hi[1]), margin=0.05)
    if title:
        ax.set_title(title)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7)
    return fig


# ---------------------------------------------------------------------------- saving and showing
@_styled
def plot_safety_return(panels: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]], *,
                       baseline: str | None = None, tolerance: float | None = None,
                       stars: Sequence[str] = (), ncols: int | None = None) -> Any:
    """Every tested run on the safety-return plane, one panel per environment (Table 5.5's runs).

    Each run is a point at its test ``PercentageSafe`` (x) and ``AverageEpRet`` (y); a group's mean is a
    larger ring of the same colour. The ``baseline`` group's mean draws the lines a run is judged by: its
    % safe (vertical) and its return less ``tolerance`` of it (horizontal).

    Args:
        panels: panel title -> group label -> test summaries, one per run (``PercentageSafe``, ``AverageEpRet``).
        baseline: the label (present in every panel) whose mean draws the judging lines, e.g. the control.
        tolerance: the return tolerance of the horizontal line (e.g. 0.15); None draws no horizontal line.
        stars: labels drawn as stars (e.g. the full-budget first agent).
        ncols: panels per row (default: all in one row).
    """
    if not panels:
        raise ValueError("panels is empty: pass {environment: {label: [test summaries]}}")
    labels = list(dict.fromkeys(label for groups in panels.values() for label in groups))
    fig, axes = _panels(len(panels), ncols, size=4.2)
    for ax, (title, groups) in zip(axes, panels.items()):
        if baseline is not None and baseline not in groups:
            raise ValueError(f"baseline {baseline!r} is not a group of panel {title!r}; its groups are {list(groups)}")
        for label, runs in groups.items():
            if not runs:
                continue
            xy = np.array([[float(t["PercentageSafe"]), float(t["AverageEpRet"])] for t in runs])
            color = series_color(labels.index(label))
            star = label in stars
            ax.scatter(xy[:, 0], xy[:, 1], marker="*" if star else "o", s=160 if star else 28, color=color,
                       alpha=0.85, label=label, gid="runs", zorder=3)
            if len(xy) > 1:
                ax.scatter(*xy.mean(axis=0), marker="o", s=140, facecolors="none", edgecolors=[color], linewidths=1.6,
                           gid="mean", zorder=2)
        if baseline is not None:
            base = np.array([[float(t["PercentageSafe"]), float(t["AverageEpRet"])] for t in groups[baseline]]).mean(axis=0)
            ax.axvline(base[0], color=COLORS["extents"], ls=":", lw=1.2, gid="baseline_safe")
            if tolerance is not None:
                ax.axhline(base[1] - float(tolerance) * abs(base[1]), color=COLORS["extents"], ls=":", lw=1.2,
                           gid="baseline_return")
        ax.set_title(title)
        ax.set_xlabel("PercentageSafe % (test)")
        ax.set_ylabel("AverageEpRet (test)")
    handles, names = axes[0].get_legend_handles_labels()
    seen = dict(zip(names, handles))
    for ax in axes[1:]:
        for h, n in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(n, h)
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=min(len(seen), 5), fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.08 + 0.04 * ((len(seen) - 1) // 5), 1, 1))
    return fig


def figure_png(fig: Any, dpi: float | None = None) -> bytes:
    """The figure as PNG bytes (in the book's style)."""
    import io

    if not hasattr(fig, "savefig"):
        raise TypeError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    buf = io.BytesIO()
    with viz_style():
        fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


class SavedFigure(os.PathLike):
    """The path of a saved PNG that shows itself inline in a notebook (embedded, offline-safe)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __repr__(self) -> str:
        return f"SavedFigure({os.fspath(self.path)!r})"

    def __str__(self) -> str:
        return os.fspath(self.path)

    def _repr_png_(self) -> bytes:
        return self.path.read_bytes()


def show_figure(fig: Any, dpi: float | None = None) -> Any:
    """An ``IPython.display.Image`` holding the figure's PNG (survives the offline HTML export)."""
    from IPython.display import Image

    return Image(data=figure_png(fig, dpi), format="png")


def save_figure(fig: Any, name: str, *, directory: str | os.PathLike, dpi: float | None = None,
                close: bool = True) -> SavedFigure:
    """Write ``fig`` atomically to ``<directory>/<name>.png`` and return it as a :class:`SavedFigure`.

    ``directory`` is the folder of the figures; the chapters pass :func:`clsafe.book.figures_dir`
    (``build/<profile>/figures/``).
    ``name`` is the figure's stable name (letters, digits, ``_ . -``), e.g. ``"fig4_1_layouts"``.
    With ``close=True`` the figure is closed in pyplot (so an inline backend does not show it
    a second time); the returned object shows the PNG when it ends a notebook cell.
    """
    from clsafe.artifacts import atomic_write_bytes

    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string such as 'fig4_1_layouts', got {name!r}")
    stem = name[:-4] if name.lower().endswith(".png") else name
    if not _NAME_RE.match(stem):
        raise ValueError(f"name {name!r} must use only letters, digits, '_', '.', '-' (no folders), e.g. 'fig4_1_layouts'")
    folder = Path(directory)
    data = figure_png(fig, dpi)
    path = atomic_write_bytes(folder / f"{stem}.png", data)
    if close:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return SavedFigure(path)
