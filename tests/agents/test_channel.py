"""The channel agents (beyond the thesis): the penalty as its own advantage term of weight w.

Their buffer's ``A_p`` and combined advantage by hand, an agent that learns from the channel alone, the
thesis's agents refusing it, saved models that load as channel agents, and a short channel training run on
the real env, with the penalty wrapper in ``mode="channel"`` around it, that gives pinned digests of its
weights and per-epoch metrics, as ``tests/book/test_golden.py`` pins the thesis's agent (run in a fresh
process, so the numerics are pinned before torch loads).
"""

from __future__ import annotations

import clsafe  # noqa: F401  (first: pins the numerics before torch loads, clsafe.numerics)

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe import doctor
from clsafe.agents import (ChannelRolloutBuffer, CostRolloutBuffer, PPOLagrangian, PPOLagrangianChannel,
                           TRPOLagrangian, TRPOLagrangianChannel, agent_class)

ROOT = Path(__file__).resolve().parents[2]

#: The digests of :func:`channel_digests` under pinned numerics (as clsafe.doctor.GOLDEN for the base agent).
#: PPO-Lagrangian's pair changed with the fused update (the cost critic in PPO's minibatch pass, on the pinned
#: kernels); TRPO-Lagrangian's update is as it was. The metrics' digests changed again when the per-epoch rows gained
#: the critics' explained variance (``RewardEV``, ``CostEV``); the weights did not.
CHANNEL_GOLDEN = {
    "PPOLagrangian_metrics": "57f86c5455dd11e1",
    "PPOLagrangian_weights": "a4bd54880272f3ef",
    "TRPOLagrangian_metrics": "6c4d819b94827c61",
    "TRPOLagrangian_weights": "707ca7c57f62a824",
}

#: The short run: the env, seeds and budget of clsafe.doctor's digests, and the penalty in mode="channel".
RUN = {**doctor.GOLDEN_RUN, "d_s": 0.03, "P": 0.1, "w": 2.0}


def hazard_squares(layout):
    """chi-hat as a Formula: the layout's extents minus a square around every hazard (one clause each)."""
    import numpy as np

    from clsafe.support import Formula

    rows, clauses = [], []
    r = float(layout.hazards_size)
    for cx, cy in np.asarray(layout.hazards, dtype=float):
        base = len(rows)
        rows += [(1.0, 0.0, cx - r), (-1.0, 0.0, -(cx + r)), (0.0, 1.0, cy - r), (0.0, -1.0, -(cy + r))]
        clauses.append(tuple(range(base, base + 4)))
    return Formula.cnf(np.array(rows).reshape(-1, 3), clauses, area=layout.extents)


def channel_agent(algo: str, venv, run: dict):
    """The channel agent of ``algo``, chosen as the pipeline chooses it (:func:`clsafe.agents.agent_class`)."""
    from clsafe.agents import agent_class

    cls, kw = agent_class(algo, {"penalty_advantage_weight": run["w"]})
    assert cls.__name__ == f"{algo}Channel"
    if algo == "PPOLagrangian":
        kw["target_kl"] = 0.02
    return cls("MlpPolicy", venv, n_steps=run["n_steps"], batch_size=run["batch_size"], cost_limit=5.0,
               seed=run["seed"], **kw)


def channel_digests(run: dict | None = None) -> dict[str, str]:
    """Train each channel agent briefly on the penalised env; the digests of its weights and metrics rows."""
    import torch

    from clsafe.envs import make_layout, make_vec_env
    from clsafe.penalty import VecNeighbourhoodPenalty
    from clsafe.seeding import seed_everything

    run = {**RUN, **(run or {})}
    torch.set_num_threads(1)
    formula = hazard_squares(make_layout(run["env"], run["layout_seed"]))
    out = {}
    for algo in ("PPOLagrangian", "TRPOLagrangian"):
        seed_everything(run["seed"])
        venv = make_vec_env(run["env"], run["n_envs"], seed=run["seed"], layout_seed=run["layout_seed"])
        venv = VecNeighbourhoodPenalty(venv, formula, run["d_s"], P=run["P"], mode="channel")
        model = channel_agent(algo, venv, run)
        model.learn(run["total_timesteps"])
        assert model.rollout_buffer.penalties.any(), "the last rollout held no penalty: the channel term was not used"
        state = model.policy.state_dict()
        out[f"{algo}_weights"] = doctor._sha(*(k.encode() + state[k].detach().cpu().numpy().tobytes() for k in sorted(state)))
        out[f"{algo}_metrics"] = doctor._sha(json.dumps(model.epoch_metrics, sort_keys=True).encode())
        venv.close()
    return out


def _buffer(cls=ChannelRolloutBuffer, n_steps=4, n_envs=2, gamma=0.9, gae_lambda=0.5, **kw):
    return cls(n_steps, spaces.Box(0, 1, (1,)), spaces.Box(-1, 1, (1,)), device="cpu", n_envs=n_envs, gamma=gamma,
               gae_lambda=gae_lambda, **kw)


def test_the_penalty_advantage_is_the_discounted_penalty_to_go_within_each_episode():
    buf = _buffer(penalty_weight=0.5)
    pens = np.array([[1.0, 0.0], [0.0, 2.0], [4.0, 0.0], [0.0, 1.0]])
    starts = np.array([[1, 1], [0, 0], [1, 0], [0, 0]])  # env 0: a new episode starts at step 2
    for t in range(4):
        buf.add(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2), starts[t], th.zeros(2), th.zeros(2),
                cost=np.zeros(2), penalty=pens[t])
    buf.compute_returns_and_advantage(th.zeros(2), np.array([False, False]), th.zeros(2))
    k = 0.9 * 0.5
    want = np.array([[1.0, 2 * k + (k ** 3) * 1.0], [0.0, 2.0 + (k ** 2) * 1.0], [4.0, k * 1.0], [0.0, 1.0]])
    want[0, 0] = 1.0 + k * 0.0  # the episode of env 0 ends after step 1: step 2's 4.0 does not flow back
    np.testing.assert_allclose(buf.penalty_advantages, want, rtol=1e-6)

    rng = np.random.default_rng(0)
    buf.reward_advantages = rng.normal(size=(4, 2)).astype(np.float32)
    buf.cost_advantages = rng.normal(size=(4, 2)).astype(np.float32)
    ar = buf.reward_advantages.astype(np.float64)
    ar = (ar - ar.mean()) / (ar.std() + 1e-8)
    ac = buf.cost_advantages.astype(np.float64) - buf.cost_advantages.mean()
    ap = want - want.mean()
    buf.combine_advantages(2.0)
    np.testing.assert_allclose(buf.advantages, (ar - 0.5 * ap / ap.std() - 2.0 * ac) / 3.0, rtol=0, atol=1e-6)


def test_a_rollout_without_penalty_gets_the_thesis_advantage_and_a_channel_needs_w_above_0():
    rng = np.random.default_rng(1)
    a_r, a_c = rng.normal(size=(4, 2)).astype(np.float32), rng.normal(size=(4, 2)).astype(np.float32)
    plain, channel = _buffer(CostRolloutBuffer), _buffer(penalty_weight=2.0)
    for buf in (plain, channel):
        buf.reward_advantages, buf.cost_advantages = a_r, a_c
        buf.combine_advantages(1.5, normalize_cost=True)
    np.testing.assert_array_equal(channel.advantages, plain.advantages)  # no penalty: Eq. 4.4, bit for bit
    for w in (0.0, -1.0, float("nan"), None):
        with pytest.raises(ValueError, match="penalty_advantage_weight"):
            _buffer(penalty_weight=w)


class _Channel(gym.Env):
    """Toy env whose reward is 0 and whose info carries a penalty_channel of 1 when the action is positive."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        pen = 1.0 if float(np.asarray(action).reshape(-1)[0]) > 0 else 0.0
        return np.zeros(1, np.float32), 0.0, False, self.t >= 5, {"cost": 0.0, "penalty_channel": pen}


def _mean_action(model) -> float:
    obs = model.policy.obs_to_tensor(np.zeros((1, 1), np.float32))[0]
    with th.no_grad():
        return float(model.policy.get_distribution(obs).distribution.mean)


def test_an_agent_learns_from_the_channel_and_the_thesis_agents_refuse_it():
    model = PPOLagrangianChannel("MlpPolicy", DummyVecEnv([_Channel, _Channel]), n_steps=50, batch_size=50, seed=0,
                                 penalty_advantage_weight=1.0, policy_kwargs={"net_arch": [8]}, target_kl=None)
    assert isinstance(model.rollout_buffer, ChannelRolloutBuffer) and model.rollout_buffer.penalty_weight == 1.0
    before = _mean_action(model)
    model.learn(2000)
    assert _mean_action(model) < before - 0.05  # the only signal is the penalty of positive actions
    assert model.epoch_metrics[-1]["AverageEpRet"] == 0.0  # the reward itself was never touched
    for cls in (PPOLagrangian, TRPOLagrangian):
        plain = cls("MlpPolicy", DummyVecEnv([_Channel]), n_steps=10, batch_size=10, seed=0)
        with pytest.raises(ValueError, match=f"{cls.__name__} has no penalty term: .*PPOLagrangianChannel"):
            plain.learn(10)
    for w in (0.0, -1.0):
        with pytest.raises(ValueError, match="penalty_advantage_weight"):
            PPOLagrangianChannel("MlpPolicy", DummyVecEnv([_Channel]), penalty_advantage_weight=w)
    with pytest.raises(TypeError, match="penalty_advantage_weight"):  # the thesis's agents have no such argument
        PPOLagrangian("MlpPolicy", DummyVecEnv([_Channel]), penalty_advantage_weight=1.0)


def test_the_config_names_the_class_and_a_saved_channel_agent_loads_as_one(tmp_path):
    from stable_baselines3.common.save_util import load_from_zip_file

    from clsafe import pipeline

    assert agent_class("PPOLagrangian", pipeline.agent_kwargs("PPOLagrangian"))[0] is PPOLagrangian
    assert agent_class("TRPOLagrangian", {"penalty_advantage_weight": 0.5}) == (
        TRPOLagrangianChannel, {"penalty_advantage_weight": 0.5})
    config = {"algo": "PPOLagrangian", "agent_kwargs": pipeline.agent_kwargs("PPOLagrangian",
                                                                             {"penalty_advantage_weight": 2.0})}
    cls, kw = agent_class(config["algo"], config["agent_kwargs"])
    assert cls is PPOLagrangianChannel
    model = cls("MlpPolicy", DummyVecEnv([_Channel]), n_steps=10, batch_size=10, seed=0, **kw)
    model.learn(20)
    model.save(tmp_path / "model.zip")
    data, _, _ = load_from_zip_file(tmp_path / "model.zip")
    assert data["rollout_buffer_class"] is ChannelRolloutBuffer and data["penalty_advantage_weight"] == 2.0

    loaded = pipeline.AgentRun(tmp_path, config, []).model  # what the chapters load
    assert type(loaded) is PPOLagrangianChannel and loaded.penalty_advantage_weight == 2.0
    assert isinstance(loaded.rollout_buffer, ChannelRolloutBuffer) and loaded.rollout_buffer.penalty_weight == 2.0
    obs = np.linspace(-1, 1, 7, dtype=np.float32).reshape(-1, 1)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])

    # a model saved while the channel was a flag of PPOLagrangian stored the plain CostRolloutBuffer
    model.rollout_buffer_class = CostRolloutBuffer
    model.save(tmp_path / "old.zip")
    old = PPOLagrangianChannel.load(tmp_path / "old.zip", env=DummyVecEnv([_Channel]))
    assert type(old.rollout_buffer) is ChannelRolloutBuffer and old.rollout_buffer.penalty_weight == 2.0
    old.learn(10)  # and it trains on


def test_a_short_channel_run_gives_the_pinned_digests():
    from clsafe import numerics

    env = {k: v for k, v in os.environ.items() if k not in ("CLSAFE_NUMERICS", *numerics.pinned_environment())}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, __file__], env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == CHANNEL_GOLDEN


if __name__ == "__main__":
    print(json.dumps(channel_digests(), sort_keys=True))
