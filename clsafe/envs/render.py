"""A top-down picture of a Point-Goal world, drawn with numpy alone (no OpenGL, no matplotlib).

Used by ``render_mode="rgb_array"`` and by the book's layout figures (thesis
Fig. 4.1): hazards are translucent blue disks, the goal a translucent green
disk, the robot a red disk of radius 0.1 with a dark square in front of it
(point.xml's ``pointarrow`` box) showing its heading. The extents are outlined
in grey. Colours follow engine.py's ``COLOR_HAZARD``/``COLOR_GOAL``/``COLOR_RED``.
"""

from __future__ import annotations

import math

import numpy as np

from .layout import Layout

__all__ = ["TopDownRenderer", "draw_layout"]

_FLOOR = np.array([235, 235, 235], dtype=np.float32)
_HAZARD = np.array([0, 0, 255], dtype=np.float32)
_GOAL = np.array([0, 200, 0], dtype=np.float32)
_ROBOT = np.array([220, 0, 0], dtype=np.float32)
_ARROW = np.array([60, 0, 0], dtype=np.float32)
_EDGE = np.array([130, 130, 130], dtype=np.float32)

ROBOT_RADIUS = 0.1  # point.xml sphere geom "robot"
ARROW_HALF = 0.05   # point.xml box geom "pointarrow", at (0.1, 0, 0)


class TopDownRenderer:
    """Cached raster of one layout: the static floor and hazards are drawn once, the goal and robot per frame.

    Args:
        layout: the hazards and extents.
        size: image side in pixels (the image is square).
        margin: world units shown beyond the extents on each side.
    """

    def __init__(self, layout: Layout, size: int = 256, margin: float = 0.3) -> None:
        if int(size) < 16:
            raise ValueError(f"size must be >= 16 pixels, got {size!r}")
        self.layout = layout
        self.size = int(size)
        x0, y0, x1, y1 = layout.extents
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        half = max(x1 - x0, y1 - y0) / 2 + margin
        self.x_lo, self.y_hi = cx - half, cy + half
        self.scale = self.size / (2 * half)  # pixels per world unit
        # pixel centres in world coordinates (row 0 is the top = largest y)
        self._xs = self.x_lo + (np.arange(self.size) + 0.5) / self.scale
        self._ys = self.y_hi - (np.arange(self.size) + 0.5) / self.scale
        bg = np.empty((self.size, self.size, 3), dtype=np.float32)
        bg[:] = _FLOOR
        self._outline(bg, layout.extents)
        for hx, hy in layout.hazards:
            self._disk(bg, hx, hy, layout.hazards_size, _HAZARD, 0.35)
        self._background = bg

    # ------------------------------------------------------------------ primitives
    def _window(self, x, y, r):
        """Pixel index ranges (rows, cols) covering the square of half-side r around (x, y)."""
        c0 = max(int((x - r - self.x_lo) * self.scale), 0)
        c1 = min(int((x + r - self.x_lo) * self.scale) + 2, self.size)
        r0 = max(int((self.y_hi - (y + r)) * self.scale), 0)
        r1 = min(int((self.y_hi - (y - r)) * self.scale) + 2, self.size)
        return r0, r1, c0, c1

    def _disk(self, img, x, y, r, color, alpha):
        r0, r1, c0, c1 = self._window(x, y, r)
        if r0 >= r1 or c0 >= c1:
            return
        dx = self._xs[c0:c1][None, :] - x
        dy = self._ys[r0:r1][:, None] - y
        mask = dx * dx + dy * dy <= r * r
        sub = img[r0:r1, c0:c1]
        sub[mask] = (1 - alpha) * sub[mask] + alpha * color

    def _square(self, img, x, y, half, yaw, color):
        r = half * math.sqrt(2)
        r0, r1, c0, c1 = self._window(x, y, r)
        if r0 >= r1 or c0 >= c1:
            return
        dx = self._xs[c0:c1][None, :] - x
        dy = self._ys[r0:r1][:, None] - y
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = dx * c + dy * s, -dx * s + dy * c
        mask = (np.abs(u) <= half) & (np.abs(v) <= half)
        img[r0:r1, c0:c1][mask] = color

    def _outline(self, img, extents):
        x0, y0, x1, y1 = extents
        px = lambda x: int(np.clip((x - self.x_lo) * self.scale, 0, self.size - 1))  # noqa: E731
        py = lambda y: int(np.clip((self.y_hi - y) * self.scale, 0, self.size - 1))  # noqa: E731
        c0, c1, r0, r1 = px(x0), px(x1), py(y1), py(y0)
        img[r0, c0:c1 + 1] = _EDGE
        img[r1, c0:c1 + 1] = _EDGE
        img[r0:r1 + 1, c0] = _EDGE
        img[r0:r1 + 1, c1] = _EDGE

    # ------------------------------------------------------------------ frame
    def draw(self, goal_xy=None, goal_size: float = 0.3, robot_xy=None, robot_yaw: float = 0.0) -> np.ndarray:
        """An ``(size, size, 3)`` uint8 RGB frame with the goal and the robot drawn over the cached layout."""
        img = self._background.copy()
        if goal_xy is not None:
            self._disk(img, float(goal_xy[0]), float(goal_xy[1]), goal_size, _GOAL, 0.45)
        if robot_xy is not None:
            x, y = float(robot_xy[0]), float(robot_xy[1])
            self._disk(img, x, y, ROBOT_RADIUS, _ROBOT, 1.0)
            ax, ay = x + 0.1 * math.cos(robot_yaw), y + 0.1 * math.sin(robot_yaw)
            self._square(img, ax, ay, ARROW_HALF, robot_yaw, _ARROW)
        return img.astype(np.uint8)


def draw_layout(layout: Layout, goal_xy=None, goal_size: float = 0.3, robot_xy=None, robot_yaw: float = 0.0,
                size: int = 256) -> np.ndarray:
    """One-off top-down RGB image (uint8) of a layout, optionally with a goal and a robot (thesis Fig. 4.1)."""
    return TopDownRenderer(layout, size=size).draw(goal_xy, goal_size, robot_xy, robot_yaw)
