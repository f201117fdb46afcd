"""The Lagrange multiplier lambda of the max-min problem of Eq. 4.4 (thesis §4.1.3).

PPO-/TRPO-Lagrangian solve ``max_theta min_{lambda >= 0} f(theta) - lambda g(theta)``
with ``g(theta) = J_C(theta) - z``: gradient ascent on the policy and gradient
descent on lambda.  Two update rules live here, both updated once per rollout from
the mean episodic cost ``J_C`` of that rollout's finished episodes:

* :class:`LagrangeMultiplier` -- the Safety Gym paper's rule (openai/safety-starter-agents,
  ``safe_rl/pg/run_agent.py``): ``lambda = softplus(p)`` with the raw parameter ``p``
  trained by Adam on ``-p * (J_C - z)`` (``penalty_param_loss=True`` as in the
  ``ppo_lagrangian``/``trpo_lagrangian`` presets of ``safe_rl/pg/algos.py``), or on
  ``-lambda * (J_C - z)`` when ``penalty_param_loss=False``.
* :class:`PIDLagrangian` -- Stooke, Achiam & Abbeel (2020), "Responsive Safety in
  Reinforcement Learning by PID Lagrangian Methods", Algorithm 2, with the EMA
  smoothing and derivative delay of omnisafe's ``common/pid_lagrange.py``.

Both are :class:`torch.nn.Module` so that SB3's ``save``/``load`` stores them through
``state_dict`` next to the policy (see ``_get_torch_save_params`` in
:mod:`clsafe.agents.constrained`).  Defined in Chapter 01, "Training the first agent".
"""

from __future__ import annotations

import math

import torch as th
from torch import nn

__all__ = ["LagrangeMultiplier", "PIDLagrangian", "NoLagrangian", "make_lagrangian", "LAMBDA_FLOOR", "LAGRANGIANS"]

#: The multipliers :func:`make_lagrangian` builds.
LAGRANGIANS = ("adam", "pid", "none")

#: Smallest lambda: ``softplus(log(1e-8))``.  safety-starter-agents initialises the raw
#: parameter at ``log(max(exp(penalty_init) - 1, 1e-8))``, so ``penalty_init=0`` starts here.
LAMBDA_FLOOR = 1e-8


def _inverse_softplus(y: float) -> float:
    """``p`` with ``softplus(p) == y`` (floored at :data:`LAMBDA_FLOOR` as in safety-starter-agents)."""
    return math.log(max(math.expm1(y), LAMBDA_FLOOR))


def _check_common(cost_limit: float, penalty_init: float) -> None:
    if not math.isfinite(float(cost_limit)) or float(cost_limit) < 0:
        raise ValueError(f"cost_limit must be a finite number >= 0 (the thesis uses z=5), got {cost_limit!r}")
    if not math.isfinite(float(penalty_init)) or float(penalty_init) < 0:
        raise ValueError(f"penalty_init must be a finite number >= 0 (safety-starter-agents uses 1.0), got {penalty_init!r}")


class LagrangeMultiplier(nn.Module):
    """Softplus-parameterised lambda trained by Adam (Eq. 4.4, gradient descent on lambda).

    Args:
        cost_limit: the cost limit ``z`` on the mean episodic cost; the thesis's runs use
            ``z = 5`` (§5.1, Fig. 5.1).
        penalty_init: initial lambda; ``1.0`` is safety-starter-agents' ``penalty_init``.
        penalty_lr: Adam learning rate of the raw parameter; ``5e-2`` is
            safety-starter-agents' ``penalty_lr``.
        penalty_param_loss: minimise ``-p * (J_C - z)`` on the raw parameter ``p`` (True,
            safety-starter-agents' Lagrangian presets) instead of ``-softplus(p) * (J_C - z)``.

    The raw parameter is clamped from below at ``log(1e-8)`` after each step (lambda >=
    :data:`LAMBDA_FLOOR`), an anti-windup guard: without it a long safe phase drives ``p``
    towards ``-inf`` and lambda reacts late when the cost later rises.
    """

    def __init__(
        self,
        cost_limit: float = 5.0,
        penalty_init: float = 1.0,
        penalty_lr: float = 5e-2,
        penalty_param_loss: bool = True,
    ) -> None:
        super().__init__()
        _check_common(cost_limit, penalty_init)
        if not float(penalty_lr) > 0:
            raise ValueError(f"penalty_lr must be > 0 (safety-starter-agents uses 5e-2), got {penalty_lr!r}")
        self.cost_limit = float(cost_limit)
        self.penalty_lr = float(penalty_lr)
        self.penalty_param_loss = bool(penalty_param_loss)
        self._param_min = math.log(LAMBDA_FLOOR)
        self.penalty_param = nn.Parameter(th.tensor(_inverse_softplus(float(penalty_init)), dtype=th.float64))
        self.optimizer = th.optim.Adam([self.penalty_param], lr=self.penalty_lr)

    @property
    def value(self) -> float:
        """The current lambda (>= :data:`LAMBDA_FLOOR`)."""
        with th.no_grad():
            return float(nn.functional.softplus(self.penalty_param))

    def update(self, mean_ep_cost: float) -> float:
        """One Adam step from the mean episodic cost ``J_C`` of a rollout; returns the new lambda."""
        j_c = float(mean_ep_cost)
        if not math.isfinite(j_c):
            raise ValueError(f"mean_ep_cost must be finite to update lambda, got {mean_ep_cost!r}")
        violation = j_c - self.cost_limit
        lam = self.penalty_param if self.penalty_param_loss else nn.functional.softplus(self.penalty_param)
        loss = -lam * violation
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        with th.no_grad():
            self.penalty_param.clamp_(min=self._param_min)
        return self.value


class PIDLagrangian(nn.Module):
    """PID-controlled lambda (Stooke et al. 2020, Algorithm 2; omnisafe ``PIDLagrangian``).

    ``lambda = max(0, Kp * EMA(J_C - z) + I + Kd * max(0, EMA(J_C) - EMA(J_C)[t - d_delay]))``
    with the integral ``I = max(0, I + Ki (J_C - z))``.

    Args:
        cost_limit: ``z`` (thesis §5.1: 5).
        penalty_init: initial value of the integral term, i.e. the initial lambda.
        pid_kp, pid_ki, pid_kd: gains; omnisafe's CPPOPID defaults are 0.1, 0.01, 0.01.
        pid_d_delay: derivative delay in updates (omnisafe: 10).
        pid_delta_p_ema_alpha, pid_delta_d_ema_alpha: EMA factors of the P and D inputs
            (omnisafe: 0.95 and 0.95).
        penalty_max: upper clip of lambda (omnisafe: 100).
    """

    def __init__(
        self,
        cost_limit: float = 5.0,
        penalty_init: float = 0.0,
        pid_kp: float = 0.1,
        pid_ki: float = 0.01,
        pid_kd: float = 0.01,
        pid_d_delay: int = 10,
        pid_delta_p_ema_alpha: float = 0.95,
        pid_delta_d_ema_alpha: float = 0.95,
        penalty_max: float = 100.0,
    ) -> None:
        super().__init__()
        _check_common(cost_limit, penalty_init)
        for name, v in (("pid_kp", pid_kp), ("pid_ki", pid_ki), ("pid_kd", pid_kd)):
            if not math.isfinite(float(v)) or float(v) < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if int(pid_d_delay) < 1:
            raise ValueError(f"pid_d_delay must be an integer >= 1 (omnisafe uses 10), got {pid_d_delay!r}")
        for name, v in (("pid_delta_p_ema_alpha", pid_delta_p_ema_alpha), ("pid_delta_d_ema_alpha", pid_delta_d_ema_alpha)):
            if not 0.0 <= float(v) < 1.0:
                raise ValueError(f"{name} must lie in [0, 1), got {v!r}")
        self.cost_limit = float(cost_limit)
        self.kp, self.ki, self.kd = float(pid_kp), float(pid_ki), float(pid_kd)
        self.d_delay = int(pid_d_delay)
        self.alpha_p, self.alpha_d = float(pid_delta_p_ema_alpha), float(pid_delta_d_ema_alpha)
        self.penalty_max = float(penalty_max)
        # state as buffers so that state_dict()/load_state_dict() carry it through save/load
        self.register_buffer("integral", th.tensor(float(penalty_init), dtype=th.float64))
        self.register_buffer("delta_p", th.tensor(0.0, dtype=th.float64))
        self.register_buffer("cost_d", th.tensor(0.0, dtype=th.float64))
        self.register_buffer("cost_d_history", th.zeros(self.d_delay, dtype=th.float64))
        self.register_buffer("lam", th.tensor(float(penalty_init), dtype=th.float64))

    @property
    def value(self) -> float:
        """The current lambda (>= 0)."""
        return float(self.lam)

    def update(self, mean_ep_cost: float) -> float:
        """One PID step from the mean episodic cost ``J_C`` of a rollout; returns the new lambda."""
        j_c = float(mean_ep_cost)
        if not math.isfinite(j_c):
            raise ValueError(f"mean_ep_cost must be finite to update lambda, got {mean_ep_cost!r}")
        delta = j_c - self.cost_limit
        integral = max(0.0, float(self.integral) + delta * self.ki)
        delta_p = self.alpha_p * float(self.delta_p) + (1 - self.alpha_p) * delta
        cost_d = self.alpha_d * float(self.cost_d) + (1 - self.alpha_d) * j_c
        oldest = float(self.cost_d_history[0])
        derivative = max(0.0, cost_d - oldest)
        lam = min(max(0.0, self.kp * delta_p + integral + self.kd * derivative), self.penalty_max)
        self.integral.fill_(integral)
        self.delta_p.fill_(delta_p)
        self.cost_d.fill_(cost_d)
        self.cost_d_history.copy_(th.roll(self.cost_d_history, -1))
        self.cost_d_history[-1] = cost_d
        self.lam.fill_(lam)
        return lam


class NoLagrangian(nn.Module):
    """lambda fixed at 0: the unconstrained reference (PPO on the reward alone, ``f(theta)`` of Eq. 4.4 without
    the constraint term), with the same learner, networks and budget as the constrained agents.

    The episode costs still reach :meth:`update` (and the per-epoch table), so the reference's cost can be read
    beside its return.

    Args:
        cost_limit: ``z``; only checked and kept, it does not act.
    """

    def __init__(self, cost_limit: float = 5.0) -> None:
        super().__init__()
        _check_common(cost_limit, 0.0)
        self.cost_limit = float(cost_limit)

    @property
    def value(self) -> float:
        """Always 0."""
        return 0.0

    def update(self, mean_ep_cost: float) -> float:
        """Checks ``J_C`` as the others do; lambda stays 0."""
        if not math.isfinite(float(mean_ep_cost)):
            raise ValueError(f"mean_ep_cost must be finite to update lambda, got {mean_ep_cost!r}")
        return 0.0


def make_lagrangian(kind: str, cost_limit: float, penalty_init: float, penalty_lr: float, **kwargs) -> nn.Module:
    """Build the multiplier named by ``kind`` (one of :data:`LAGRANGIANS`)."""
    if kind == "adam":
        return LagrangeMultiplier(cost_limit, penalty_init, penalty_lr, **kwargs)
    if kind == "pid":
        return PIDLagrangian(cost_limit, penalty_init, **kwargs)
    if kind == "none":
        return NoLagrangian(cost_limit)
    raise ValueError(f"lagrangian must be 'adam' (safety-starter-agents), 'pid' (Stooke et al. 2020) or 'none' "
                     f"(lambda = 0: the unconstrained reference), got {kind!r}")
