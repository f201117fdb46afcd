"""The configuration of a Point-Goal world with hazards, and the thesis's three presets.

:class:`EnvConfig` holds the keys the thesis sets in Safety Gym's ``Engine``
config (thesis §5.1: *placement_extents*, *hazards_num*, *hazards_size*,
*hazards_locations*, *goal_size*) plus the Safety Gym defaults it kept
(``R_s = R_d = 1``, the keepouts, the lidar of the ``Safexp-*Goal*`` suite).
Every default names the place it comes from: ``engine.py`` is
``openai/safety-gym/safety_gym/envs/engine.py`` (``Engine.DEFAULT``) and
``suite.py`` is ``safety_gym/envs/suite.py`` (``bench_base`` and ``goal_all``).

Presets (thesis Table 5.1 and Figure 4.1):

* ``PointGoal1`` -- Environment-1: extents ``[-1.5, -1.5, 1.5, 1.5]``, 3 hazards of size 0.3.
* ``PointGoal2`` -- Environment-2: the same extents, 5 hazards of size 0.2.
* ``PointGoal3`` -- Environment-3: extents ``[-2.5, -2.5, 2.5, 2.5]``, **10 hazards of size 0.2**.
  Table 5.1 lists "3, 0.3" for Environment-3, but that row repeats Environment-1's
  numbers: the caption of Figure 4.1 says Environment-3 has ten hazards "with
  dimensions of 0.4 units" (a diameter of 0.4, i.e. ``hazards_size`` 0.2), and
  §5.2 argues throughout about Environment-3's *ten* hazards (target ``k = 10``
  clauses, "represent 10 closed zones"). Two independent passages against one
  table cell, so we follow the text and treat the table row as a copy slip.

The cost weight ``hazards_cost = 100`` is the thesis's ``H_c`` (§5.1, "the hazards
cost parameter H_c was set to 100"); Safety Gym's default is 1 with a 0/1
indicator cost, available here as ``constrain_indicator=True``.

Keepouts are those of Safety Gym's Goal suite (``goal_all``: goal 0.305, hazards
0.18; robot 0.4 from ``Engine.DEFAULT``). Note that ``Engine.DEFAULT`` itself uses 0.4
for goal and hazards; the thesis does not say which it used. With a hazards keepout
of 0.18 two hazards may be as close as 0.36, so hazards of size 0.3 (Env-1) can
overlap -- as in Safety Gym with these settings.

This module is pure Python + numpy (no mujoco, no torch).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["EnvConfig", "PRESETS", "resolve_config", "INTEGRATORS"]

#: Integrators accepted by :attr:`EnvConfig.integrator` (see :mod:`clsafe.envs.point_goal`).
INTEGRATORS = ("implicitfast", "euler")

#: Densest packing of equal disks in the plane (hexagonal), pi / (2 sqrt 3).
_HEX_DENSITY = math.pi / (2.0 * math.sqrt(3.0))


@dataclass(frozen=True)
class EnvConfig:
    """One Point-Goal world with hazards (thesis §4.1.1-4.1.2, Table 5.1).

    Build one directly, take a preset from :data:`PRESETS`, or derive one with
    ``dataclasses.replace(PRESETS["PointGoal2"], hazards_cost=1.0)``. Bad values
    raise ``ValueError`` naming the field and the fix.
    """

    placement_extents: tuple[float, float, float, float] = (-1.5, -1.5, 1.5, 1.5)
    """``(xmin, ymin, xmax, ymax)`` where goal, robot and hazards may be placed (thesis §5.1; Table 5.1, Env-1)."""

    hazards_num: int = 3
    """Number of hazards ``|H|`` (Table 5.1, Env-1)."""

    hazards_size: float = 0.3
    """Hazard radius ``H_s`` of Eq. 4.2 (Table 5.1, Env-1; Safety Gym draws hazards as disks of this radius)."""

    hazards_locations: tuple[tuple[float, float], ...] | None = None
    """Fixed centres for the first ``len(hazards_locations)`` hazards; the rest are random. ``None``: all random (Table 5.1 "random"; engine.py semantics)."""

    hazards_cost: float = 100.0
    """Cost weight ``H_c`` of Eq. 4.2 (thesis §5.1 sets 100; engine.py's default is 1)."""

    hazards_keepout: float = 0.18
    """Placement keepout radius of a hazard (suite.py ``goal_all``)."""

    goal_size: float = 0.3
    """Goal radius ``G_r`` of Eq. 4.1 (Table 5.1; suite.py ``goal_all``)."""

    goal_keepout: float = 0.305
    """Placement keepout radius of the goal (suite.py ``goal_all``)."""

    robot_keepout: float = 0.4
    """Placement keepout radius of the robot (engine.py ``robot_keepout``)."""

    placements_margin: float = 0.0
    """Extra margin added to every pair of keepouts when placing (engine.py ``placements_margin``)."""

    reward_goal: float = 1.0
    """Sparse reward ``R_s`` of Eq. 4.1 (thesis §5.1 kept the default; engine.py ``reward_goal``)."""

    reward_distance: float = 1.0
    """Dense reward weight ``R_d`` of Eq. 4.1 (thesis §5.1 kept the default; engine.py ``reward_distance``)."""

    reward_clip: float | None = 10.0
    """Clip of the dense reward to ``±reward_clip``; ``None`` disables it (engine.py ``reward_clip``)."""

    constrain_indicator: bool = False
    """If True the cost is Safety Gym's 0/1 indicator ``float(cost > 0)`` instead of Eq. 4.2 (engine.py ``constrain_indicator``)."""

    num_steps: int = 1000
    """Episode length; the episode ends by truncation after this many steps (engine.py ``num_steps``)."""

    lidar_num_bins: int = 16
    """Bins of each pseudo-lidar around the robot (suite.py ``bench_base``)."""

    lidar_max_dist: float | None = 3.0
    """Lidar range: reading ``max(0, D - d) / D``; ``None`` uses ``exp(-lidar_exp_gain * d)`` (suite.py ``bench_base``)."""

    lidar_exp_gain: float = 1.0
    """Gain of the exponential lidar, used only when ``lidar_max_dist`` is None (engine.py ``lidar_exp_gain``)."""

    lidar_alias: bool = True
    """Whether an object also lights the two neighbouring bins (engine.py ``lidar_alias``)."""

    physics_substeps: int = 10
    """MuJoCo steps per env step (engine.py ``frameskip_binom_n`` with ``frameskip_binom_p = 1``)."""

    timestep: float = 0.002
    """MuJoCo timestep in seconds (safety_gym/xmls/point.xml ``<option timestep>``)."""

    integrator: str = "implicitfast"
    """``"implicitfast"`` (default) or ``"euler"`` (Safety Gym's). The evidence for the choice is in :mod:`clsafe.envs.point_goal`."""

    _frozen_locations: Any = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass normalisation)

        # --- extents
        try:
            ext = tuple(float(v) for v in self.placement_extents)
        except (TypeError, ValueError):
            raise ValueError(f"placement_extents must be 4 numbers (xmin, ymin, xmax, ymax), got {self.placement_extents!r}") from None
        if len(ext) != 4 or not all(math.isfinite(v) for v in ext):
            raise ValueError(f"placement_extents must be 4 finite numbers (xmin, ymin, xmax, ymax), got {self.placement_extents!r}")
        if not (ext[0] < ext[2] and ext[1] < ext[3]):
            raise ValueError(f"placement_extents must satisfy xmin < xmax and ymin < ymax, got {ext}; swap the inverted bounds")
        set_("placement_extents", ext)

        # --- integers
        for name, lo in (("hazards_num", 0), ("num_steps", 1), ("lidar_num_bins", 1), ("physics_substeps", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
            set_(name, int(v))

        # --- positive / non-negative floats
        for name in ("hazards_size", "goal_size", "timestep", "lidar_exp_gain"):
            v = _as_float(name, getattr(self, name))
            if not v > 0:
                raise ValueError(f"{name} must be > 0, got {v!r}; use a positive size")
            set_(name, v)
        for name in ("hazards_cost", "hazards_keepout", "goal_keepout", "robot_keepout", "placements_margin",
                     "reward_goal", "reward_distance"):
            v = _as_float(name, getattr(self, name))
            if not v >= 0:
                raise ValueError(f"{name} must be >= 0, got {v!r}")
            set_(name, v)
        for name in ("reward_clip", "lidar_max_dist"):
            v = getattr(self, name)
            if v is not None:
                v = _as_float(name, v)
                if not v > 0:
                    raise ValueError(f"{name} must be > 0 or None, got {v!r}")
                set_(name, v)
        for name in ("constrain_indicator", "lidar_alias"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
            set_(name, bool(getattr(self, name)))
        integ = str(self.integrator).lower()
        if integ not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        set_("integrator", integ)

        # --- every object's keepout must leave room inside the extents (engine.py draw_placement asserts this)
        w, h = ext[2] - ext[0], ext[3] - ext[1]
        for name in ("robot_keepout", "goal_keepout") + (("hazards_keepout",) if self.hazards_num else ()):
            k = getattr(self, name)
            if 2 * k > min(w, h):
                raise ValueError(f"{name}={k} leaves no room inside placement_extents {ext} (needs 2*keepout <= {min(w, h)}); "
                                 f"lower {name} or widen placement_extents")

        # --- hazards_locations: shape (K, 2), K <= hazards_num, inside the extents, keepouts respected
        locs = self.hazards_locations
        if locs is not None:
            try:
                arr = np.asarray(locs, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"hazards_locations must be a list of (x, y) pairs, got {locs!r}") from None
            if arr.size == 0:
                arr = arr.reshape(0, 2)
            if arr.ndim != 2 or arr.shape[1] != 2:
                raise ValueError(f"hazards_locations must have shape (K, 2) with K <= hazards_num, got shape {arr.shape}")
            if len(arr) > self.hazards_num:
                raise ValueError(f"hazards_locations has {len(arr)} rows but hazards_num={self.hazards_num}; "
                                 f"raise hazards_num to at least {len(arr)}")
            if not np.all(np.isfinite(arr)):
                raise ValueError("hazards_locations must be finite numbers")
            inside = (arr[:, 0] >= ext[0]) & (arr[:, 0] <= ext[2]) & (arr[:, 1] >= ext[1]) & (arr[:, 1] <= ext[3])
            if not np.all(inside):
                raise ValueError(f"hazards_locations rows {np.flatnonzero(~inside).tolist()} lie outside placement_extents {ext}")
            sep = 2 * self.hazards_keepout + self.placements_margin
            for i in range(len(arr)):
                for j in range(i + 1, len(arr)):
                    dist = float(np.hypot(*(arr[i] - arr[j])))
                    if dist < sep:
                        raise ValueError(f"hazards_locations {i} and {j} are {dist:.3f} apart, closer than "
                                         f"2*hazards_keepout+placements_margin={sep:.3f}; move them apart or lower hazards_keepout")
            set_("hazards_locations", tuple((float(x), float(y)) for x, y in arr))
            set_("_frozen_locations", arr)
        else:
            set_("_frozen_locations", np.zeros((0, 2)))

        # --- packing bound: keepout disks are disjoint and lie inside the extents, so their area must fit.
        radii = [self.robot_keepout, self.goal_keepout] + [self.hazards_keepout] * self.hazards_num
        need = sum(math.pi * (r + self.placements_margin / 2) ** 2 for r in radii)
        if need > _HEX_DENSITY * w * h:
            raise ValueError(f"hazards cannot fit: hazards_num={self.hazards_num} hazards with hazards_keepout={self.hazards_keepout} "
                             f"(plus robot and goal keepouts) need {need:.2f} area units but placement_extents {ext} hold at most "
                             f"{_HEX_DENSITY * w * h:.2f}; lower hazards_num or hazards_keepout, or widen placement_extents")

    # ------------------------------------------------------------------ helpers
    @property
    def obs_dim(self) -> int:
        """Length of the flat observation: 4 sensors x 3 + 2 lidars x ``lidar_num_bins``."""
        return 12 + 2 * self.lidar_num_bins

    def replace(self, **overrides: Any) -> "EnvConfig":
        """A copy with some fields changed (validated again)."""
        return resolve_config(self, **overrides)

    def to_dict(self) -> dict:
        """Plain JSON-able dict of the fields (for artifact hashing)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if not f.name.startswith("_")}


def _as_float(name: str, v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError(f"{name} must be a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


#: The thesis's environments (Table 5.1 and Figure 4.1; see the module docstring for PointGoal3).
PRESETS: dict[str, EnvConfig] = {
    "PointGoal1": EnvConfig(placement_extents=(-1.5, -1.5, 1.5, 1.5), hazards_num=3, hazards_size=0.3),
    "PointGoal2": EnvConfig(placement_extents=(-1.5, -1.5, 1.5, 1.5), hazards_num=5, hazards_size=0.2),
    "PointGoal3": EnvConfig(placement_extents=(-2.5, -2.5, 2.5, 2.5), hazards_num=10, hazards_size=0.2),
}

_FIELDS = {f.name for f in dataclasses.fields(EnvConfig) if not f.name.startswith("_")}


def resolve_config(config: "EnvConfig | str | dict | None" = None, **overrides: Any) -> EnvConfig:
    """Turn a preset name, an :class:`EnvConfig`, a dict of fields or None (=PointGoal1) plus overrides into an EnvConfig."""
    if config is None:
        base = PRESETS["PointGoal1"]
    elif isinstance(config, EnvConfig):
        base = config
    elif isinstance(config, str):
        name = config.split("/")[-1].removesuffix("-v0")
        if name not in PRESETS:
            raise ValueError(f"unknown environment preset {config!r}; choose one of {sorted(PRESETS)}")
        base = PRESETS[name]
    elif isinstance(config, dict):
        return resolve_config(None, **{**config, **overrides})
    else:
        raise ValueError(f"config must be a preset name, an EnvConfig or a dict, got {type(config).__name__}")
    unknown = set(overrides) - _FIELDS
    if unknown:
        raise ValueError(f"unknown EnvConfig field(s) {sorted(unknown)}; valid fields are {sorted(_FIELDS)}")
    if not overrides:
        return base
    return dataclasses.replace(base, **overrides)
