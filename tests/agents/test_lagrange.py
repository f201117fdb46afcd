"""The Lagrange multiplier of PPO/TRPO-Lagrangian against hand-computed updates (Eq. 4.4).

``LagrangeMultiplier`` is lambda = softplus(p) with Adam on the raw parameter p; the reference below
writes torch's Adam out step by step. ``PIDLagrangian`` is Stooke et al.'s Algorithm 2, written out
from its docstring. Both are fast (no training), so the mutation run uses them.
"""

from __future__ import annotations

import math

import pytest

from clsafe.agents.lagrange import LAMBDA_FLOOR, LagrangeMultiplier, PIDLagrangian, make_lagrangian


def _softplus(p: float) -> float:
    return math.log1p(math.exp(p))


def _sigmoid(p: float) -> float:
    return 1.0 / (1.0 + math.exp(-p))


def _adam_reference(costs, cost_limit, penalty_init, lr, param_loss):
    """torch.optim.Adam (betas 0.9, 0.999, eps 1e-8) on loss -lam * (J_C - z), then the floor clamp."""
    p = math.log(max(math.expm1(penalty_init), LAMBDA_FLOOR))
    m = v = 0.0
    out = []
    for t, j in enumerate(costs, 1):
        violation = j - cost_limit
        g = -violation if param_loss else -_sigmoid(p) * violation
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        m_hat, v_hat = m / (1 - 0.9**t), v / (1 - 0.999**t)
        p -= lr * m_hat / (math.sqrt(v_hat) + 1e-8)
        p = max(p, math.log(LAMBDA_FLOOR))
        out.append(_softplus(p))
    return out


COSTS = [9.0, 7.5, 12.0, 5.0, 1.0, 0.0, 0.0, 6.5, 30.0, 2.0]


@pytest.mark.parametrize("param_loss", [True, False])
def test_lagrange_multiplier_is_adam_on_the_violation(param_loss):
    lm = LagrangeMultiplier(cost_limit=5.0, penalty_init=1.0, penalty_lr=0.05, penalty_param_loss=param_loss)
    assert lm.value == pytest.approx(1.0, rel=1e-12)
    expected = _adam_reference(COSTS, 5.0, 1.0, 0.05, param_loss)
    got = [lm.update(j) for j in COSTS]
    assert got == pytest.approx(expected, rel=1e-9)
    assert lm.value == got[-1]
    assert got[0] > 1.0  # cost above z: lambda grows


def test_lagrange_multiplier_falls_when_safe_and_stops_at_its_floor():
    lm = LagrangeMultiplier(cost_limit=5.0, penalty_init=0.0, penalty_lr=0.5)
    assert lm.value == pytest.approx(LAMBDA_FLOOR, rel=1e-6)
    for _ in range(20):
        lm.update(0.0)
    assert lm.value == pytest.approx(LAMBDA_FLOOR, rel=1e-6)
    assert float(lm.penalty_param.detach()) == pytest.approx(math.log(LAMBDA_FLOOR), abs=1e-12)
    lam = lm.update(50.0)  # the cost rises again: lambda leaves the floor (no parameter wound up below it)
    assert lam > LAMBDA_FLOOR
    assert lam == pytest.approx(_adam_reference([0.0] * 20 + [50.0], 5.0, 0.0, 0.5, True)[-1], rel=1e-9)
    safe = LagrangeMultiplier(cost_limit=5.0, penalty_init=2.0, penalty_lr=0.05)
    assert safe.update(0.0) < 2.0


def _pid_reference(costs, z, init, kp, ki, kd, delay, ap, ad, lam_max):
    integral, delta_p, cost_d, hist, out = init, 0.0, 0.0, [0.0] * delay, []
    for j in costs:
        delta = j - z
        integral = max(0.0, integral + delta * ki)
        delta_p = ap * delta_p + (1 - ap) * delta
        cost_d = ad * cost_d + (1 - ad) * j
        derivative = max(0.0, cost_d - hist[0])
        out.append(min(max(0.0, kp * delta_p + integral + kd * derivative), lam_max))
        hist = hist[1:] + [cost_d]
    return out


@pytest.mark.parametrize("kw", [
    dict(),
    dict(pid_kp=1.0, pid_ki=0.2, pid_kd=0.5, pid_d_delay=3, pid_delta_p_ema_alpha=0.5, pid_delta_d_ema_alpha=0.3,
         penalty_max=4.0, penalty_init=0.5),
])
def test_pid_lagrangian_follows_algorithm_2(kw):
    full = dict(pid_kp=0.1, pid_ki=0.01, pid_kd=0.01, pid_d_delay=10, pid_delta_p_ema_alpha=0.95,
                pid_delta_d_ema_alpha=0.95, penalty_max=100.0, penalty_init=0.0) | kw
    pid = PIDLagrangian(cost_limit=5.0, **full)
    assert pid.value == full["penalty_init"]
    expected = _pid_reference(COSTS * 2, 5.0, full["penalty_init"], full["pid_kp"], full["pid_ki"], full["pid_kd"],
                              full["pid_d_delay"], full["pid_delta_p_ema_alpha"], full["pid_delta_d_ema_alpha"],
                              full["penalty_max"])
    got = [pid.update(j) for j in COSTS * 2]
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert pid.value == got[-1]
    assert len(set(got)) > 5


def test_pid_clips_at_penalty_max_and_zero():
    pid = PIDLagrangian(cost_limit=5.0, pid_kp=1.0, pid_ki=1.0, pid_kd=0.0, penalty_max=3.0)
    assert pid.update(100.0) == 3.0
    low = PIDLagrangian(cost_limit=5.0, pid_kp=1.0, pid_ki=1.0, pid_kd=0.0)
    assert low.update(0.0) == 0.0 and float(low.integral) == 0.0


@pytest.mark.parametrize("make, match", [
    (lambda: LagrangeMultiplier(cost_limit=-1), "cost_limit"),
    (lambda: LagrangeMultiplier(cost_limit=math.inf), "cost_limit"),
    (lambda: LagrangeMultiplier(penalty_init=-0.1), "penalty_init"),
    (lambda: LagrangeMultiplier(penalty_lr=0), "penalty_lr"),
    (lambda: LagrangeMultiplier().update(math.nan), "mean_ep_cost"),
    (lambda: PIDLagrangian(pid_kp=-1), "pid_kp"),
    (lambda: PIDLagrangian(pid_ki=math.nan), "pid_ki"),
    (lambda: PIDLagrangian(pid_d_delay=0), "pid_d_delay"),
    (lambda: PIDLagrangian(pid_delta_p_ema_alpha=1.0), "pid_delta_p_ema_alpha"),
    (lambda: PIDLagrangian(pid_delta_d_ema_alpha=-0.1), "pid_delta_d_ema_alpha"),
    (lambda: PIDLagrangian().update(math.inf), "mean_ep_cost"),
    (lambda: make_lagrangian("sgd", 5.0, 1.0, 0.05), "lagrangian must be"),
])
def test_bad_settings_name_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_make_lagrangian_builds_each_kind():
    adam = make_lagrangian("adam", 3.0, 0.5, 0.1, penalty_param_loss=False)
    assert isinstance(adam, LagrangeMultiplier) and adam.cost_limit == 3.0 and adam.penalty_lr == 0.1
    assert adam.value == pytest.approx(0.5) and adam.penalty_param_loss is False
    pid = make_lagrangian("pid", 4.0, 0.25, 0.1, pid_kp=0.3)
    assert isinstance(pid, PIDLagrangian) and pid.cost_limit == 4.0 and pid.kp == 0.3 and pid.value == 0.25
