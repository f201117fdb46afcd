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
wants lidar readings for a pose); :func:`lidar_into` is the same arithmetic on
plain Python floats, which for a handful of objects is several times faster
than numpy calls on tiny arrays -- it is the env's hot path.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pseudo_lidar", "lidar_into"]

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


def lidar_into(out: list, offset: int, xs, ys, rx: float, ry: float, c: float, s: float,
               num_bins: int, max_dist: float | None, exp_gain: float, alias: bool,
               _hypot=math.hypot, _atan2=math.atan2, _exp=math.exp) -> None:
    """Add the pseudo-lidar of objects ``(xs[k], ys[k])`` into ``out[offset:offset+num_bins]`` (max-combine).

    ``c, s`` are the robot's heading cosine and sine (``xmat[0,0]`` and ``xmat[1,0]``).
    ``out`` must hold zeros (or earlier readings of the same group) in that range.
    Same arithmetic as :func:`pseudo_lidar`, on Python floats (the math functions
    are bound as default arguments to skip global lookups on the hot path).
    """
    bin_size = _TWO_PI / num_bins
    last = num_bins - 1
    for k in range(len(xs)):
        dx = xs[k] - rx
        dy = ys[k] - ry
        ex = dx * c + dy * s
        ey = dy * c - dx * s
        dist = _hypot(ex, ey)
        if max_dist is None:
            sensor = _exp(-exp_gain * dist)
        elif dist < max_dist:
            sensor = (max_dist - dist) / max_dist
        else:
            continue  # reads 0 everywhere: nothing to max in
        angle = _atan2(ey, ex)
        if angle < 0.0:  # == angle % (2 pi) for atan2's range (-pi, pi]
            angle += _TWO_PI
        b = int(angle / bin_size)
        if b > last:  # angle == 2*pi by round-off
            b = last
        i = offset + b
        if sensor > out[i]:
            out[i] = sensor
        if alias:
            a = (angle - b * bin_size) / bin_size
            if a < 0.0:
                a = 0.0
            elif a > 1.0:
                a = 1.0
            i = offset + (b + 1 if b < last else 0)
            v = a * sensor
            if v > out[i]:
                out[i] = v
            i = offset + (b - 1 if b > 0 else last)
            v = (1.0 - a) * sensor
            if v > out[i]:
                out[i] = v
