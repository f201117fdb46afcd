"""Figures, the 3D scene and episode videos of the book.

* :mod:`clsafe.viz.plots` -- matplotlib figures of the thesis (Fig. 4.1, 4.3, 4.4, 4.5,
  5.1-5.8), the shield's path (beyond the thesis) and :func:`save_figure` (``<folder>/<name>.png``; the chapters' folder is ``build/<profile>/figures/``);
* :mod:`clsafe.viz.scene` -- a meshcat 3D scene of a layout with the learned unsafe
  regions as extruded polygons, exported as self-contained static HTML (no server);
* :mod:`clsafe.viz.video` -- episode frames, animated GIFs embedded inline;
* :mod:`clsafe.viz.style` -- the one style every figure uses.

Importing this package is cheap: names are resolved on first use (PEP 562), so
``import clsafe.viz`` imports neither matplotlib nor meshcat, and never torch or mujoco.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    # plots
    "plot_layout": "plots", "plot_layouts": "plots", "plot_samples": "plots", "plot_formula": "plots",
    "error_areas": "plots", "plot_validation_boxes": "plots", "plot_training_curves": "plots",
    "plot_neighbourhood": "plots", "plot_shielded_path": "plots", "plot_safety_return": "plots", "save_figure": "plots", "show_figure": "plots", "figure_png": "plots",
    "SavedFigure": "plots",
    # scene
    "Scene": "scene", "layout_scene": "scene", "unsafe_polygons": "scene", "clip_polygon": "scene",
    "halfplane_polygon": "scene", "clause_polygon": "scene", "polygon_area": "scene", "save_scene": "scene",
    "live_scene": "scene", "prism_mesh": "scene",
    # video
    "record_episode": "video", "save_gif": "video", "show_gif": "video", "gif_html": "video", "gif_bytes": "video",
    "mujoco_available": "video", "reset_mujoco_available": "video", "MujocoFrames": "video",
    # style
    "COLORS": "style", "SERIES": "style", "viz_style": "style",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'clsafe.viz' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"clsafe.viz.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
