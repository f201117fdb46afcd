"""The pipeline on the batched env: agents train on clsafe.envs.make_vec_env, tests run batched by profile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe import pipeline
from clsafe.agents import PPOLagrangian, agent_class, evaluate
from clsafe.book import ARTIFACTS_ENV, Profile, load_book
from clsafe.envs import make_env
from clsafe.seeding import seed_everything

KNOBS = dict(load_book(Path(__file__).resolve().parents[2] / "book.toml").profiles["smoke"])
KNOBS.update(algo="PPOLagrangian", total_timesteps=1200, steps_per_epoch=600, n_envs=3, test_episodes=5)


@pytest.mark.timeout(300)
def test_first_agent_trains_as_on_the_dummy_vec_env_and_tests_batched(tmp_path, monkeypatch):
    th.set_num_threads(1)
    monkeypatch.setenv(ARTIFACTS_ENV, str(tmp_path / "store"))
    prof = Profile("batched", {**KNOBS, "test_batch": 3})
    run = pipeline.first_agent(prof, "PointGoal1", 0)

    # the same training on the DummyVecEnv path the pipeline used before: bit-identical
    cfg = run.config
    seed_everything(cfg["seed"])
    venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0) for _ in range(3)])
    venv.seed(cfg["seed"])
    cls, knobs = agent_class(cfg["algo"], cfg["agent_kwargs"])  # PPOLagrangian: the config names no channel
    assert cls is PPOLagrangian
    ref = cls("MlpPolicy", venv, n_steps=200, cost_limit=cfg["cost_limit"], seed=cfg["seed"],
              batch_size=600, target_kl=cfg["target_kl"], **knobs)
    ref.learn(1200)
    as_text = lambda rows: [{k: str(v) for k, v in r.items()} for r in rows]  # noqa: E731  (NaN is "nan" in metrics.json)
    assert as_text(ref.epoch_metrics) == as_text(run.metrics)
    assert ref.lam == run.model.lam
    for k, v in ref.policy.state_dict().items():
        assert th.equal(v, run.model.policy.state_dict()[k]), k

    batched = pipeline.test_agent(prof, run, progress=False)
    seed = pipeline.TEST_SEED_OFFSET + cfg["seed"]
    want = evaluate(run.model, "PointGoal1", 5, seed=seed, batch_size=3, env_kwargs={"layout_seed": 0})
    np.testing.assert_array_equal(batched["EpRet"], want.ep_ret)
    np.testing.assert_array_equal(batched["EpCost"], want.ep_cost)
    with np.load(batched["npz"]) as z:
        np.testing.assert_array_equal(z["positions"], want.positions)

    # test_batch = 1 keeps the one-env loop and its key; another batch is another artifact
    one = pipeline.test_agent(Profile("one", {**KNOBS, "test_batch": 1}), run, progress=False)
    legacy = evaluate(run.model, run.make_env(), 5, seed=seed)
    np.testing.assert_array_equal(one["EpRet"], legacy.ep_ret)
    assert len({one["hash"], batched["hash"],
                pipeline.test_agent(Profile("b2", {**KNOBS, "test_batch": 2}), run, progress=False)["hash"]}) == 3
