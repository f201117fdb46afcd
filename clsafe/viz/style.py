"""One look for every figure of the book: colours, rcParams and a context manager.

Every helper of :mod:`clsafe.viz.plots` draws inside :func:`viz_style`, so the
chapters' figures share fonts, sizes and the colour code below. The colour code
follows the thesis's figures:

* hazards are the dark blue-grey disks of Safety Gym's top-down view (Fig. 4.1);
* the learned unsafe region is red and the safe region green (Fig. 4.3, 5.4);
* the false-negative area is hatched red and the false-positive area hatched blue
  (Fig. 4.4: "the red dashed area represents the false negative error, while the
  blue dashed area identifies the false positive error");
* the first agent is blue, the agent with prior knowledge orange, and the cost limit
  a red dashed line (Fig. 5.8).

Only the standard library is imported here; matplotlib is imported when
:func:`viz_style` is entered.

Defined for chapter 01, "The environment".
"""

from __future__ import annotations

import contextlib
from typing import Iterator

__all__ = ["COLORS", "SERIES", "RC", "FIGSIZE", "viz_style", "series_color"]

COLORS: dict[str, str] = {
    "hazard": "#3b4a6b",        # Safety Gym's hazards (Fig. 4.1)
    "hazard_edge": "#1f2a40",
    "extents": "#555555",       # placement_extents box
    "floor": "#f4f1ea",
    "safe": "#6abf69",          # region satisfied by chi-hat (Fig. 4.3)
    "unsafe": "#d62728",        # region where chi-hat is False (Fig. 4.3, 5.4)
    "false_negative": "#d62728",  # truly safe, learned unsafe (Fig. 4.4, red hatch)
    "false_positive": "#1f5fbf",  # truly unsafe, learned safe (Fig. 4.4, blue hatch)
    "boxes": "#ff9f1c",         # W_theta, union of the Eq. 4.6 boxes (Fig. 4.4, orange)
    "negatives": "#7b2cbf",     # bootstrapped negative examples
    "samples": "#111111",       # training data, black as in Fig. 5.4
    "trajectory": "#2a7ab0",
    "goal": "#2ca02c",          # the green goal cylinder (Fig. 4.1)
    "robot": "#d62728",         # the red Point robot (Fig. 4.1)
    "neighbour_safe": "#2ca02c",
    "neighbour_unsafe": "#d62728",
    "limit": "#d62728",         # cost limit z (Fig. 5.8, red dashed)
}

SERIES: tuple[str, ...] = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#17becf")
"""Line colours of training curves, in order (first agent blue, second agent orange)."""

FIGSIZE: tuple[float, float] = (4.8, 4.8)
"""Size in inches of one square top-down panel."""

RC: dict[str, object] = {
    "figure.dpi": 100,
    "savefig.dpi": 120,
    "savefig.bbox": "tight",
    "figure.facecolor": "white",
    "axes.facecolor": "white",
    "axes.grid": False,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "lines.linewidth": 1.6,
    "font.family": "DejaVu Sans",
    "hatch.linewidth": 0.8,
    "image.interpolation": "nearest",
}
"""rcParams applied by :func:`viz_style` (DejaVu Sans ships with matplotlib, so no font lookup)."""


def series_color(i: int) -> str:
    """The ``i``-th colour of :data:`SERIES` (cycled)."""
    return SERIES[int(i) % len(SERIES)]


@contextlib.contextmanager
def viz_style(**overrides: object) -> Iterator[None]:
    """Apply :data:`RC` (plus ``overrides``) for the duration of the block.

    Example::

        with viz_style():
            fig, ax = plt.subplots()
    """
    import matplotlib

    rc = dict(RC)
    rc.update(overrides)
    with matplotlib.rc_context(rc):
        yield
