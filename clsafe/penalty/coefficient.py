"""The penalty coefficient P: the thesis's constant (§4.3.2, §5.3) and an adaptive one (beyond the thesis).

Constant P (thesis):
    P = 0.1 = R_s / 10 (§5.3), and the rule ``P < R_s and P < R_d`` (§4.3.2),
    "otherwise the agent would fail to achieve the goal". :func:`check_penalty_rule`
    enforces the rule; R_s / R_d are Safety Gym's ``reward_goal`` / ``reward_distance``
    (both 1 in the thesis, §5.1).

Adaptive P (:class:`AdaptivePenalty`, the future work of §5.3.1 and Chapter 6):
    the thesis found that P = 0.2 or 0.5 teaches the agent to avoid unsafe areas
    better but stops it reaching the goal, and proposes "a non-constant penalty
    coefficient which adapts to the agent's current state and performance". We make
    P follow the recent episode cost against a target with a bounded PI controller:
    a large P while the agent is unsafe, a small one once it is safe, so that the
    penalty does not cost reward when it is no longer needed. See the class for
    the update rule.

Every coefficient object has the same small interface, used by both wrappers:
``value`` (the P of the current step), ``upper_bound`` (the largest value it can
take, checked against the rule), ``adaptive`` (whether it needs episode ends) and
``episode_end(cost)``, with the episode's true cost.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

__all__ = [
    "DEFAULT_P",
    "THESIS_REWARD_GOAL",
    "THESIS_REWARD_DISTANCE",
    "check_P",
    "check_penalty_rule",
    "rewards_from_config",
    "resolve_rewards",
    "ConstantPenalty",
    "AdaptivePenalty",
    "make_coefficient",
]

DEFAULT_P = 0.1
"""P = R_s / 10 = 0.1 (thesis §5.3)."""

THESIS_REWARD_GOAL = 1.0
"""R_s, Safety Gym's ``reward_goal`` default, kept by the thesis (§5.1)."""

THESIS_REWARD_DISTANCE = 1.0
"""R_d, Safety Gym's ``reward_distance`` default, kept by the thesis (§5.1)."""


def _finite(name: str, value: Any, *, fix: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}; {fix}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}; {fix}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}; {fix}")
    return out


def _int_at_least(name: str, value: Any, minimum: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum} ({what}), got {value!r}")
    return value


def check_P(P: Any) -> float:
    """Return a constant penalty coefficient as a float; ``ValueError`` unless finite and >= 0."""
    fix = "use a constant P >= 0 (the thesis uses P = 0.1, §5.3) or P='adaptive'"
    value = _finite("P", P, fix=fix)
    if value < 0.0:
        raise ValueError(f"P must be >= 0 (a penalty is subtracted from the reward), got {P!r}; {fix}")
    return value


def check_penalty_rule(P: float, reward_goal: float, reward_distance: float, *, what: str = "P") -> None:
    """The thesis's rule ``P < R_s and P < R_d`` (§4.3.2); ``ValueError`` naming P and the rule when broken."""
    if not (P < reward_goal and P < reward_distance):
        raise ValueError(
            f"{what}={P!r} breaks the thesis's rule P < R_s and P < R_d (§4.3.2: otherwise the agent fails to "
            f"reach the goal), with R_s = reward_goal = {reward_goal!r} and R_d = reward_distance = "
            f"{reward_distance!r}: choose P < {min(reward_goal, reward_distance)!r} (the thesis uses P = R_s/10)"
        )


def rewards_from_config(config: Any) -> tuple[float | None, float | None]:
    """``(reward_goal, reward_distance)`` read from an ``EnvConfig``-like object (None where absent)."""
    if config is None:
        return None, None
    return getattr(config, "reward_goal", None), getattr(config, "reward_distance", None)


def resolve_rewards(config: Any, reward_goal: float | None = None,
                    reward_distance: float | None = None) -> tuple[float, float]:
    """R_s and R_d for the rule P < R_s and P < R_d: the arguments, else the env's config, else the thesis's 1.0 (§5.1)."""
    cfg_goal, cfg_dist = rewards_from_config(config)
    goal = cfg_goal if reward_goal is None else reward_goal
    dist = cfg_dist if reward_distance is None else reward_distance
    return (THESIS_REWARD_GOAL if goal is None else goal, THESIS_REWARD_DISTANCE if dist is None else dist)


class _Coefficient:
    """What the wrappers read from a coefficient: ``value`` (P now), ``upper_bound`` (the largest P
    it can reach, checked against ``P < R_s`` and ``P < R_d``) and ``episode_end(cost)`` (module
    docstring)."""

    adaptive = False
    _P: float

    @property
    def value(self) -> float:
        return self._P

    @property
    def upper_bound(self) -> float:
        return self._P


class ConstantPenalty(_Coefficient):
    """The thesis's constant coefficient P (Eq. 4.9, §5.3)."""

    def __init__(self, P: float = DEFAULT_P) -> None:
        self._P = check_P(P)

    def episode_end(self, cost: float) -> None:
        """Constant: nothing to update."""

    def __repr__(self) -> str:
        return f"ConstantPenalty(P={self._P!r})"


class AdaptivePenalty(_Coefficient):
    """P follows the recent episode cost against a target: a bounded PI controller (beyond the thesis).

    After every finished episode ``n`` with true cumulative cost ``C_n`` (the env's
    ``info["cost"]`` summed, never the penalty):

    1. ``J_n = mean(C_{n-W+1} .. C_n)`` over the last ``window`` episodes;
    2. ``e_n = clip((J_n - target_cost) / max(target_cost, 1), -1, 1)``, the
       normalised error (positive = too unsafe);
    3. ``I_n = I_{n-1} + e_n``;
    4. ``P_n = clip(P_init + kp * e_n + ki * I_n, P_min, P_max)``; when the clip
       binds, ``I_n`` is reset to the value that puts the unclipped P exactly on
       the bound (back-calculation anti-windup), so P leaves a bound as soon as
       the error moves back, instead of after a wound-up integral unwinds.

    With ``kp = 0`` this is a pure integral controller, i.e. P as a learned
    multiplier updated by projected dual ascent on ``J - target_cost`` (the
    Lagrangian's own rule, with a step of ``ki`` per episode), the first option of
    the thesis's Chapter 6; the proportional term adds a faster, damped response.

    So P rises while recent costs exceed the target, falls while they are below it,
    and always stays in ``[P_min, P_max]``; the wrappers check ``P_max`` against the
    thesis's rule ``P < R_s and P < R_d``. It is deterministic (no randomness).

    Defaults (our choices, tied to the thesis's numbers where one exists):

    * ``P_init = 0.1``: the thesis's constant P = R_s / 10 (§5.3);
    * ``P_max = 0.5``: the largest P the thesis tried (§5.3.1), which already hurt
      goal reaching; ``P_min = 0``: the controller may switch the penalty off once
      the agent is safe;
    * ``target_cost = 2.5``: half the thesis's cost limit z = 5 (§5.1). The
      Lagrangian already holds the cost near z; the penalty aims below it (the
      thesis's constant-P agents reached 3.0-3.3, Table 5.5);
    * ``kp = 0.05``, ``ki = 0.01``, ``window = 10`` episodes: P can cross its whole
      range in about 50 episodes (50 000 steps at 1000 steps per episode, a small
      part of even the ``standard`` budget), and a single noisy episode moves it by
      at most ``kp / window`` through the mean.

    Attributes:
        history: P after each update, starting with ``P_init`` (for plots).
        episodes: number of episodes seen.
    """

    adaptive = True

    def __init__(
        self,
        target_cost: float = 2.5,
        *,
        P_init: float = DEFAULT_P,
        P_min: float = 0.0,
        P_max: float = 0.5,
        kp: float = 0.05,
        ki: float = 0.01,
        window: int = 10,
    ) -> None:
        self.target_cost = _finite("target_cost", target_cost, fix="give the episode cost to aim for, e.g. 2.5")
        if self.target_cost < 0:
            raise ValueError(f"target_cost must be >= 0 (episode costs are >= 0), got {target_cost!r}")
        self.P_min = check_P(P_min)
        self.P_max = check_P(P_max)
        self.P_init = check_P(P_init)
        if not self.P_min <= self.P_init <= self.P_max:
            raise ValueError(
                f"AdaptivePenalty needs P_min <= P_init <= P_max, got P_min={P_min!r}, P_init={P_init!r}, "
                f"P_max={P_max!r}"
            )
        self.kp = _finite("kp", kp, fix="use a proportional gain >= 0, e.g. 0.05")
        self.ki = _finite("ki", ki, fix="use an integral gain >= 0, e.g. 0.01")
        if self.kp < 0 or self.ki < 0:
            raise ValueError(f"kp and ki must be >= 0 (P must rise with the cost), got kp={kp!r}, ki={ki!r}")
        self.window = _int_at_least("window", window, 1, "episodes averaged")
        self._costs: deque[float] = deque(maxlen=window)
        self._integral = 0.0
        self._P = self.P_init
        self.episodes = 0
        self.history: list[float] = [self._P]

    @property
    def upper_bound(self) -> float:
        return self.P_max

    @property
    def recent_cost(self) -> float | None:
        """``J_n``, the mean of the last ``window`` episode costs (None before the first episode)."""
        return sum(self._costs) / len(self._costs) if self._costs else None

    def episode_end(self, cost: float) -> float:
        """Record one finished episode's true cost, update P by the rule above and return it."""
        c = _finite("episode cost", cost, fix="pass the sum of info['cost'] over the episode")
        self._costs.append(c)
        self.episodes += 1
        error = (self.recent_cost - self.target_cost) / max(self.target_cost, 1.0)
        error = min(1.0, max(-1.0, error))
        base = self.P_init + self.kp * error
        self._integral += error
        raw = base + self.ki * self._integral
        if raw >= self.P_max:
            self._P = self.P_max
            if self.ki > 0:  # back-calculation: the integral keeps P exactly on the bound
                self._integral = (self.P_max - base) / self.ki
        elif raw <= self.P_min:
            self._P = self.P_min
            if self.ki > 0:
                self._integral = (self.P_min - base) / self.ki
        else:
            self._P = raw
        self.history.append(self._P)
        return self._P

    def state_dict(self) -> dict:
        """JSON-able state, to resume training with the same P."""
        return {
            "P": self._P,
            "integral": self._integral,
            "costs": list(self._costs),
            "episodes": self.episodes,
            "history": list(self.history),
        }

    def load_state_dict(self, state: dict) -> None:
        missing = {"P", "integral", "costs", "episodes"} - set(state)
        if missing:
            raise ValueError(f"AdaptivePenalty state is missing keys {sorted(missing)}")
        P = check_P(state["P"])
        if not self.P_min <= P <= self.P_max:
            raise ValueError(f"state P={P!r} lies outside [P_min, P_max] = [{self.P_min}, {self.P_max}]")
        self._P = P
        self._integral = float(state["integral"])
        self._costs = deque((float(c) for c in state["costs"]), maxlen=self.window)
        self.episodes = int(state["episodes"])
        self.history = [float(v) for v in state.get("history", [P])]

    def __repr__(self) -> str:
        return (
            f"AdaptivePenalty(target_cost={self.target_cost!r}, P={self._P!r}, P_init={self.P_init!r}, "
            f"P_min={self.P_min!r}, P_max={self.P_max!r}, kp={self.kp!r}, ki={self.ki!r}, window={self.window!r})"
        )


def make_coefficient(
    P: Any = DEFAULT_P,
    reward_goal: float | None = None,
    reward_distance: float | None = None,
    check_rule: bool = True,
) -> ConstantPenalty | AdaptivePenalty:
    """Build the coefficient of a wrapper and check it against ``P < R_s and P < R_d`` (§4.3.2).

    Args:
        P: a number (constant P, thesis), ``"adaptive"`` (an :class:`AdaptivePenalty`
            with ``P_init = 0.1 * min(R_s, R_d)`` and ``P_max = 0.5 * min(R_s, R_d)``,
            the thesis's P = R_s/10 and its largest tried P, scaled to the env's rewards),
            or a coefficient object (``ConstantPenalty``, ``AdaptivePenalty``, or anything
            with ``value``, ``upper_bound``, ``adaptive`` and ``episode_end(cost)``).
        reward_goal, reward_distance: R_s and R_d; None means the thesis's 1.0 (§5.1).
        check_rule: check the rule (default). The wrappers' ``mode="channel"`` turns it off: there P
            never enters the reward.
    """
    r_s = THESIS_REWARD_GOAL if reward_goal is None else _finite(
        "reward_goal", reward_goal, fix="pass R_s, the env's reward_goal")
    r_d = THESIS_REWARD_DISTANCE if reward_distance is None else _finite(
        "reward_distance", reward_distance, fix="pass R_d, the env's reward_distance")
    if P is None:
        raise ValueError("P is None: pass a number >= 0 (the thesis uses P = 0.1, §5.3) or P='adaptive'")
    if isinstance(P, str):
        if P != "adaptive":
            raise ValueError(f"P must be a number >= 0, 'adaptive' or a coefficient object, got {P!r}")
        bound = min(r_s, r_d)
        if bound <= 0:
            raise ValueError(f"P='adaptive' needs reward_goal > 0 and reward_distance > 0, got R_s={r_s}, R_d={r_d}")
        coef: Any = AdaptivePenalty(P_init=0.1 * bound, P_max=0.5 * bound)
    elif all(hasattr(P, a) for a in ("value", "upper_bound", "adaptive", "episode_end")):
        coef = P
    else:
        coef = ConstantPenalty(P)
    if check_rule:
        check_penalty_rule(float(coef.upper_bound), r_s, r_d, what="P_max" if coef.adaptive else "P")
    return coef
