"""Resumable runs: training checkpoints and the book runner, interrupted and resumed.

* In-process: a training interrupted after a checkpoint and resumed with
  :func:`clsafe.checkpoint.resume_or_start` ends with bit-identical parameters, optimizer
  state, lambda and metrics rows to an uninterrupted one; half-written checkpoints are
  never loaded.
* SLOW (subprocesses, a few seconds each): a training process is SIGKILLed after its first
  checkpoint appears, rerun, and compared with an uninterrupted process; a book run is
  SIGKILLed (runner and kernel) while an artifact is being built, rerun, and the complete
  artifact is reused while the partial one is discarded and rebuilt.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import nbformat
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from clsafe.artifacts import STORE_VERSION
from clsafe.agents import PPOLagrangian, TRPOLagrangian
from clsafe.checkpoint import (
    FORMAT,
    EpochCheckpoints,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    resume_or_start,
    save_checkpoint,
)
from clsafe.envs import make_env

ROOT = Path(__file__).resolve().parents[2]
TOTAL = 1400  # 7 epochs of 2 envs x 100 steps


def _build(algo=PPOLagrangian, penalty: bool = False):
    def build():
        th.manual_seed(0)
        venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0, num_steps=150) for _ in range(2)])
        venv.seed(0)
        if penalty:
            from clsafe.penalty import AdaptivePenalty, VecNeighbourhoodPenalty
            from clsafe.support import Formula

            f = Formula.cnf(np.array([[1.0, 0.0, 0.5]]), ((0,),))  # safe where x <= 0.5
            venv = VecNeighbourhoodPenalty(venv, f, 0.02, P=AdaptivePenalty(P_init=0.1))
        kw = dict(batch_size=100, n_epochs=2) if algo is PPOLagrangian else dict(batch_size=200)
        return algo("MlpPolicy", venv, n_steps=100, seed=0, cost_limit=1.0, policy_kwargs=dict(net_arch=[16]), **kw)

    return build


class Interrupt(BaseCallback):
    """Raise (as a crash would end the process) once ``at`` steps are done."""

    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise KeyboardInterrupt(f"interrupted at {self.num_timesteps}")
        return True


def _assert_same_training(a, b):
    np.testing.assert_equal(a.epoch_metrics, b.epoch_metrics)  # NaN-aware: epochs without episodes
    assert a.num_timesteps == b.num_timesteps
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert th.equal(sa[k], sb[k]), k
    oa, ob = a.policy.optimizer.state_dict()["state"], b.policy.optimizer.state_dict()["state"]
    for k in oa:
        for name in oa[k]:
            assert th.equal(th.as_tensor(oa[k][name]), th.as_tensor(ob[k][name])), (k, name)
    assert a.lam == b.lam
    assert a.lagrange.state_dict().keys() == b.lagrange.state_dict().keys()
    for k, v in a.lagrange.state_dict().items():
        assert th.equal(v, b.lagrange.state_dict()[k])


# ---------------------------------------------------------------------------- in-process
@pytest.mark.timeout(120)
@pytest.mark.parametrize("algo,penalty", [(PPOLagrangian, False), (TRPOLagrangian, True)])
def test_interrupted_training_resumes_to_the_same_result(tmp_path, algo, penalty):
    th.set_num_threads(1)
    full = resume_or_start(tmp_path / "full", _build(algo, penalty), TOTAL, every_epochs=2, verbose=False)
    assert full.num_timesteps == TOTAL and len(full.epoch_metrics) == 7
    assert [c.num_timesteps for c in list_checkpoints(tmp_path / "full")] == [1200, 1400]  # keep=2, final included

    with pytest.raises(KeyboardInterrupt):
        resume_or_start(tmp_path / "cut", _build(algo, penalty), TOTAL, every_epochs=2, callback=Interrupt(900),
                        verbose=False)
    cp = latest_checkpoint(tmp_path / "cut")
    assert cp is not None and cp.num_timesteps == 800 and cp.epochs == 4 and cp.env_stored
    lines: list[str] = []
    resumed = resume_or_start(tmp_path / "cut", _build(algo, penalty), TOTAL, every_epochs=2, log=lines.append)
    assert lines and "ckpt-000000000800" in lines[0] and "800/1400" in lines[0]
    _assert_same_training(full, resumed)
    if penalty:  # the adaptive coefficient's state travelled with the pickled VecEnv
        assert full.get_env().coefficient.history == resumed.get_env().coefficient.history
    # a finished run resumes to itself without training
    again = resume_or_start(tmp_path / "cut", _build(algo, penalty), TOTAL, every_epochs=2, verbose=False)
    _assert_same_training(full, again)


@pytest.mark.timeout(120)
def test_partial_and_foreign_checkpoints_are_never_loaded(tmp_path):
    th.set_num_threads(1)
    d = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        resume_or_start(d, _build(), 800, every_epochs=1, keep=5, callback=Interrupt(500), verbose=False)
    good = latest_checkpoint(d)
    assert good is not None and good.num_timesteps == 400
    # what a kill leaves: a temp dir mid-write, a renamed dir without state.json, a wrong format, a torn state.json
    (d / ".tmp-ckpt-abc").mkdir()
    (d / ".tmp-ckpt-abc" / "model.zip").write_bytes(b"partial")
    for n, state in ((600, None), (700, {"format": "other/1", "num_timesteps": 700}), (750, "{\"format\": \"clsafe.ch")):
        p = d / f"ckpt-{n:012d}"
        p.mkdir()
        (p / "model.zip").write_bytes(b"not a zip")
        if state is not None:
            (p / "state.json").write_text(state if isinstance(state, str) else json.dumps(state))
    # a complete-looking state.json whose number disagrees with the directory name
    fake = d / f"ckpt-{900:012d}"
    fake.mkdir()
    (fake / "model.zip").write_bytes(b"x")
    (fake / "state.json").write_text(json.dumps({"format": FORMAT, "num_timesteps": 5, "epochs": 1, "algo": "x:y",
                                                 "env_stored": True}))
    assert [c.num_timesteps for c in list_checkpoints(d)] == [200, 400]
    with pytest.raises(ValueError, match="not a complete clsafe checkpoint"):
        load_checkpoint(d / f"ckpt-{600:012d}")
    model = resume_or_start(d, _build(), 800, every_epochs=1, keep=5, verbose=False)
    assert model.num_timesteps == 800
    assert not (d / ".tmp-ckpt-abc").exists()  # swept by the next save
    ref = resume_or_start(tmp_path / "ref", _build(), 800, every_epochs=1, verbose=False)
    _assert_same_training(ref, model)


def test_checkpoint_arguments_are_checked(tmp_path):
    with pytest.raises(ValueError, match="every_epochs"):
        EpochCheckpoints(tmp_path, every_epochs=0)
    with pytest.raises(ValueError, match="keep"):
        EpochCheckpoints(tmp_path, keep=0)
    with pytest.raises(ValueError, match="total_timesteps"):
        resume_or_start(tmp_path, _build(), 0)
    with pytest.raises(ValueError, match="not a complete clsafe checkpoint"):
        load_checkpoint(tmp_path / "nothing")


@pytest.mark.timeout(60)
def test_unpicklable_env_resumes_with_a_reset(tmp_path):
    """Without a stored env the resumed run resets it: same weights and RNG, episodes in progress dropped."""
    th.set_num_threads(1)
    model = _build()()
    model.learn(400)
    venv = model.get_env()
    model.env = _Unpicklable(venv)
    with pytest.warns(RuntimeWarning, match="cannot be pickled"):
        cp = save_checkpoint(model, tmp_path)
    assert not cp.env_stored and not (cp.path / "env.pkl").exists()
    with pytest.raises(ValueError, match="pass env="):
        load_checkpoint(cp)
    fresh = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0, num_steps=150) for _ in range(2)])
    loaded = load_checkpoint(cp, env=fresh)
    assert loaded._last_obs is None and loaded.num_timesteps == 400
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps == 600 and len(loaded.epoch_metrics) == 3


class _Unpicklable:
    """A VecEnv stand-in that refuses pickling (as a SubprocVecEnv's pipes do)."""

    def __init__(self, venv):
        self._venv = venv

    def __getattr__(self, name):
        return getattr(self._venv, name)

    def __reduce__(self):
        raise TypeError("cannot pickle a pipe")


# ---------------------------------------------------------------------------- SLOW: SIGKILL a training process
TRAIN_SCRIPT = textwrap.dedent('''
    import hashlib, json, sys, time
    from pathlib import Path
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv
    from clsafe.agents import PPOLagrangian
    from clsafe.checkpoint import latest_checkpoint, resume_or_start
    from clsafe.envs import make_env
    from clsafe.seeding import seed_everything

    out, total, pause = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    th.set_num_threads(1)

    def build():
        seed_everything(0)
        venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0, num_steps=150) for _ in range(2)])
        venv.seed(0)
        return PPOLagrangian("MlpPolicy", venv, n_steps=100, batch_size=100, n_epochs=2, seed=0, cost_limit=1.0,
                             policy_kwargs=dict(net_arch=[16]))

    class Pause(BaseCallback):  # leaves the test time to kill the process between checkpoints
        def _on_step(self): return True
        def _on_rollout_end(self): time.sleep(pause)

    before = latest_checkpoint(out / "ckpt")
    model = resume_or_start(out / "ckpt", build, total, every_epochs=1, callback=Pause(), verbose=False)
    h = hashlib.sha256()
    for k, v in sorted(model.policy.state_dict().items()):
        h.update(k.encode()); h.update(v.numpy().tobytes())
    res = {"resumed_from": None if before is None else before.num_timesteps, "params": h.hexdigest(),
           "lam": model.lam, "num_timesteps": model.num_timesteps,
           "metrics": json.loads(json.dumps(model.epoch_metrics, default=float).replace("NaN", '"nan"'))}
    (out / "result.json").write_text(json.dumps(res, sort_keys=True))
''')


def _train_proc(script: Path, out: Path, total: int, pause: float) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, str(script), str(out), str(total), str(pause)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.timeout(240)
def test_slow_sigkilled_training_resumes_to_the_uninterrupted_result(tmp_path):
    script = tmp_path / "train.py"
    script.write_text(TRAIN_SCRIPT)
    total = 1200
    (tmp_path / "ref").mkdir()
    (tmp_path / "cut").mkdir()
    ref = _train_proc(script, tmp_path / "ref", total, 0.0)
    cut = _train_proc(script, tmp_path / "cut", total, 0.5)
    deadline = time.monotonic() + 150
    while latest_checkpoint(tmp_path / "cut" / "ckpt") is None:
        assert cut.poll() is None, f"the run ended before its first checkpoint: {cut.stdout.read()}"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.05)
    cut.send_signal(signal.SIGKILL)
    cut.wait(timeout=30)
    assert cut.returncode == -signal.SIGKILL
    done = latest_checkpoint(tmp_path / "cut" / "ckpt").num_timesteps
    assert 0 < done < total and not (tmp_path / "cut" / "result.json").exists()

    again = _train_proc(script, tmp_path / "cut", total, 0.0)
    assert again.wait(timeout=150) == 0, again.stdout.read()
    assert ref.wait(timeout=150) == 0, ref.stdout.read()
    r_ref = json.loads((tmp_path / "ref" / "result.json").read_text())
    r_cut = json.loads((tmp_path / "cut" / "result.json").read_text())
    assert r_ref["resumed_from"] is None
    assert r_cut["resumed_from"] is not None and r_cut["resumed_from"] >= done
    assert r_cut["num_timesteps"] == r_ref["num_timesteps"] == total
    assert r_cut["metrics"] == r_ref["metrics"]
    assert r_cut["lam"] == r_ref["lam"]
    assert r_cut["params"] == r_ref["params"]


# ---------------------------------------------------------------------------- SLOW: SIGKILL the book runner
CHAPTER = '''
import os, time
from pathlib import Path
from clsafe import book

store = book.store(book.profile())
log = Path(os.environ["RELIABILITY_LOG"])

def build_a(out):
    with log.open("a") as fh:
        fh.write("build a\\n")
    (out / "a.txt").write_text("complete a")

def build_b(out):
    with log.open("a") as fh:
        fh.write("build b\\n")
    (out / "b.txt").write_text("half")
    if os.environ.get("RELIABILITY_SLEEP"):
        (log.parent / "kernel.pid").write_text(str(os.getpid()))
        time.sleep(300)
    (out / "b.txt").write_text("complete b")

pa = store.get_or_build("thing", {"name": "a"}, build_a)
pb = store.get_or_build("thing", {"name": "b"}, build_b)
assert (pa / "a.txt").read_text() == "complete a"
assert (pb / "b.txt").read_text() == "complete b", "a partial artifact was loaded"
'''


def _fake_book(root: Path) -> None:
    (root / "notebooks").mkdir(parents=True)
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# Builds two artifacts"), nbformat.v4.new_code_cell(CHAPTER)]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, root / "notebooks" / "00_build.ipynb")
    (root / "book.toml").write_text(textwrap.dedent('''
        [book]
        title = "Kill test"
        src = "notebooks"
        [clsafe]
        chapters = [{ file = "00_build.ipynb", timeout = 400 }]
        [clsafe.defaults]
        [clsafe.profiles.standard]
        description = "d"
    '''))


@pytest.mark.timeout(300)
def test_slow_sigkilled_book_run_reuses_complete_and_discards_partial_artifacts(tmp_path):
    root = tmp_path / "book"
    _fake_book(root)
    log = tmp_path / "log.txt"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLSAFE_")}
    env.update(CLSAFE_ROOT=str(root), CLSAFE_ARTIFACTS_DIR=str(tmp_path / "artifacts"), PYTHONPATH=str(ROOT),
               RELIABILITY_LOG=str(log))
    cmd = [sys.executable, "-m", "clsafe.book", "run", "--profile", "standard", "--build-dir", str(tmp_path / "build")]
    run = subprocess.Popen(cmd, env=dict(env, RELIABILITY_SLEEP="1"), start_new_session=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pid_file = tmp_path / "kernel.pid"
    deadline = time.monotonic() + 180
    while not pid_file.exists():
        assert run.poll() is None, f"the runner ended early: {run.stdout.read()}"
        assert time.monotonic() < deadline, "the chapter never reached its slow build"
        time.sleep(0.1)
    kernel = int(pid_file.read_text())
    os.killpg(run.pid, signal.SIGKILL)  # the runner and its process group ...
    os.kill(kernel, signal.SIGKILL)  # ... and the kernel, which jupyter starts in its own session
    run.wait(timeout=30)
    things = tmp_path / "artifacts" / f"v{STORE_VERSION}" / "standard" / "thing"
    complete = sorted(p.name for p in things.iterdir() if not p.name.startswith("."))
    partial = [p for p in things.iterdir() if p.name.startswith(".tmp-")]
    assert len(complete) == 1 and (things / complete[0] / "meta.json").is_file()
    assert len(partial) == 1 and (partial[0] / "b.txt").read_text() == "half" and not (partial[0] / "meta.json").exists()
    a_meta = (things / complete[0] / "meta.json").read_text()

    rerun = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=240)
    assert rerun.returncode == 0, rerun.stdout
    assert log.read_text().splitlines() == ["build a", "build b", "build b"]  # a reused, b rebuilt from scratch
    assert (things / complete[0] / "meta.json").read_text() == a_meta
    assert not [p for p in things.iterdir() if p.name.startswith(".")]  # the partial build was swept
    finals = sorted(p for p in things.iterdir())
    assert len(finals) == 2 and {(p / "meta.json").is_file() for p in finals} == {True}


# ---------------------------------------------------------------------------- stale / corrupt checkpoints
@pytest.mark.timeout(120)
def test_stale_or_corrupt_checkpoints_are_discarded_with_a_message(tmp_path):
    th.set_num_threads(1)
    cfg = {"run": "a"}
    ref = resume_or_start(tmp_path / "ref", _build(), 800, every_epochs=1, keep=5, config=cfg, verbose=False)
    d = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        resume_or_start(d, _build(), 800, every_epochs=1, keep=5, callback=Interrupt(700), config=cfg, verbose=False)
    assert [c.num_timesteps for c in list_checkpoints(d)] == [200, 400, 600]
    # newest: made by another torch; next: a torn model.zip; then a good one
    state = json.loads((d / "ckpt-000000000600" / "state.json").read_text())
    state["provenance"]["versions"]["torch"] = "0.0.1"
    (d / "ckpt-000000000600" / "state.json").write_text(json.dumps(state))
    (d / "ckpt-000000000400" / "model.zip").write_bytes(b"PK\x03\x04 torn")
    lines: list[str] = []
    model = resume_or_start(d, _build(), 800, every_epochs=1, keep=5, config=cfg, log=lines.append)
    assert lines[0].startswith("[checkpoint] discarding ckpt-000000000600: made by other versions: torch 0.0.1 ->")
    assert lines[1].startswith("[checkpoint] discarding ckpt-000000000400: cannot be loaded")
    assert "resuming PPOLagrangian from ckpt-000000000200" in lines[2]
    _assert_same_training(ref, model)
    # a checkpoint of another config is not resumed: the run starts over (and still ends the same)
    lines.clear()
    other = resume_or_start(d, _build(), 800, every_epochs=1, keep=5, config={"run": "b"}, log=lines.append)
    assert lines and all("made by a different config" in ln for ln in lines)
    _assert_same_training(ref, other)


# ---------------------------------------------------------------------------- SLOW: SIGKILL a pipeline stage
STAGE_SCRIPT = textwrap.dedent('''
    import sys, time
    from stable_baselines3.common.callbacks import BaseCallback
    from clsafe import pipeline
    from clsafe.book import Profile, load_book
    from clsafe.pipeline import _common

    pause = float(sys.argv[1])

    class Pause(BaseCallback):  # stands in for the progress bar; leaves the test time to kill the run
        def _on_step(self): return True
        def _on_rollout_end(self): time.sleep(pause)

    _common.progress_bar = lambda total, desc: Pause()
    prof = Profile("resume", {**load_book(sys.argv[2]).profiles["smoke"], **dict(
        algo="PPOLagrangian", total_timesteps=1200, steps_per_epoch=100, n_envs=1, cost_limit=5.0)})
    run = pipeline.first_agent(prof, "PointGoal1", 0)
    print("DONE", run.path)
''')


@pytest.mark.timeout(240)
def test_slow_sigkilled_pipeline_stage_resumes_from_its_checkpoint(tmp_path, monkeypatch):
    from clsafe.checkpoint import DEFAULT_EVERY_EPOCHS

    assert 1200 // 100 > DEFAULT_EVERY_EPOCHS  # the stage writes at least one checkpoint before it ends
    script = tmp_path / "stage.py"
    script.write_text(STAGE_SCRIPT)
    env = dict(os.environ, PYTHONPATH=str(ROOT), CLSAFE_ARTIFACTS_DIR=str(tmp_path / "artifacts"), OMP_NUM_THREADS="1")
    agents = tmp_path / "artifacts" / f"v{STORE_VERSION}" / "resume" / "agent"
    cut = subprocess.Popen([sys.executable, str(script), "0.3", str(ROOT / "book.toml")], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 150
    while not (agents.is_dir() and any(latest_checkpoint(p) for p in agents.glob(".ckpt-*"))):
        assert cut.poll() is None, f"the stage ended before its first checkpoint: {cut.stdout.read()}"
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.05)
    cut.send_signal(signal.SIGKILL)
    cut.wait(timeout=30)
    assert not [p for p in agents.iterdir() if not p.name.startswith(".")]  # no artifact yet, only temp + checkpoints
    again = subprocess.run([sys.executable, str(script), "0", str(ROOT / "book.toml")], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, timeout=150)
    assert again.returncode == 0, again.stdout
    assert "[checkpoint] resuming PPOLagrangian from ckpt-" in again.stdout
    (final,) = [p for p in agents.iterdir() if not p.name.startswith(".")]
    assert not list(agents.glob(".ckpt-*")) and not list(agents.glob(".tmp-*"))  # cleaned up after success
    # the uninterrupted stage (here, in another store) gives the same bytes
    from clsafe import pipeline
    from clsafe.book import Profile, load_book

    monkeypatch.setenv("CLSAFE_ARTIFACTS_DIR", str(tmp_path / "ref"))
    prof = Profile("resume", {**load_book(ROOT / "book.toml").profiles["smoke"], **dict(
        algo="PPOLagrangian", total_timesteps=1200, steps_per_epoch=100, n_envs=1, cost_limit=5.0)})
    ref_dir = pipeline.first_agent(prof, "PointGoal1", 0).path
    assert ref_dir.name == final.name
    assert (ref_dir / "metrics.json").read_bytes() == (final / "metrics.json").read_bytes()
    a = PPOLagrangian.load(final / "model.zip")
    b = PPOLagrangian.load(ref_dir / "model.zip")
    for (k, v), (_, w) in zip(a.policy.state_dict().items(), b.policy.state_dict().items()):
        assert th.equal(v, w), k
