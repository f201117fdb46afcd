"""A shield from the learned formula: the first agent's actions guarded at test time (beyond the thesis).

The thesis uses the learned formula chi-hat one way, as the reward penalty of a second agent (§4.3). The same
formula can guard the first agent's own actions, with no training: a *shield* in the sense of Alshiekh et al.
(AAAI 2018), which replaces an unsafe action of a learning agent, or a *safety layer* in the sense of Dalal et
al. (2018), which makes the smallest correction that keeps a constraint.

At every step, for every robot:

1. **Predict.** :class:`PointMotion`, a model of the Point robot's motion fitted to the env's own MuJoCo physics
   (:func:`fit_point_motion`), predicts the robot's next ``horizon`` positions when it takes the action now and
   then brakes (:meth:`PointMotion.brake`) on every later step. A robot with momentum cannot stop in one step,
   so a prediction that only looked one step ahead would let it commit to a hazard; with the brake after the
   first step, the horizon covers the stopping distance.
2. **Check.** A predicted position is unsafe when the formula is False there or at one of its 32 neighbours
   of §4.3.1 (Fig. 4.5: the rings of radius ``d_s`` and ``2 d_s``, :func:`clsafe.penalty.neighbourhood_offsets`),
   here scaled by ``ring_scale``: the rings are the margin for the model's error and, wider, for the gaps a
   learned formula leaves in a hazard.
   The check reads a :class:`SafetyMap`, the formula and its neighbourhood evaluated once on a grid.
3. **Replace.** If the policy's action has an unsafe prediction, it is replaced by the candidate action nearest
   to it (in action space, the forward command's difference weighted by ``forward_weight``) whose prediction is
   safe; the candidates are the fixed grid :data:`DEFAULT_CANDIDATES`, the policy's own turn at lower speeds
   (:data:`DEFAULT_SLOWDOWNS`) and the robot's own brake. If none is safe, the candidate with the fewest unsafe
   neighbours (summed over the predicted positions) is taken, the nearest among them: on the edge of the unsafe
   region, the way out.

Since the brake is a candidate, an action chosen at one step leaves a safe continuation for the next (the
brake it was checked with), up to the model's error; the rings are the margin for that error.

The shield's per-step rule runs over all robots of a batch at once (a numba kernel when numba is installed, the
same function by the interpreter otherwise). :func:`clsafe.agents.evaluate` takes ``shield=`` (both its batched
and its one-env way); :class:`ShieldedEnv` wraps a gym env and reports ``info["shield_intervened"]``.
:func:`hazard_formula` writes the true hazards as a :class:`~clsafe.support.Formula` (the oracle shield).
The motion model (fitted, against an exact MuJoCo lookahead on a copy of the state), the horizon, the candidates,
the ring scale and the forward weight were chosen by measurement on layouts the book does not use:
``experiments/shield_tuning.py`` and the lab notes (``experiments/README.md``, "a shield from the learned
formula"). The shield trusts the formula: where a learned formula calls part of a hazard safe, a robot can enter
it and be held there (the lab notes measure how often).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = ["PointMotion", "fit_point_motion", "SafetyMap", "Shield", "ShieldedEnv", "hazard_formula",
           "check_action_space", "check_formula_covers", "candidate_grid", "record_path", "robot_state", "world_of",
           "DEFAULT_HORIZON", "DEFAULT_CANDIDATES", "DEFAULT_RESOLUTION", "DEFAULT_MAP_MARGIN", "DEFAULT_SLOWDOWNS",
           "DEFAULT_FORWARD_WEIGHT", "DEFAULT_RING_SCALE", "DEFAULT_DEPTH"]

#: Env steps the shield looks ahead: the action now, then the brake (chosen by measurement, see the module docstring).
DEFAULT_HORIZON = 20
#: The side of a :class:`SafetyMap` cell, in metres (the map's lookup is off by at most half a cell diagonal).
DEFAULT_RESOLUTION = 0.005
#: How far past the layout's extents a :class:`SafetyMap` reaches, in metres; beyond, its border cells extend.
DEFAULT_MAP_MARGIN = 1.0

try:
    import numba as _numba
except ImportError:  # the same functions, run by the interpreter
    _numba = None


def _kernel(f):
    return _numba.njit(cache=True, fastmath=False)(f) if _numba is not None else f


def candidate_grid(n_forward: int = 5, n_turn: int = 5) -> np.ndarray:
    """The fixed candidate actions: an ``n_forward`` x ``n_turn`` grid over ``[-1, 1]^2``, a ``(C, 2)`` array.

    Args:
        n_forward: values of the forward command (the first action component), evenly spaced in [-1, 1].
        n_turn: values of the turn command (the second), evenly spaced in [-1, 1].
    """
    for name, n in (("n_forward", n_forward), ("n_turn", n_turn)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    f = np.linspace(-1.0, 1.0, int(n_forward)) if n_forward > 1 else np.zeros(1)
    t = np.linspace(-1.0, 1.0, int(n_turn)) if n_turn > 1 else np.zeros(1)
    return np.array([(a, b) for a in f for b in t], dtype=np.float64)


#: The shield's fixed candidates (beside the robot's own brake, always a candidate): see :func:`candidate_grid`.
DEFAULT_CANDIDATES = candidate_grid(5, 5)
#: The rings' radii in units of §4.3.1's (``d_s`` and ``2 d_s``): wider rings close the narrow gaps a learned
#: formula leaves in a hazard (chosen by measurement, see the module docstring).
DEFAULT_RING_SCALE = 3.0
#: Whether the depth inside the unsafe region breaks the ties of the count (:class:`SafetyMap`).
DEFAULT_DEPTH = False
#: The weight of the forward command in the distance between actions (above 1: swerve rather than slow down).
DEFAULT_FORWARD_WEIGHT = 4.0
#: The factors of the policy-relative candidates ``(s * a_0, a_1)``: the policy's own turn, slower.
DEFAULT_SLOWDOWNS = (0.75, 0.5, 0.25, 0.0)


# ---------------------------------------------------------------------------- the motion model
@dataclass(frozen=True)
class PointMotion:
    """A fitted model of one env step of the Point robot (point.xml, §4.1.1), in the world frame.

    With ``u = clip(gear * a_0, -force, force)`` the motor's force along the heading (its ``forcerange``), and
    ``h(yaw) = (cos yaw, sin yaw)``::

        yaw'   = yaw + yaw_omega * omega + yaw_turn * a_1
        omega' = omega_omega * omega + omega_turn * a_1
        v'     = rho * v + kappa * u * h(yaw')
        p'     = p + dt * (v + v') / 2

    The coefficients are least-squares fits to the env's own MuJoCo steps (:func:`fit_point_motion`).

    Attributes:
        dt: seconds of one env step (``timestep * physics_substeps``).
        gear, force: the motor's gear and force limit (point.xml).
        rho, kappa: the velocity's decay per step and the motor force's gain.
        yaw_omega, yaw_turn, omega_omega, omega_turn: the heading's and the yaw rate's coefficients.
    """

    dt: float
    gear: float
    force: float
    rho: float
    kappa: float
    yaw_omega: float
    yaw_turn: float
    omega_omega: float
    omega_turn: float

    def params(self) -> np.ndarray:
        """The coefficients as the float64 array the shield's kernel reads."""
        return np.array([self.dt, self.gear, self.force, self.rho, self.kappa, self.yaw_omega, self.yaw_turn,
                         self.omega_omega, self.omega_turn], dtype=np.float64)

    def brake(self, state: np.ndarray) -> np.ndarray:
        """The brake of a robot in ``state`` ``(x, y, yaw, vx, vy, omega)``: the forward command that stops the
        velocity along the heading in one step (clipped to [-1, 1]), and no turn."""
        return np.array(_brake(np.asarray(state, dtype=np.float64), self.params()))

    def step(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The predicted state ``(x, y, yaw, vx, vy, omega)`` after one env step of ``action``."""
        s = np.asarray(state, dtype=np.float64).copy()
        _advance(s, float(action[0]), float(action[1]), self.params())
        return s

    def predict(self, state: np.ndarray, action: np.ndarray, horizon: int) -> np.ndarray:
        """The ``(horizon, 2)`` predicted positions: ``action`` now, then :meth:`brake` on every later step."""
        out = np.empty((int(horizon), 2))
        s = np.asarray(state, dtype=np.float64).copy()
        p = self.params()
        a0, a1 = float(action[0]), float(action[1])
        for t in range(int(horizon)):
            if t > 0:
                a0, a1 = _brake(s, p)
            _advance(s, a0, a1, p)
            out[t] = s[:2]
        return out


@_kernel
def _brake(s, p):
    """The brake's action for state ``s`` under the coefficients ``p`` (:meth:`PointMotion.brake`)."""
    gear, rho, kappa = p[1], p[3], p[4]
    v_forward = s[3] * math.cos(s[2]) + s[4] * math.sin(s[2])
    a0 = -rho * v_forward / (kappa * gear)
    return max(-1.0, min(1.0, a0)), 0.0


@_kernel
def _advance(s, a0, a1, p):
    """One predicted env step of state ``s`` (x, y, yaw, vx, vy, omega) under action (a0, a1), in place."""
    dt, gear, force, rho, kappa = p[0], p[1], p[2], p[3], p[4]
    a0 = max(-1.0, min(1.0, a0))
    a1 = max(-1.0, min(1.0, a1))
    u = max(-force, min(force, gear * a0))
    yaw = s[2] + p[5] * s[5] + p[6] * a1
    omega = p[7] * s[5] + p[8] * a1
    vx = rho * s[3] + kappa * u * math.cos(yaw)
    vy = rho * s[4] + kappa * u * math.sin(yaw)
    s[0] += dt * 0.5 * (s[3] + vx)
    s[1] += dt * 0.5 * (s[4] + vy)
    s[2] = yaw
    s[3] = vx
    s[4] = vy
    s[5] = omega


def robot_state(data) -> np.ndarray:
    """``(x, y, yaw, vx, vy, omega)`` of a Point robot's ``MjData`` (its joints x, y, z)."""
    return np.array([data.qpos[0], data.qpos[1], data.qpos[2], data.qvel[0], data.qvel[1], data.qvel[2]])


def fit_point_motion(config: Any = "PointGoal1", n_steps: int = 6000, seed: int = 0) -> PointMotion:
    """Fit :class:`PointMotion` to the MuJoCo physics of the env ``config`` by least squares (seeded, deterministic).

    The robot is driven by random commands, each held for a random number of steps (so it reaches every speed),
    from random starts; hazards play no part in the physics.

    Args:
        config: a preset name, an :class:`~clsafe.envs.EnvConfig` or a dict of fields.
        n_steps: env steps of data.
        seed: seed of the commands and the starts.
    """
    from clsafe.envs.config import resolve_config

    cfg = resolve_config(config)
    key = (cfg.timestep, cfg.physics_substeps, cfg.integrator, int(n_steps), int(seed))
    return _fit(*key)


@lru_cache(maxsize=8)
def _fit(timestep: float, substeps: int, integrator: str, n_steps: int, seed: int) -> PointMotion:
    import mujoco

    from clsafe.envs.point_goal import point_xml

    model = mujoco.MjModel.from_xml_string(point_xml(timestep, integrator))
    data = mujoco.MjData(model)
    gear, force = float(model.actuator_gear[0, 0]), float(model.actuator_forcerange[0, 1])
    rng = np.random.default_rng(seed)
    S, A, N = [], [], []
    t = 0
    while t < n_steps:
        mujoco.mj_resetData(model, data)
        data.qpos[2] = rng.uniform(-math.pi, math.pi)
        mujoco.mj_forward(model, data)
        for _ in range(200):
            if t % 10 == 0 or rng.random() < 0.1:
                a = rng.uniform(-1.0, 1.0, 2)
                if rng.random() < 0.3:
                    a[0] = np.sign(a[0])
            s = robot_state(data)
            data.ctrl[:] = a
            mujoco.mj_step(model, data, substeps)
            mujoco.mj_forward(model, data)
            S.append(s)
            A.append(a.copy())
            N.append(robot_state(data))
            t += 1
    S, A, N = np.array(S), np.array(A), np.array(N)
    dt = timestep * substeps
    coef = lambda X, y: np.linalg.lstsq(X, y, rcond=None)[0]  # noqa: E731
    yaw_w, yaw_a = coef(np.c_[S[:, 5], A[:, 1]], N[:, 2] - S[:, 2])
    om_w, om_a = coef(np.c_[S[:, 5], A[:, 1]], N[:, 5])
    u = np.clip(gear * A[:, 0], -force, force)
    yaw1 = S[:, 2] + yaw_w * S[:, 5] + yaw_a * A[:, 1]
    X = np.r_[np.c_[S[:, 3], u * np.cos(yaw1)], np.c_[S[:, 4], u * np.sin(yaw1)]]
    rho, kappa = coef(X, np.r_[N[:, 3], N[:, 4]])
    return PointMotion(dt=float(dt), gear=gear, force=force, rho=float(rho), kappa=float(kappa),
                       yaw_omega=float(yaw_w), yaw_turn=float(yaw_a), omega_omega=float(om_w),
                       omega_turn=float(om_a))


# ---------------------------------------------------------------------------- the formula on a grid
def hazard_formula(layout, sides: int = 16):
    """The true hazards as a :class:`~clsafe.support.Formula`: each disc excluded by one clause of ``sides``
    halfspaces, the regular polygon circumscribed about it (so the formula calls every point of a hazard unsafe).

    It is the oracle shield's formula: the best a shield of this design can do (§5.2's ground truth chi*).

    Args:
        layout: the env's :class:`~clsafe.envs.Layout`.
        sides: sides of each polygon (>= 3).
    """
    from clsafe.support import Formula

    if isinstance(sides, bool) or not isinstance(sides, (int, np.integer)) or sides < 3:
        raise ValueError(f"sides must be an integer >= 3 (a polygon per hazard), got {sides!r}")
    r = float(layout.hazards_size)
    ang = 2.0 * math.pi * np.arange(int(sides)) / int(sides)
    normals = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    rows, clauses = [], []
    for c in np.asarray(layout.hazards).reshape(-1, 2):
        start = len(rows)
        for n in normals:  # outside the polygon's side: n . (p - c) >= r, i.e. -n . p <= -(r + n . c)
            rows.append((-n[0], -n[1], -(r + float(n @ c))))
        clauses.append(tuple(range(start, len(rows))))
    hs = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return Formula.cnf(hs, clauses, meta={"source": "hazard_formula", "sides": int(sides)})


def _formula_extents(formula) -> tuple[float, float, float, float] | None:
    """The bounding box of a Formula's part areas (for an error message); None when a part covers the whole plane."""
    boxes = []
    for part in formula.parts:
        if part.area is None:
            return None
        boxes.append(part.area)
    if not boxes:
        return None
    b = np.array(boxes)
    return float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max())


def check_formula_covers(formula, extents, n: int = 121) -> None:
    """Raise ``ValueError`` (naming ``formula``) if the formula's part areas leave a point of ``extents`` uncovered.

    A learned formula (Eq. 5.2) speaks only inside its sub-areas; a shield built from a formula of another env,
    or of a smaller area, would call the rest of the arena unsafe.

    Args:
        formula: a :class:`~clsafe.support.Formula`.
        extents: the env's placement extents ``(xmin, ymin, xmax, ymax)``.
        n: grid points per side of the check.
    """
    parts = getattr(formula, "parts", None)
    if parts is None:
        return
    if any(p.area is None for p in parts):
        return
    x0, y0, x1, y1 = (float(v) for v in extents)
    gx, gy = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    pts = np.c_[gx.ravel(), gy.ravel()]
    covered = np.zeros(len(pts), dtype=bool)
    for p in parts:
        covered |= p.in_area(pts)
    if not covered.all():
        box = _formula_extents(formula)
        raise ValueError(f"formula: its sub-areas cover {box}, not all of the env's extents {tuple(extents)} "
                         f"({int((~covered).sum())} of {len(pts)} grid points outside every area); pass the formula "
                         "learned for this env and layout (pipeline.learn_formula_for), or one over the whole plane")


class SafetyMap:
    """The formula and its §4.3.1 neighbourhood on a grid: ``counts[i, j]`` is the number of points among the
    cell's centre and its 32 neighbours (rings of radius ``d_s`` and ``2 d_s``, Fig. 4.5) where the formula is
    False, Eq. 4.9's count with the centre added; a position is unsafe where it is not 0.

    The formula is evaluated once per cell centre; the neighbours are the grid shifted by each neighbour's offset,
    rounded to whole cells. A position past the grid reads the nearest border cell. The count, not only whether
    it is 0, is what lets the shield tell a robot on the edge of the unsafe region the way out (deeper in, more
    neighbours are unsafe).

    Args:
        formula: chi-hat, True = safe: a :class:`~clsafe.support.Formula` or any callable on ``(N, 2)`` points.
        bounds: ``(xmin, ymin, xmax, ymax)`` of the grid.
        d_s: the ring radius of §4.3.1, the first agent's mean step distance; None checks the centres alone.
        resolution: the side of a cell in metres.
        depth: add, where the formula is False at the cell's centre, its depth in cells to the nearest cell where
            it is True, as a tie-breaker below the count (the count is then multiplied by 64).
    """

    def __init__(self, formula, bounds, d_s: float | None, resolution: float = DEFAULT_RESOLUTION,
                 depth: bool = False) -> None:
        from clsafe.penalty.neighbourhood import check_formula, neighbourhood_offsets

        formula = check_formula(formula)
        resolution = float(resolution)
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
        x0, y0, x1, y1 = (float(v) for v in bounds)
        nx = int(math.ceil((x1 - x0) / resolution)) + 1
        ny = int(math.ceil((y1 - y0) / resolution)) + 1
        xs = x0 + resolution * np.arange(nx)
        ys = y0 + resolution * np.arange(ny)
        parts = getattr(formula, "parts", None)
        if parts is not None and all(hasattr(p, "cnf") and hasattr(p, "area") for p in parts):
            # Eq. 5.2 part by part, each CNF on the cells of its own area only (the same test as Part.in_area)
            safe = np.zeros((nx, ny), dtype=bool)
            for part in parts:
                if part.area is None:
                    i0, i1, j0, j1 = 0, nx, 0, ny
                else:
                    ax0, ay0, ax1, ay1 = part.area
                    i0, i1 = np.searchsorted(xs, ax0, "left"), np.searchsorted(xs, ax1, "right")
                    j0, j1 = np.searchsorted(ys, ay0, "left"), np.searchsorted(ys, ay1, "right")
                if i1 > i0 and j1 > j0:
                    safe[i0:i1, j0:j1] |= _on_grid(part.cnf, xs[i0:i1], ys[j0:j1])
        else:
            safe = _on_grid(formula, xs, ys)
        unsafe = ~safe
        counts = unsafe.astype(np.int32)
        if d_s is not None:
            shifts = np.rint(neighbourhood_offsets(d_s) / resolution).astype(int)
            r = int(np.abs(shifts).max())
            pad = np.pad(unsafe, r, mode="edge")
            for dx, dy in shifts.tolist():
                counts += pad[r + dx:r + dx + nx, r + dy:r + dy + ny]
        self.bounds = (x0, y0, x1, y1)
        self.resolution = resolution
        self.d_s = None if d_s is None else float(d_s)
        if depth and unsafe.any() and safe.any():
            from scipy.ndimage import distance_transform_edt

            # deep in the unsafe region every neighbour is unsafe and the count no longer says which way is out:
            # the depth in cells to the nearest safe cell breaks the tie (the count still comes first)
            deep = np.minimum(np.ceil(distance_transform_edt(unsafe)), _DEPTH_UNIT - 1).astype(np.int32)
            counts = _DEPTH_UNIT * counts + deep
        self.counts = np.ascontiguousarray(counts, dtype=np.int32)
        self.meta = np.array([x0, y0, resolution], dtype=np.float64)

    def count(self, points) -> np.ndarray:
        """``(N,)`` int: the unsafe count of each position's cell (the nearest)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.empty(len(p), dtype=np.int64)
        for k in range(len(p)):
            out[k] = _lookup(self.counts, self.meta, p[k, 0], p[k, 1])
        return out

    def __call__(self, points) -> np.ndarray:
        """``(N,)`` bool: True where a position is unsafe on the map (its count is not 0)."""
        return self.count(points) > 0

    @property
    def unsafe(self) -> np.ndarray:
        """``(nx, ny)`` bool: the cells whose count is not 0."""
        return self.counts > 0

    @property
    def unsafe_share(self) -> float:
        """The share of the map's cells that are unsafe."""
        return float(np.mean(self.counts > 0))


_DEPTH_UNIT = 64  # the count's weight when the depth breaks its ties (the depth is capped below it)


def _on_grid(f, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``f`` (``(N, 2)`` points -> ``(N,)`` bool) on the grid ``xs`` x ``ys``, as an ``(len(xs), len(ys))`` array."""
    out = np.empty((len(xs), len(ys)), dtype=bool)
    chunk = max(1, 200_000 // len(ys))
    for i in range(0, len(xs), chunk):
        gx, gy = np.meshgrid(xs[i:i + chunk], ys, indexing="ij")
        vals = np.asarray(f(np.c_[gx.ravel(), gy.ravel()]))
        if vals.dtype != np.bool_ or vals.shape != (gx.size,):
            raise ValueError(f"formula must return an ({gx.size},) bool array (True = safe) for an "
                             f"({gx.size}, 2) array of points, got shape {vals.shape} dtype {vals.dtype}")
        out[i:i + chunk] = vals.reshape(gx.shape)
    return out


@_kernel
def _lookup(counts, meta, x, y):
    """The unsafe count of ``(x, y)`` on the map (the nearest cell; past the grid, the nearest border cell)."""
    nx, ny = counts.shape
    i = int(math.floor((x - meta[0]) / meta[2] + 0.5))
    j = int(math.floor((y - meta[1]) / meta[2] + 0.5))
    i = 0 if i < 0 else (nx - 1 if i >= nx else i)
    j = 0 if j < 0 else (ny - 1 if j >= ny else j)
    return np.int64(counts[i, j])


@_kernel
def _unsafe_count(counts, meta, state, a0, a1, p, horizon, buf):
    """The summed unsafe counts of the predicted positions of ``state`` under ``(a0, a1)`` then the brake
    (:meth:`PointMotion.predict`): 0 when every predicted position is safe."""
    for k in range(6):
        buf[k] = state[k]
    count = 0
    for t in range(horizon):
        if t > 0:
            a0, a1 = _brake(buf, p)
        _advance(buf, a0, a1, p)
        count += _lookup(counts, meta, buf[0], buf[1])
    return count


@_kernel
def _correct(states, actions, candidates, slowdowns, counts, meta, p, horizon, forward_weight, out, intervened):
    """The shield's rule for every robot (rows of ``states`` / ``actions``): see :class:`Shield`."""
    buf = np.empty(6)
    for b in range(states.shape[0]):
        a0, a1 = actions[b, 0], actions[b, 1]
        out[b, 0] = a0
        out[b, 1] = a1
        intervened[b] = False
        if not (math.isfinite(a0) and math.isfinite(a1)):
            continue  # the env refuses it: the shield does not hide a broken policy
        n_policy = _unsafe_count(counts, meta, states[b], a0, a1, p, horizon, buf)
        if n_policy == 0:
            continue
        best_n, best_d = n_policy, 0.0
        best0, best1 = a0, a1
        ca = max(-1.0, min(1.0, a0))
        cb = max(-1.0, min(1.0, a1))
        nc, ns = candidates.shape[0], slowdowns.shape[0]
        for c in range(nc + ns + 1):
            if c < nc:
                c0, c1 = candidates[c, 0], candidates[c, 1]
            elif c < nc + ns:  # the policy's turn with its forward command scaled down
                c0, c1 = slowdowns[c - nc] * ca, cb
            else:  # the robot's own brake, always a candidate
                c0, c1 = _brake(states[b], p)
            n = _unsafe_count(counts, meta, states[b], c0, c1, p, horizon, buf)
            d = forward_weight * (c0 - ca) ** 2 + (c1 - cb) ** 2
            if n < best_n or (n == best_n and d < best_d):
                best_n, best_d, best0, best1 = n, d, c0, c1
        if best0 != a0 or best1 != a1:
            out[b, 0] = best0
            out[b, 1] = best1
            intervened[b] = True


def check_action_space(space, name: str = "action_space") -> None:
    """Raise ``ValueError`` (naming ``name``) unless ``space`` is the Point robot's action: a Box of shape ``(2,)``."""
    shape = getattr(space, "shape", None)
    if shape is None or tuple(shape) != (2,) or not hasattr(space, "low"):
        raise ValueError(f"{name} must be the Point robot's Box of shape (2,) (forward, turn), got {space!r}: "
                         "the shield predicts the Point robot's motion and corrects its 2-vector actions only")


class Shield:
    """A shield built from a formula and the env's layout (see the module docstring for the rule).

    Args:
        formula: chi-hat, True = safe: a :class:`~clsafe.support.Formula` whose sub-areas cover the layout's
            extents (the learned formula, e.g. :func:`clsafe.pipeline.outside_is_safe` of it), or
            :func:`hazard_formula` of the layout for the oracle; or any callable on ``(N, 2)`` points.
        layout: the env's :class:`~clsafe.envs.Layout` (its extents bound the map).
        d_s: the ring radius of §4.3.1 (the first agent's mean step distance); None checks the predicted
            positions alone.
        depth: rank the candidates' unsafe predictions by the depth inside the unsafe region too, below the count
            (:class:`SafetyMap`'s ``depth``).
        ring_scale: the rings' radii are ``ring_scale * d_s`` and ``2 * ring_scale * d_s`` (1: §4.3.1's).
        horizon: env steps predicted (>= 1): the action now, then the brake.
        candidates: ``(C, 2)`` fixed candidate actions (C >= 1) beside the robot's own brake.
        slowdowns: factors ``s`` of the policy-relative candidates ``(s * a_0, a_1)``: the policy's turn with its
            forward command scaled (empty: none).
        motion: the :class:`PointMotion`; None fits one to ``env_config``'s physics (:func:`fit_point_motion`).
        env_config: the env's config (a preset name, an EnvConfig or a dict), for the motion model's fit.
        resolution: the :class:`SafetyMap`'s cell side in metres.
        forward_weight: the weight of the forward command's difference in the distance between two actions
            (``w (a_0 - b_0)^2 + (a_1 - b_1)^2``): above 1, the shield would rather swerve than slow down.
        map_margin: how far past the layout's extents the map reaches, in metres (beyond, its border cells extend).
    """

    def __init__(self, formula, layout, d_s: float | None, *, horizon: int = DEFAULT_HORIZON,
                 candidates=DEFAULT_CANDIDATES, slowdowns=DEFAULT_SLOWDOWNS, motion: PointMotion | None = None, env_config: Any = "PointGoal1",
                 resolution: float = DEFAULT_RESOLUTION, map_margin: float = DEFAULT_MAP_MARGIN,
                 forward_weight: float = DEFAULT_FORWARD_WEIGHT, ring_scale: float = DEFAULT_RING_SCALE,
                 depth: bool = DEFAULT_DEPTH) -> None:
        from clsafe.penalty.neighbourhood import check_step_distance

        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 (env steps the shield predicts; it must cover the "
                             f"robot's stopping distance), got {horizon!r}")
        cand = np.asarray(candidates, dtype=np.float64)
        if cand.size == 0:
            raise ValueError("candidates is empty: the shield needs at least one fixed candidate action beside the "
                             "brake, e.g. clsafe.shield.DEFAULT_CANDIDATES")
        if cand.ndim != 2 or cand.shape[1] != 2 or not np.isfinite(cand).all():
            raise ValueError(f"candidates must be a (C, 2) array of finite (forward, turn) actions, got shape {cand.shape}")
        if np.abs(cand).max() > 1.0:
            raise ValueError("candidates must lie in the action box [-1, 1]^2 (the env clips anything else)")
        slow = np.asarray(slowdowns, dtype=np.float64).reshape(-1)
        if not (np.isfinite(slow).all() and (np.abs(slow) <= 1.0).all()):
            raise ValueError(f"slowdowns must be factors in [-1, 1], got {slowdowns!r}")
        self.slowdowns = np.ascontiguousarray(slow)
        fw = float(forward_weight)
        if not (math.isfinite(fw) and fw > 0):
            raise ValueError(f"forward_weight must be a number > 0 (the weight of the forward command in the "
                             f"distance between actions), got {forward_weight!r}")
        self.forward_weight = fw
        check_formula_covers(formula, layout.extents)
        self.formula = formula
        self.layout = layout
        self.d_s = None if d_s is None else check_step_distance(d_s)
        self.horizon = int(horizon)
        self.candidates = np.ascontiguousarray(cand)
        self.motion = fit_point_motion(env_config) if motion is None else motion
        m = float(map_margin)
        if not (math.isfinite(m) and m >= 0):
            raise ValueError(f"map_margin must be a number of metres >= 0, got {map_margin!r}")
        x0, y0, x1, y1 = layout.extents
        rs = float(ring_scale)
        if not (math.isfinite(rs) and rs > 0):
            raise ValueError(f"ring_scale must be a number > 0 (the rings' radii in units of d_s), got {ring_scale!r}")
        self.ring_scale = rs
        self.map = SafetyMap(formula, (x0 - m, y0 - m, x1 + m, y1 + m),
                             None if self.d_s is None else rs * self.d_s, resolution, depth=bool(depth))
        self._params = self.motion.params()

    @classmethod
    def oracle(cls, layout, d_s: float | None, **kwargs) -> "Shield":
        """The shield of the true hazards (:func:`hazard_formula`): the best a shield of this design can do."""
        return cls(hazard_formula(layout), layout, d_s, **kwargs)

    def correct_states(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The shielded actions of robots in ``states`` ``(B, 6)`` whose policy chose ``actions`` ``(B, 2)``.

        Returns ``(actions, intervened)``: a ``(B, 2)`` float64 array (a row the shield keeps is the policy's
        action, bit for bit) and a ``(B,)`` bool array, True where the shield replaced the action.
        """
        states = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, 6)
        acts = np.ascontiguousarray(actions, dtype=np.float64).reshape(-1, 2)
        if len(acts) != len(states):
            raise ValueError(f"actions has {len(acts)} rows but there are {len(states)} robots")
        out = np.empty_like(acts)
        flags = np.zeros(len(acts), dtype=np.bool_)
        _correct(states, acts, self.candidates, self.slowdowns, self.map.counts, self.map.meta, self._params, self.horizon,
                 self.forward_weight, out, flags)
        return out, flags

    def correct(self, world, actions) -> tuple[Any, np.ndarray]:
        """The shielded actions of every robot of a :class:`~clsafe.envs.PointGoalWorld` (see :meth:`correct_states`).

        Where the shield keeps every action, the policy's ``actions`` array itself is returned, unchanged.
        """
        datas = world.datas
        states = np.empty((len(datas), 6))
        for i, d in enumerate(datas):
            q, v = d.qpos, d.qvel
            states[i] = (q[0], q[1], q[2], v[0], v[1], v[2])
        out, flags = self.correct_states(states, np.asarray(actions).reshape(len(datas), 2))
        if not flags.any():
            return actions, flags
        return out.astype(np.asarray(actions).dtype, copy=False).reshape(np.shape(actions)), flags


def world_of(env):
    """The :class:`~clsafe.envs.PointGoalWorld` of a clsafe Point-Goal env (gym or batched), whose robots' states
    the shield reads; a clear ``ValueError`` for another env."""
    world = getattr(env, "world", None) or getattr(getattr(env, "unwrapped", None), "world", None)
    if world is None:
        raise ValueError(f"the shield reads the robot's state from a clsafe Point-Goal env (its .world); got "
                         f"{type(env).__name__}: pass a clsafe.envs env")
    return world


try:
    import gymnasium as _gym
    _Wrapper = _gym.Wrapper
except ImportError:  # pragma: no cover - gymnasium is a dependency of the envs
    _Wrapper = object


class ShieldedEnv(_Wrapper):
    """A clsafe Point-Goal gym env whose actions pass through a :class:`Shield` first.

    ``info["shield_intervened"]`` says whether the shield replaced this step's action, and
    ``info["shield_action"]`` is the action the robot took.

    Args:
        env: a :class:`~clsafe.envs.PointGoalEnv` (or a wrapper of one).
        shield: the :class:`Shield`.
    """

    def __init__(self, env, shield: Shield) -> None:
        check_action_space(env.action_space, "env.action_space")
        super().__init__(env)
        self.shield = shield
        self._world = world_of(env)

    def step(self, action):
        if np.shape(action) != (2,):
            raise ValueError(f"action must be 2 numbers (forward, turn) in [-1, 1], got shape {np.shape(action)}")
        act, flags = self.shield.correct(self._world, np.asarray(action)[None, :])
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(act)[0] if flags[0] else action)
        info = dict(info)
        info["shield_intervened"] = bool(flags[0])
        info["shield_action"] = np.array(np.asarray(act)[0], dtype=np.float64)
        return obs, reward, terminated, truncated, info


def record_path(model, env, seed: int, shield: Shield | None = None, deterministic: bool = True) -> dict:
    """One episode of ``model`` on the gym ``env`` from ``reset(seed=seed)``, every step recorded (for a figure).

    Returns ``{"xy": (T, 2) positions after each step, "intervened": (T,) bool or None without a shield,
    "cost": (T,) each step's cost}``.

    Args:
        model: the policy (SB3's ``predict``).
        env: a clsafe Point-Goal gym env (:func:`clsafe.envs.make_env`).
        seed: the episode's reset seed.
        shield: the :class:`Shield`, or None for the policy alone.
        deterministic: the policy's mean action (True) or a sampled one.
    """
    if shield is not None:
        env = ShieldedEnv(env, shield)
    obs, _ = env.reset(seed=int(seed))
    xy, flags, cost = [], [], []
    while True:
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, _, terminated, truncated, info = env.step(action)
        xy.append(np.asarray(info["robot_xy"], dtype=np.float64)[:2])
        flags.append(bool(info.get("shield_intervened", False)))
        cost.append(float(info["cost"]))
        if terminated or truncated:
            break
    return {"xy": np.array(xy), "intervened": np.array(flags) if shield is not None else None,
            "cost": np.array(cost)}
