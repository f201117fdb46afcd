"""The arithmetic of a Point-Goal step for N robots: Eq. 4.1, Eq. 4.2, the pseudo-lidar and the observation.

One set of kernels for both envs: :class:`~clsafe.envs.point_goal.PointGoalWorld` calls them, and the
gym env (one robot) and the batched VecEnv (N robots) are views of that world. They are numba
kernels (``njit``, ``fastmath=False``) when numba is installed and the same functions run by the
interpreter otherwise (:data:`HAVE_NUMBA`). ``PointGoalWorld(compiled=False)`` runs the Python source
(``py_func``) of :func:`observe`, :func:`step` and :func:`clip_actions` with numba installed too (the
helpers they call stay compiled), which is how the tests compare the two.

Exactness: the env's floats are those of its first implementation, on Python floats, whose ``math.hypot``
(since Python 3.10) is not the C library's: :func:`hypot` is CPython's algorithm operation for operation,
so every distance, and everything after it (the stored artifacts, the golden digests), is the float
``math.hypot`` gives. ``atan2`` and ``exp`` are the C library's, compiled or not. All kernels live in this
one file: numba's cache does not see a change in another file.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["HAVE_NUMBA", "hypot", "lidar_into", "observe", "step", "clip_actions", "set_ctrl", "gather"]

_TWO_PI = 2.0 * math.pi
_VELTKAMP = 134217729.0  # 2**27 + 1: Dekker's split of a double into two 26-bit halves

try:
    import numba as _numba
except ImportError:  # the same functions, run by the interpreter
    _numba = None

#: Whether the kernels are compiled (numba installed); compiled or not they give the same floats.
HAVE_NUMBA = _numba is not None


def _kernel(f):
    return _numba.njit(cache=True, fastmath=False)(f) if HAVE_NUMBA else f


@_kernel
def _two_prod(x, y):
    """Dekker's error-free product: ``x * y == hi + lo`` exactly."""
    t = x * _VELTKAMP
    xh = t - (t - x)
    xl = x - xh
    t = y * _VELTKAMP
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    hi = p + q
    return hi, p - hi + q + xl * yl


@_kernel
def hypot(x, y):
    """``math.hypot(x, y)`` of CPython >= 3.10 for two finite floats (``vector_norm`` in ``Modules/mathmodule.c``).

    Lossless scaling by a power of two, error-free squares and sums, one square root and one
    differential correction, in CPython's order (``tests/envs/test_vec_env.py`` compares them).
    """
    x, y = abs(x), abs(y)
    mx = x if x > y else y
    if mx == 0.0:
        return 0.0
    _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x * scale, y * scale):
        hi, lo = _two_prod(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_prod(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    frac1 += lo
    h = h + (s - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


if not HAVE_NUMBA:
    hypot = math.hypot  # noqa: F811 -- the interpreter has the reference itself, and it is faster there


@_kernel
def lidar_into(out, offset, ox, oy, rx, ry, c, s, nb, md, gain, alias):
    """Max-combine the pseudo-lidar of one object at ``(ox, oy)`` into ``out[offset:offset+nb]``.

    :func:`clsafe.envs.lidar.pseudo_lidar`'s bins (engine.py ``obs_lidar_pseudo``) for a robot at
    ``(rx, ry)`` whose heading has cosine ``c`` and sine ``s`` (``xmat[0, 0]``, ``xmat[1, 0]``);
    ``md`` is ``lidar_max_dist``, or negative for its ``None`` (``exp(-gain * d)`` readings).
    """
    bin_size = _TWO_PI / nb
    last = nb - 1
    dx = ox - rx
    dy = oy - ry
    ex = dx * c + dy * s        # world -> robot frame
    ey = dy * c - dx * s
    dist = hypot(ex, ey)
    if md < 0.0:
        sensor = math.exp(-gain * dist)
    elif dist < md:
        sensor = (md - dist) / md
    else:
        return  # reads 0 everywhere: nothing to max in
    angle = math.atan2(ey, ex)
    if angle < 0.0:  # == angle % (2 pi) for atan2's range (-pi, pi]
        angle += _TWO_PI
    b = int(angle / bin_size)
    if b > last:  # angle == 2 pi by round-off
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


@_kernel
def observe(pos, mat, sens, goal, hx, hy, fp, ip, dist_out, cost_out, obs_out):
    """Robot-goal distance, cost (Eq. 4.2) and flat float32 observation of every row of ``pos``.

    The cost sums ``H_c (H_s - gamma_h)`` over the hazards with ``gamma_h <= H_s`` in hazard order (or
    its 0/1 indicator); the observation is Safety Gym's sorted-key layout (:func:`~clsafe.envs.point_goal.obs_layout`):
    the accelerometer, gyro, magnetometer and velocimeter from ``sens`` (MuJoCo's sensor order) and
    the goal and hazard lidars. ``fp`` / ``ip``: the config's constants (``PointGoalWorld`` packs them).
    """
    hs, hc, md, gain = fp[0], fp[1], fp[2], fp[3]
    nb, goal_off, haz_off, gyro_off, mag_off = ip[0], ip[1], ip[2], ip[3], ip[4]
    indicator, alias = ip[6] != 0, ip[7] != 0
    width = obs_out.shape[1]
    out = np.zeros(width)
    for r in range(pos.shape[0]):
        rx, ry = pos[r, 0], pos[r, 1]
        gx, gy = goal[r, 0], goal[r, 1]
        dist_out[r] = hypot(gx - rx, gy - ry)
        cost = 0.0
        for k in range(hx.shape[0]):
            g = hypot(hx[k] - rx, hy[k] - ry)
            if g <= hs:
                cost += hc * (hs - g)
        if indicator:
            cost = 1.0 if cost > 0.0 else 0.0
        cost_out[r] = cost
        out[:] = 0.0
        c, s = mat[r, 0], mat[r, 3]
        lidar_into(out, goal_off, gx, gy, rx, ry, c, s, nb, md, gain, alias)
        for k in range(hx.shape[0]):
            lidar_into(out, haz_off, hx[k], hy[k], rx, ry, c, s, nb, md, gain, alias)
        for j in range(3):  # sensordata: accelerometer 0:3, velocimeter 3:6, gyro 6:9, magnetometer 9:12
            out[j] = sens[r, j]
            out[gyro_off + j] = sens[r, 6 + j]
            out[mag_off + j] = sens[r, 9 + j]
            out[mag_off + 3 + j] = sens[r, 3 + j]
        for j in range(width):
            obs_out[r, j] = np.float32(out[j])


@_kernel
def step(pos, mat, sens, goal, last_dist, steps, hx, hy, fp, ip, obs_out, f_out, b_out, xy_out, g_out):
    """The physics-free part of a step for every robot; returns how many met their goal.

    Eq. 4.1's dense reward ``R_d (delta(i-1) - delta(i))``, clipped to ``±reward_clip`` (engine.py
    ``reward()``), the goal test ``delta(i) <= goal_size``, Eq. 4.2 and the observations
    (:func:`observe`), the step count and ``steps >= num_steps``; ``last_dist`` and ``steps`` are
    updated in place. ``f_out`` columns: cost, reward; ``b_out`` columns: goal met, out of steps;
    ``xy_out`` / ``g_out``: robot and goal xy.
    """
    rd, clip, goal_size = fp[4], fp[5], fp[6]
    num_steps = ip[5]
    n = pos.shape[0]
    dist = np.empty(n)
    cost = np.empty(n)
    observe(pos, mat, sens, goal, hx, hy, fp, ip, dist, cost, obs_out)
    n_met = 0
    for r in range(n):
        reward = (last_dist[r] - dist[r]) * rd
        last_dist[r] = dist[r]
        if clip >= 0.0 and not (-clip < reward < clip):
            reward = max(-clip, min(clip, reward))
        met = dist[r] <= goal_size
        b_out[r, 0] = met
        if met:
            n_met += 1
        f_out[r, 0] = cost[r]
        f_out[r, 1] = reward
        steps[r] += 1
        b_out[r, 1] = steps[r] >= num_steps
        xy_out[r, 0] = pos[r, 0]
        xy_out[r, 1] = pos[r, 1]
        g_out[r, 0] = goal[r, 0]
        g_out[r, 1] = goal[r, 1]
    return n_met


@_kernel
def clip_actions(actions, out):
    """Clip to [-1, 1] into ``out`` (engine.py clips to ctrlrange); False, writing nothing, if any is not finite."""
    n = actions.shape[0]
    for r in range(n):
        for j in range(2):
            if not np.isfinite(actions[r, j]):
                return False
    for r in range(n):
        for j in range(2):
            v = np.float64(actions[r, j])
            out[r, j] = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
    return True


if HAVE_NUMBA:
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def _as_pointer(typingctx, address):
        """An integer address as a ``void*``, for ``numba.carray`` (the MjData buffers never move)."""
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], _cgutils.voidptr_t)

        return _numba.types.voidptr(address), codegen

    @_kernel
    def set_ctrl(ptrs, actions):
        """Write each robot's (already clipped) action into its ``d.ctrl`` (``ptrs[:, 0]``)."""
        for r in range(ptrs.shape[0]):
            ctrl = _numba.carray(_as_pointer(ptrs[r, 0]), (2,), np.float64)
            ctrl[0] = actions[r, 0]
            ctrl[1] = actions[r, 1]

    @_kernel
    def gather(ptrs, pos, mat, sens):
        """Copy ``d.xpos[1]``, ``d.xmat[1]`` and ``d.sensordata`` of every robot (``ptrs[:, 1:4]``) into the batch arrays."""
        for r in range(ptrs.shape[0]):
            xpos = _numba.carray(_as_pointer(ptrs[r, 1]), (3,), np.float64)
            xmat = _numba.carray(_as_pointer(ptrs[r, 2]), (9,), np.float64)
            sd = _numba.carray(_as_pointer(ptrs[r, 3]), (12,), np.float64)
            for j in range(3):
                pos[r, j] = xpos[j]
            for j in range(9):
                mat[r, j] = xmat[j]
            for j in range(12):
                sens[r, j] = sd[j]
else:
    set_ctrl = gather = None
