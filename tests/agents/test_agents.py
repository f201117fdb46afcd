"""PPO-/TRPO-Lagrangian: real training runs on a tiny constrained task, small budgets, CPU.

The tiny task (:class:`Tradeoff`): each of ``T`` steps the agent picks ``a in [-1, 1]``,
earns reward ``a`` and pays cost ``max(a, 0) ** 2``.  The reward-optimal policy ``a = 1``
costs ``T`` per episode; with the limit ``z`` the constrained optimum is
``a* = sqrt(z / T)`` (lambda* = 1 / (2 a*)), an interior point, so the Lagrangian settles.
"""

from __future__ import annotations

import csv
import math
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from clsafe.artifacts import STORE_VERSION
from clsafe.agents import PPOLagrangian, TRPOLagrangian, evaluate
from clsafe.agents.lagrange import LAMBDA_FLOOR, LagrangeMultiplier, PIDLagrangian
from clsafe.agents.metrics import METRIC_NAMES, metrics_table

th.set_num_threads(1)
TINY_NET = dict(net_arch=[16])


class Tradeoff(gym.Env):
    """Reward ``a``, cost ``max(a, 0)**2`` (or a fixed cost schedule); truncated (or terminated) after ``T`` steps."""

    def __init__(self, T: int = 10, fixed_cost: bool = False, with_cost: bool = True, terminate: bool = False,
                 penalty: float | None = None):
        self.T, self.fixed_cost, self.with_cost, self.terminate = T, fixed_cost, with_cost, terminate
        self.penalty = penalty  # mimic clsafe.penalty: reward - p with info["penalty"] = p
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.t = 0

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        cost = (1.0 if self.t < self.T else 0.0) if self.fixed_cost else max(a, 0.0) ** 2
        info = {"robot_xy": np.array([a, self.t / self.T])}
        if self.with_cost:
            info["cost"] = cost
        reward = a
        if self.penalty is not None:
            info["penalty"] = self.penalty
            reward = a - self.penalty
        end = self.t >= self.T
        return np.array([self.t / self.T], np.float32), reward, end and self.terminate, end and not self.terminate, info


def tiny_vec(n_envs=4, seed=0, **kw):
    return make_vec_env(lambda: Tradeoff(**kw), n_envs=n_envs, seed=seed)


# ---------------------------------------------------------------------------- the multiplier
def test_lagrange_multiplier_moves_with_the_violation_and_keeps_its_floor():
    lm = LagrangeMultiplier(cost_limit=5.0, penalty_init=1.0, penalty_lr=0.05)
    assert lm.value == pytest.approx(1.0, rel=1e-6)
    up = [lm.update(25.0) for _ in range(5)]
    assert all(b > a for a, b in zip([1.0] + up, up))
    down = [lm.update(0.0) for _ in range(60)]  # Adam's momentum carries it up for a few steps first
    assert down[-1] < up[-1] and all(b < a for a, b in zip(down[-10:], down[-9:]))
    floor = LagrangeMultiplier(cost_limit=5.0, penalty_init=0.0)
    for _ in range(50):
        floor.update(0.0)
    assert floor.value == pytest.approx(LAMBDA_FLOOR, rel=1e-3)
    with pytest.raises(ValueError, match="cost_limit"):
        LagrangeMultiplier(cost_limit=-1)
    with pytest.raises(ValueError, match="penalty_lr"):
        LagrangeMultiplier(penalty_lr=0)
    with pytest.raises(ValueError, match="mean_ep_cost"):
        lm.update(float("nan"))


def test_pid_lagrangian_integrates_the_violation_and_returns_to_zero():
    pid = PIDLagrangian(cost_limit=5.0, pid_kp=0.1, pid_ki=0.05, pid_kd=0.0)
    lams = [pid.update(15.0) for _ in range(20)]
    assert lams[-1] > lams[0] > 0 and all(b >= a for a, b in zip(lams, lams[1:]))
    for _ in range(200):
        last = pid.update(0.0)
    assert last == 0.0
    restored = PIDLagrangian(cost_limit=5.0, pid_kp=0.1, pid_ki=0.05, pid_kd=0.0)
    restored.load_state_dict(pid.state_dict())
    assert restored.update(9.0) == pytest.approx(pid.update(9.0))
    with pytest.raises(ValueError, match="pid_d_delay"):
        PIDLagrangian(pid_d_delay=0)


# ---------------------------------------------------------------------------- learning
def test_ppo_lagrangian_meets_the_limit_where_plain_ppo_violates_it():
    # z = 2: a* = sqrt(0.2) = 0.45, lambda* = 1.1, return T * a* = 4.5 (less for a stochastic policy)
    z, tol = 2.0, 0.5  # tolerance: lambda oscillates around its optimum, the cost around z
    model = PPOLagrangian(
        "MlpPolicy", tiny_vec(seed=0), n_steps=64, batch_size=64, cost_limit=z, penalty_lr=0.1, seed=0,
        policy_kwargs=dict(TINY_NET, log_std_init=-1.0),
    )
    model.learn(12_000)
    table = metrics_table(model.epoch_metrics)
    final_cost = float(np.mean(table["AverageEpCost"][-5:]))
    final_ret = float(np.mean(table["AverageEpRet"][-5:]))
    assert final_cost <= z + tol, f"PPOLagrangian ends at mean EpCost {final_cost:.2f} > z + tol"
    assert table["AverageEpCost"].max() > z, "the run should have pushed past the limit before lambda caught up"
    assert model.lam > 0.5, "lambda must be active (lambda* = 1.1 on this task)"
    assert final_ret > 1.0, "the agent must trade reward for cost, not retreat to the safe a = -1 (return -10)"

    plain = PPO(
        "MlpPolicy", tiny_vec(seed=0), n_steps=64, batch_size=64, seed=0, policy_kwargs=dict(TINY_NET, log_std_init=-1.0)
    )
    plain.learn(6_000)
    plain_cost = evaluate(plain, Tradeoff(), n_episodes=5).average_ep_cost
    assert plain_cost > 3 * z, f"plain PPO should violate the limit on this task, got {plain_cost:.2f}"


def test_lambda_stays_at_its_floor_when_the_limit_is_never_reached():
    # max EpCost is T = 10 < z = 100
    model = PPOLagrangian(
        "MlpPolicy", tiny_vec(seed=1), n_steps=64, batch_size=64, cost_limit=100.0, penalty_init=0.0, seed=1,
        policy_kwargs=TINY_NET,
    )
    model.learn(2_000)
    lams = [row["Lambda"] for row in model.epoch_metrics]
    assert len(lams) >= 7
    assert max(lams) <= 2 * LAMBDA_FLOOR

    decaying = TRPOLagrangian(
        "MlpPolicy", tiny_vec(seed=1), n_steps=64, batch_size=64, cost_limit=100.0, penalty_init=1.0, seed=1,
        policy_kwargs=TINY_NET,
    )
    decaying.learn(1_000)
    lams = [row["Lambda"] for row in decaying.epoch_metrics]
    assert all(b < a for a, b in zip([1.0] + lams, lams))


# ---------------------------------------------------------------------------- cost GAE
class _GrabBuffer(BaseCallback):
    def __init__(self):
        super().__init__()
        self.snap = None

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if self.snap is None:
            buf = self.model.rollout_buffer
            pol = self.model.policy
            with th.no_grad():
                vc_terminal = float(pol.predict_cost_values(th.tensor([[1.0]]))[0, 0])  # obs at t = T
                vc_last = float(pol.predict_cost_values(th.as_tensor(self.model._last_obs))[0, 0])
            self.snap = {
                name: getattr(buf, name).copy()
                for name in ("costs", "cost_values", "cost_advantages", "cost_returns", "actions", "episode_starts",
                             "reward_advantages", "advantages")
            }
            self.snap.update(vc_terminal=vc_terminal, vc_last=vc_last, lam=self.model.lam)


def test_cost_gae_equals_a_hand_computation_including_truncated_episodes():
    cg, cl = 0.9, 0.8  # distinct from gamma/gae_lambda so a mix-up shows
    model = PPOLagrangian(
        "MlpPolicy", tiny_vec(n_envs=1, T=3), n_steps=7, batch_size=7, cost_gamma=cg, cost_lam=cl,
        gamma=0.99, gae_lambda=0.95, seed=0, policy_kwargs=TINY_NET,
    )
    grab = _GrabBuffer()
    model.learn(7, callback=grab)
    s = grab.snap
    a = np.clip(s["actions"][:, 0, 0], -1, 1)
    raw = np.maximum(a, 0.0) ** 2  # the env's cost per step
    v = s["cost_values"][:, 0]
    # episodes: steps 0-2 and 3-5 are truncated at T=3, step 6 is cut off by the rollout
    ends = {2: "truncated", 5: "truncated", 6: "cutoff"}
    stored = raw.copy()
    for t, kind in ends.items():
        if kind == "truncated":
            stored[t] += cg * s["vc_terminal"]  # time-out bootstrap, as SB3 does for rewards
    np.testing.assert_allclose(s["costs"][:, 0], stored, rtol=1e-5, atol=1e-6)

    adv = np.zeros(7)
    for t in range(7):
        end = min(e for e in ends if e >= t)
        total = 0.0
        for k in range(t, end + 1):
            if k < end:
                delta = stored[k] + cg * v[k + 1] - v[k]
            elif ends[end] == "truncated":
                delta = stored[k] - v[k]  # the bootstrap is already in stored[k]
            else:
                delta = stored[k] + cg * s["vc_last"] - v[k]
            total += (cg * cl) ** (k - t) * delta
        adv[t] = total
    np.testing.assert_allclose(s["cost_advantages"][:, 0], adv, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(s["cost_returns"][:, 0], adv + v, rtol=1e-4, atol=1e-5)

    # the combined advantage (A_r and A_c each centred and at unit std) over the full batch, Eq. 4.4
    ar = s["reward_advantages"][:, 0].astype(np.float64)
    ar = (ar - ar.mean()) / (ar.std() + 1e-8)
    ac = adv - adv.mean()
    ac = ac / (ac.std() + 1e-8)
    lam = s["lam"]
    np.testing.assert_allclose(s["advantages"][:, 0], (ar - lam * ac) / (1 + lam), rtol=1e-4, atol=1e-5)


# ---------------------------------------------------------------------------- metrics
def test_episode_cost_is_summed_over_steps_not_copied_from_the_last_step(tmp_path):
    # cost 1 at every step but the last: EpCost = T - 1; Monitor's last-step info would say 0
    T = 5
    model = PPOLagrangian(
        "MlpPolicy", tiny_vec(n_envs=2, T=T, fixed_cost=True, penalty=0.25), n_steps=20, batch_size=20, seed=0,
        policy_kwargs=TINY_NET,
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(80)
    assert len(model.epoch_metrics) == 2
    for row in model.epoch_metrics:
        assert list(row) == list(METRIC_NAMES)
        assert row["Episodes"] == 8
        assert row["AverageEpCost"] == pytest.approx(T - 1)
        assert row["EpLen"] == pytest.approx(T)
        assert row["AverageEpPenalty"] == pytest.approx(0.25 * T)
    assert model.epoch_metrics[-1]["CostRate"] == pytest.approx((T - 1) / T)
    assert {e["c"] for e in model.ep_info_buffer} == {float(T - 1)}
    with open(tmp_path / "progress.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[-1]["safe/AverageEpCost"]) == pytest.approx(T - 1)
    assert float(rows[-1]["safe/Lambda"]) == pytest.approx(model.epoch_metrics[-1]["Lambda"])
    plain = PPOLagrangian("MlpPolicy", tiny_vec(n_envs=2, T=T), n_steps=20, batch_size=20, seed=0, policy_kwargs=TINY_NET)
    plain.learn(40)
    assert plain.epoch_metrics[-1]["AverageEpPenalty"] == 0.0


@pytest.mark.parametrize("cls", [PPOLagrangian, TRPOLagrangian])
def test_the_cost_critic_learns_the_discounted_cost_to_go(cls):
    # cost 1 at steps 1..T-1, 0 at step T, then termination (no bootstrap):
    # V_C(t / T) = sum_{k < T-1-t} gamma_c^k, whatever the policy
    T, gc = 5, 0.9
    model = cls("MlpPolicy", tiny_vec(T=T, fixed_cost=True, terminate=True), n_steps=50, batch_size=50, cost_gamma=gc, seed=0,
                policy_kwargs=dict(net_arch=[32]), learning_rate=3e-3)
    before = [p.detach().clone() for p in model.policy.cost_value_net.parameters()]
    model.learn(4_000)
    assert all(not th.equal(b, p) for b, p in zip(before, model.policy.cost_value_net.parameters()))
    obs = th.tensor([[t / T] for t in range(T)], dtype=th.float32)
    with th.no_grad():
        pred = model.policy.predict_cost_values(obs).flatten().numpy()
    target = np.array([sum(gc**k for k in range(T - 1 - t)) for t in range(T)])
    np.testing.assert_allclose(pred, target, atol=0.25)


def test_evaluate_reports_the_thesis_metrics_and_positions():
    env = Tradeoff(T=10)
    model = PPOLagrangian("MlpPolicy", tiny_vec(), n_steps=32, batch_size=32, seed=0, policy_kwargs=TINY_NET)
    res = evaluate(model, env, n_episodes=3, record_every=5, seed=0)
    assert res.ep_len.tolist() == [10, 10, 10]
    assert res.positions.shape == (6, 2)  # steps 5 and 10 of 3 episodes
    assert res.position_episode.tolist() == [0, 0, 1, 1, 2, 2]
    assert res.position_step.tolist() == [5, 10] * 3
    np.testing.assert_allclose(res.positions[:, 1], [0.5, 1.0] * 3)
    np.testing.assert_allclose(res.position_ep_cost, np.repeat(res.ep_cost, 2))
    assert res["PercentageSafe"] == pytest.approx(100.0 * np.mean(res.ep_cost == 0))
    assert res["AverageEpRet"] == pytest.approx(np.mean(res.ep_ret))
    with pytest.raises(ValueError, match="record_every"):
        evaluate(model, env, n_episodes=1, record_every=0)
    with pytest.raises(ValueError, match="batch_size and env_kwargs are for a VecEnv"):  # a VecEnv runs batched
        evaluate(model, env, n_episodes=1, batch_size=2)
    batched = evaluate(model, tiny_vec(), n_episodes=3, record_every=5, seed=0)  # tests/agents/test_evaluate_batched.py
    assert batched.ep_len.tolist() == [10, 10, 10] and batched.position_step.tolist() == [5, 10] * 3


# ---------------------------------------------------------------------------- save / load / seeds
@pytest.mark.parametrize("cls,lagrangian", [(PPOLagrangian, "adam"), (TRPOLagrangian, "adam"), (PPOLagrangian, "pid")])
def test_save_load_keeps_actions_lambda_and_the_cost_critic(tmp_path, cls, lagrangian):
    model = cls(
        "MlpPolicy", tiny_vec(), n_steps=32, batch_size=32, cost_limit=0.5, lagrangian=lagrangian, seed=0,
        policy_kwargs=TINY_NET,
    )
    model.learn(256)
    assert model.lam != pytest.approx(1.0 if lagrangian == "adam" else 0.0)
    path = model.save(tmp_path / "agent.zip") or tmp_path / "agent.zip"
    loaded = cls.load(path, env=tiny_vec())
    obs = np.linspace(0, 1, 21, dtype=np.float32)[:, None]
    a0, _ = model.predict(obs, deterministic=True)
    a1, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a0, a1)
    assert loaded.lam == model.lam
    with th.no_grad():
        t = th.as_tensor(obs)
        np.testing.assert_array_equal(model.policy.predict_cost_values(t), loaded.policy.predict_cost_values(t))
    assert loaded.epoch_metrics == model.epoch_metrics
    if lagrangian == "adam":
        s0, s1 = model.lagrange.optimizer.state_dict(), loaded.lagrange.optimizer.state_dict()
        assert s0["state"][0]["step"] == s1["state"][0]["step"]
        assert th.equal(s0["state"][0]["exp_avg"], s1["state"][0]["exp_avg"])
    loaded.learn(64, reset_num_timesteps=False)  # resumes: one more 128-step rollout, the table grows
    assert len(loaded.epoch_metrics) == len(model.epoch_metrics) + 1
    assert loaded.epoch_metrics[-1]["TotalEnvInteracts"] == model.num_timesteps + 128


@pytest.mark.parametrize("cls", [PPOLagrangian, TRPOLagrangian])
def test_same_seed_gives_the_same_training(cls):
    def run():
        m = cls("MlpPolicy", tiny_vec(seed=3), n_steps=32, batch_size=32, cost_limit=0.5, seed=3, policy_kwargs=TINY_NET)
        m.learn(320)
        return m

    m1, m2 = run(), run()
    assert m1.epoch_metrics == m2.epoch_metrics
    for p1, p2 in zip(m1.policy.parameters(), m2.policy.parameters()):
        assert th.equal(p1, p2)
    m3 = cls("MlpPolicy", tiny_vec(seed=4), n_steps=32, batch_size=32, cost_limit=0.5, seed=4, policy_kwargs=TINY_NET)
    m3.learn(320)
    assert m3.epoch_metrics != m1.epoch_metrics


# ---------------------------------------------------------------------------- bad input
def test_bad_input_raises_clear_errors():
    with pytest.raises(KeyError, match="cost"):
        PPOLagrangian("MlpPolicy", tiny_vec(with_cost=False), n_steps=16, batch_size=16).learn(16)
    with pytest.raises(ValueError, match="lagrangian"):
        PPOLagrangian("MlpPolicy", tiny_vec(), lagrangian="sgd")
    with pytest.raises(ValueError, match="pid_kwargs"):
        PPOLagrangian("MlpPolicy", tiny_vec(), pid_kwargs={"pid_kp": 1.0})
    with pytest.raises(ValueError, match="cost_gamma"):
        PPOLagrangian("MlpPolicy", tiny_vec(), n_steps=16, batch_size=16, cost_gamma=1.5)
    from stable_baselines3.common.buffers import RolloutBuffer

    with pytest.raises(ValueError, match="rollout_buffer_class"):
        PPOLagrangian("MlpPolicy", tiny_vec(), n_steps=16, batch_size=16, rollout_buffer_class=RolloutBuffer)
    with pytest.raises(ValueError, match="env is required"):
        PPOLagrangian("MlpPolicy")


# ---------------------------------------------------------------------------- the real env
@pytest.mark.parametrize("cls", [PPOLagrangian, TRPOLagrangian])
def test_both_algorithms_train_a_few_hundred_steps_on_point_goal1(cls):
    import clsafe.envs  # noqa: F401  (registers the gym ids)

    env = make_vec_env("clsafe/PointGoal1-v0", n_envs=2, seed=0)
    model = cls("MlpPolicy", env, n_steps=150, batch_size=100, seed=0, policy_kwargs=dict(net_arch=[32, 32]))
    model.learn(600)
    assert model.num_timesteps == 600
    assert len(model.epoch_metrics) == 2
    assert all(math.isfinite(row["CostRate"]) and row["CostRate"] >= 0 for row in model.epoch_metrics)
    assert model.policy.observation_space.shape == (44,)
    res = evaluate(model, gym.make("clsafe/PointGoal1-v0"), n_episodes=1, record_every=5, seed=0)
    assert res.ep_len[0] == 1000 and res.positions.shape == (200, 2)
    assert np.all(np.isfinite(res.positions))
    hop = np.linalg.norm(np.diff(res.positions, axis=0), axis=1)
    assert hop.max() < 0.5 and hop.mean() > 0  # the robot moves, by small steps (5 env steps per record)


def test_combine_advantages_normalises_the_cost_term_only_on_request():
    from clsafe.agents.buffers import CostRolloutBuffer

    buf = CostRolloutBuffer(4, spaces.Box(0, 1, (1,)), spaces.Box(-1, 1, (1,)), device="cpu", n_envs=2)
    rng = np.random.default_rng(0)
    buf.reward_advantages = rng.normal(3.0, 2.0, (4, 2)).astype(np.float32)
    buf.cost_advantages = rng.normal(50.0, 30.0, (4, 2)).astype(np.float32)
    ar = buf.reward_advantages.astype(np.float64)
    ar = (ar - ar.mean()) / (ar.std() + 1e-8)
    ac = buf.cost_advantages.astype(np.float64) - buf.cost_advantages.mean()
    buf.combine_advantages(2.0)
    np.testing.assert_allclose(buf.advantages, (ar - 2.0 * ac) / 3.0, rtol=1e-5)
    buf.combine_advantages(2.0, normalize_cost=True)
    np.testing.assert_allclose(buf.advantages, (ar - 2.0 * ac / ac.std()) / 3.0, rtol=1e-5)
    with pytest.raises(ValueError, match="lam"):
        buf.combine_advantages(-1.0)


@pytest.mark.parametrize("cls", [PPOLagrangian, TRPOLagrangian])
def test_log_std_init_sets_the_initial_exploration_and_survives_save_load(cls, tmp_path):
    env = make_vec_env(lambda: Tradeoff(), n_envs=1, seed=0)
    model = cls("MlpPolicy", env, n_steps=20, batch_size=20, seed=0, policy_kwargs=TINY_NET, log_std_init=-0.5)
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), -0.5)
    model.save(tmp_path / "m.zip")
    loaded = cls.load(tmp_path / "m.zip", device="cpu")
    np.testing.assert_allclose(loaded.policy.log_std.detach().numpy(), -0.5)
    default = cls("MlpPolicy", env, n_steps=20, batch_size=20, seed=0, policy_kwargs=TINY_NET)
    np.testing.assert_allclose(default.policy.log_std.detach().numpy(), 0.0)  # SB3's default when not set
    with pytest.raises(ValueError, match="log_std_init"):
        cls("MlpPolicy", env, n_steps=20, batch_size=20, policy_kwargs={**TINY_NET, "log_std_init": -1.0}, log_std_init=-0.5)


def test_stochastic_evaluation_is_reproducible_under_a_seed():
    env = make_vec_env(lambda: Tradeoff(), n_envs=1, seed=0)
    model = PPOLagrangian("MlpPolicy", env, n_steps=20, batch_size=20, seed=0, policy_kwargs=TINY_NET)
    runs = [evaluate(model, Tradeoff(), n_episodes=3, deterministic=False, seed=7) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].ep_ret, runs[1].ep_ret)
    other = evaluate(model, Tradeoff(), n_episodes=3, deterministic=False, seed=8)
    assert not np.array_equal(runs[0].ep_ret, other.ep_ret)  # the seed does drive the sampled actions


def test_random_policy_is_seeded_bounded_and_checks_its_space():
    from clsafe.agents import RandomPolicy

    box = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    a = [RandomPolicy(box, seed=3).predict(None)[0] for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])  # same seed, same first action
    acts = np.array([RandomPolicy(box, seed=0).predict(None)[0]] + [p for p, _ in
                    (RandomPolicy(box, seed=1).predict(None) for _ in range(50))])
    assert acts.dtype == np.float32 and (acts >= -1).all() and (acts <= 1).all()
    with pytest.raises(ValueError, match="bounded Box"):
        RandomPolicy(spaces.Box(-np.inf, np.inf, (2,)))


def test_test_random_is_a_cached_reproducible_baseline(monkeypatch, tmp_path):
    from clsafe import book, pipeline

    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path))
    prof = book.profile("smoke")
    t1 = pipeline.test_random(prof, "PointGoal1", 0, n_episodes=2, progress=False)
    assert t1["agent"] == "random" and len(t1["EpRet"]) == 2 and t1["EpLen"].tolist() == [1000, 1000]
    shutil.rmtree(tmp_path / f"v{STORE_VERSION}" / "smoke")
    t2 = pipeline.test_random(prof, "PointGoal1", 0, n_episodes=2, progress=False)  # rebuilt from scratch
    np.testing.assert_array_equal(t1["EpRet"], t2["EpRet"])
    np.testing.assert_array_equal(t1["EpCost"], t2["EpCost"])
    assert t1["hash"] == t2["hash"]
