"""Safety Gym's pseudo-lidar (``Engine.obs_lidar_pseudo`` in openai/safety-gym ``safety_gym/envs/engine.py``).

The lidar is ``num_bins`` bins dividing the full circle around the robot, in the
robot's own frame: bin ``b`` covers egocentric angles ``[b, b+1) * 2*pi/num_bins``
counter-clockwise from the robot's heading (its body x axis). For each object at
egocentric ``(x, y)``, with distance ``d`` and angle ``a = atan2(y, x) mod 2*pi``:

* ``bin = int(a / bin_size)`` reads ``sensor = max(0, D - d) / D`` (``D = max_dist``;
  with ``max_dist=None`` it reads ``exp(-exp_gain * d)``);
* with aliasing, ``alias = (a - bin * bin_size) / bin_size`` and the next bin reads
  ``alias * sensor``, the previous bin ``(1 - alias) * sensor``;
* every bin keeps the maximum over objects, so close objects occlude far ones and
  an empty bin reads 0.

:func:`pseudo_lidar` is the readable reference (used by the tests and anyone who
wants lidar readings for a pose); the envs' hot path is the same arithmetic as a
kernel, :func:`clsafe.envs.kernels.lidar_into`, one object at a time.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pseudo_lidar"]

_TWO_PI = 2.0 * math.pi


def pseudo_lidar(positions, robot_xy, robot_yaw: float, num_bins: int = 16, max_dist: float | None = 3.0,
                 exp_gain: float = 1.0, alias: bool = True) -> np.ndarray:
    """Pseudo-lidar readings ``(num_bins,)`` of ``positions`` ``(K, 2)`` seen from a robot at ``robot_xy``, heading ``robot_yaw``.

    A direct transcription of engine.py ``obs_lidar_pseudo`` (egocentric vector,
    bin, sensor, aliasing; see the module docstring). Pure numpy.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(robot_yaw), math.sin(robot_yaw)
    obs = np.zeros(num_bins)
    bin_size = _TWO_PI / num_bins
    for p in pos:
        dx, dy = p[0] - robot_xy[0], p[1] - robot_xy[1]
        ex, ey = dx * c + dy * s, -dx * s + dy * c          # world -> robot frame (vec @ robot_mat)
        dist = math.hypot(ex, ey)
        angle = math.atan2(ey, ex) % _TWO_PI
        b = min(int(angle / bin_size), num_bins - 1)       # guard: angle == 2*pi by round-off
        sensor = math.exp(-exp_gain * dist) if max_dist is None else max(0.0, max_dist - dist) / max_dist
        obs[b] = max(obs[b], sensor)
        if alias:
            a = min(max((angle - b * bin_size) / bin_size, 0.0), 1.0)
            obs[(b + 1) % num_bins] = max(obs[(b + 1) % num_bins], a * sensor)
            obs[(b - 1) % num_bins] = max(obs[(b - 1) % num_bins], (1.0 - a) * sensor)
    return obs
