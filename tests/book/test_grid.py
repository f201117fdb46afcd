"""The grid on executors: the DAG, the plan, artifacts as tars, and real Ray (a loopback-only head).

One Ray head per session (``ray start --head --block`` on a free port, its own temp dir, HOME and
token in a temporary folder, no dashboard), stopped by its pid -- never ``ray stop``. The tiny
profile (``grid_tiny.py``) runs every stage on two environments x two seeds in about a minute.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from clsafe.artifacts import STORE_VERSION
from clsafe import book, grid, pipeline
from clsafe.artifacts import ArtifactStore
from clsafe.executors import LocalExecutor, RayExecutor, make_executor
from grid_tiny import TINY, tiny_profile

ROOT = Path(__file__).resolve().parents[2]
LOOPBACK = {"127.0.0.1", "::ffff:127.0.0.1", "::1"}


# ---------------------------------------------------------------------------- helpers
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tree(pid: int) -> list[psutil.Process]:
    try:
        root = psutil.Process(pid)
        return [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _listening(procs) -> list[tuple[int, str, str, int]]:
    out = []
    for p in procs:
        try:
            for c in p.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN:
                    out.append((p.pid, p.name(), c.laddr.ip, c.laddr.port))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return out


def _toml(value) -> str:
    """A TOML value: JSON for scalars and lists, inline tables for dicts (the second_agents entries)."""
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return json.dumps(value)


def _tiny_book(root: Path) -> Path:
    """A book.toml beside the real chapters with the real profiles plus ``tiny`` (grid_tiny.TINY)."""
    real = book.load_book(ROOT / "book.toml")
    root.mkdir(parents=True, exist_ok=True)
    ch = ",\n".join(f'  {{ file = "{c.file}", timeout = {c.timeout} }}' for c in real.chapters)
    text = (f'[book]\ntitle = "Tiny grid"\nauthors = ["t"]\ndescription = "d"\nsrc = "{ROOT / "notebooks"}"\n\n'
            f"[clsafe]\nchapters = [\n{ch}\n]\n")
    profiles = {n: dict(p) for n, p in real.profiles.items()} | {"tiny": dict(tiny_profile())}
    defaults = {k: v for k, v in profiles["smoke"].items() if k not in book.PROFILE_OWN_KNOBS}
    text += "\n[clsafe.defaults]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in defaults.items())
    for name, knobs in profiles.items():
        text += f"\n[clsafe.profiles.{name}]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in knobs.items())
    (root / "book.toml").write_text(text)
    return root


def _artifacts(store_root: Path) -> list[str]:
    return sorted(f"{k.name}/{a.name}" for k in store_root.iterdir() if k.is_dir()
                  for a in k.iterdir() if not a.name.startswith("."))


def _leftovers(store_root: Path) -> list[str]:
    return sorted(str(p.relative_to(store_root)) for p in store_root.glob("*/.*"))


def _same_content(a: Path, b: Path) -> None:
    """Every result file of two copies of an artifact is equal (meta.json, model zips and wall times aside)."""
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()), a
    for n in names:
        if n in ("meta.json", "model.zip"):
            continue
        if n.endswith(".npz"):
            with np.load(a / n) as za, np.load(b / n) as zb:
                assert sorted(za.files) == sorted(zb.files)
                for k in za.files:
                    assert np.array_equal(za[k], zb[k]), (a, n, k)
        elif n == "info.json":
            ia, ib = json.loads((a / n).read_text()), json.loads((b / n).read_text())
            assert ia.get("score") == ib.get("score") and ia.get("n_points") == ib.get("n_points"), a
        else:
            assert (a / n).read_bytes() == (b / n).read_bytes(), (a, n)


def _cli(args, env, timeout=600):
    return subprocess.run([sys.executable, "-m", "clsafe.book", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def ray_env(tmp_path_factory):
    """HOME and the Ray token in a temporary folder, no usage report, every Ray socket on loopback."""
    tmp = tmp_path_factory.mktemp("rayenv")
    (tmp / "home").mkdir()
    token = tmp / "auth_token"
    token.write_text(os.urandom(32).hex())
    return {"HOME": str(tmp / "home"), "RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
            "RAY_AUTH_TOKEN_PATH": str(token)}


@pytest.fixture(scope="session")
def ray_head(tmp_path_factory, ray_env):
    """A Ray head on 127.0.0.1 (``ray start --head --block``), stopped by its pid at the end of the session."""
    tmp = tmp_path_factory.mktemp("rayhead")
    port = _free_port()
    env = {**os.environ, **ray_env, "PYTHONPATH": str(ROOT)}
    env.pop("RAY_AUTH_TOKEN", None)
    ray_cli = Path(sys.executable).with_name("ray")
    cmd = [str(ray_cli), "start", "--head", "--block", "--port", str(port), "--node-ip-address", "127.0.0.1",
           "--temp-dir", str(tmp / "ray"), "--object-store-memory", str(100 * 1024 * 1024), "--num-cpus", "2",
           "--include-dashboard", "false", "--disable-usage-stats"]
    log = open(tmp / "head.log", "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 90
    while True:
        assert proc.poll() is None, (tmp / "head.log").read_text()
        if "--block" in (tmp / "head.log").read_text() and any(port == lp for *_, lp in _listening(_tree(proc.pid))):
            break
        assert time.monotonic() < deadline, "the Ray head did not start in 90 s:\n" + (tmp / "head.log").read_text()
        time.sleep(0.5)
    yield {"address": f"127.0.0.1:{port}", "pid": proc.pid, "env": env}
    procs = _tree(proc.pid)
    proc.send_signal(signal.SIGTERM)  # ray start --block stops every process it started
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
    _, alive = psutil.wait_procs(procs, timeout=20)
    for p in alive:  # the head's own children only
        p.kill()
    log.close()


@pytest.fixture
def ray_client_env(monkeypatch, ray_env):
    for k, v in ray_env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("RAY_AUTH_TOKEN", raising=False)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


@pytest.fixture(scope="session")
def tiny_book(tmp_path_factory):
    return _tiny_book(tmp_path_factory.mktemp("tinybook"))


@pytest.fixture(scope="session")
def local_store(tmp_path_factory, tiny_book):
    """The tiny grid built once with ``--executor local --workers 2`` (the CLI), shared by the tests below."""
    art = tmp_path_factory.mktemp("art_local")
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLSAFE_")}
    env.update(CLSAFE_ROOT=str(tiny_book), CLSAFE_ARTIFACTS_DIR=str(art), PYTHONPATH=str(ROOT))
    r = _cli(["run", "--profile", "tiny", "--executor", "local", "--workers", "2", "--grid-only"], env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    return art / f"v{STORE_VERSION}" / "tiny", r.stdout


def _copy_without(src: Path, dst: Path, kind: str) -> Path:
    shutil.copytree(src, dst)
    shutil.rmtree(dst / kind)
    return dst


# ---------------------------------------------------------------------------- no Ray needed
def test_the_dag_follows_the_profile():
    prof = tiny_profile()
    tasks = grid.build_dag(prof)
    names = [t.name for t in tasks]
    assert len(names) == len(set(names))
    by_stage = {s: [t for t in tasks if t.stage == s] for s in grid.STAGES}
    n = len(TINY["envs"]) * len(TINY["seeds"])
    # base agents, their unconstrained references, plus the PPO/TRPO pair (z = cost_limit is the base agent: one task)
    assert len(by_stage["agent"]) == 2 * n + 2 * len(TINY["seeds"])
    assert sum(t.params["overrides"].get("agent_kwargs") == {"lagrangian": "none"} for t in by_stage["agent"]) == n
    assert all(t.params["sampled_test"] == (t.params["random_baseline"] or "agent_kwargs" in t.params["overrides"])
               for t in by_stage["agent"])
    # three formulas of chapters 02-04 and 06 per env and seed, and chapter 06's from the clean data + the cost events
    assert len(by_stage["trajectories"]) == n and len(by_stage["formula"]) == 4 * n
    with_events = [t for t in by_stage["formula"] if t.params.get("negatives")]
    assert len(with_events) == n and all(t.params["regime"] == "trajectories" for t in with_events)
    assert all([d.split()[0] for d in t.deps] == ["trajectories"] for t in with_events)
    assert len(by_stage["whole_area"]) == n * len(TINY["sample_sizes"]) + 1
    assert len(by_stage["second_agent"]) == n * len(TINY["second_agents"])
    # the shielded tests of chapter 06: a learned formula's shield after its formula, the oracle's without one
    shielded = {t.params["formula_regime"]: [d.split()[0] for d in t.deps] for t in by_stage["shielded_test"]}
    assert len(by_stage["shielded_test"]) == 3 * n
    assert shielded == {"trajectories": ["agent", "trajectories", "formula"],
                        "cost_events": ["agent", "trajectories", "formula"], "oracle": ["agent", "trajectories"]}
    events_shield = [t for t in by_stage["shielded_test"] if t.params["formula_regime"] == "cost_events"]
    assert all(set(t.deps) & {w.name for w in with_events} for t in events_shield)  # the formula with the events
    seen = set()
    for t in tasks:  # dependencies first
        assert set(t.deps) <= seen, t.name
        seen.add(t.name)
        assert t.core_seconds > 0
    uniform = [t for t in by_stage["formula"] if t.params["regime"] == "uniform"]
    assert uniform and all(t.deps == () for t in uniform)  # no trajectory needed
    sa = by_stage["second_agent"][0]
    assert [d.split()[0] for d in sa.deps] == ["agent", "trajectories", "formula"]
    # the paper profile's second agents: repeats x variants x envs x seeds
    paper = book.profile("paper")
    from clsafe import pipeline

    assert sum(t.stage == "second_agent" for t in grid.build_dag(paper)) == \
        len(paper.envs) * len(paper.seeds) * len(pipeline.second_agent_variants(paper)) * paper.second_agent_repeats


def test_plan_numbers_add_up_and_the_cli_prints_them():
    p = grid.plan(book.profile("paper"), workers=(2, 16, 64))
    assert p["core_hours"] == pytest.approx(sum(s["core_hours"] for s in p["stages"].values()))
    for n, w in p["wall"].items():
        assert w["bound_hours"] == pytest.approx(max(p["critical_path_hours"], p["core_hours"] / n))
        assert w["scheduled_hours"] >= w["bound_hours"] - 1e-9  # no schedule beats the bound
    assert p["wall"][64]["scheduled_hours"] < p["wall"][2]["scheduled_hours"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = _cli(["plan", "--profile", "paper", "--workers", "16"], env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "second_agent" in r.stdout and "critical path" in r.stdout and "core-hours" in r.stdout
    assert "train_steps_per_s" in r.stdout  # where each rate comes from
    bad = _cli(["run", "--profile", "smoke", "--workers", "2"], env, timeout=300)
    assert bad.returncode == 1 and "--executor" in bad.stderr
    bad = _cli(["run", "--profile", "smoke", "--executor", "ray", "--address", "nohost", "--grid-only"], env, timeout=300)
    assert bad.returncode == 1 and "HOST:PORT" in bad.stderr


def test_commit_is_atomic_and_never_writes_twice(tmp_path):
    store = ArtifactStore(tmp_path / "src")
    cfg = {"x": 1}
    src = store.get_or_build("thing", cfg, lambda out: (out / "a.txt").write_text("hello"))
    data = grid.tar_artifact(src)
    dst = tmp_path / "dst"
    assert grid.commit_artifact(dst, f"thing/{src.name}", data) is True
    first = (dst / "thing" / src.name / "meta.json").stat().st_mtime_ns
    assert grid.commit_artifact(dst, f"thing/{src.name}", data) is False  # a duplicate lands once
    assert (dst / "thing" / src.name / "meta.json").stat().st_mtime_ns == first
    assert ArtifactStore(dst).is_fresh("thing", cfg) and (dst / "thing" / src.name / "a.txt").read_text() == "hello"
    with pytest.raises(ValueError, match="corrupt"):  # a tar of another hash is refused
        grid.commit_artifact(dst, "thing/0000000000000000", data)
    assert _leftovers(dst) == []


def test_the_grid_step_records_its_time_per_stage_in_timings_json(tiny_book, local_store):
    """`run --executor` leaves the grid's wall time and its built tasks' seconds per stage in timings.json."""
    from clsafe import grid

    rec = json.loads((tiny_book / "build" / "tiny" / "timings.json").read_text())
    g = rec["grid"]
    assert rec["profile"] == "tiny" and g["executor"] == "local" and g["workers"] == 2
    n_tasks = len(grid.build_dag(book.load_book(tiny_book / "book.toml").profile("tiny")))
    assert g["built"] + g["cached"] == n_tasks and g["built"] > 0 and g["wall_seconds"] > 0
    assert set(g["stages"]) <= set(grid.STAGES) and sum(s["tasks"] for s in g["stages"].values()) == g["built"]
    assert all(s["task_seconds"] > 0 for s in g["stages"].values())


def test_a_raising_task_fails_the_run_naming_task_config_and_traceback(tmp_path, monkeypatch, local_store):
    store, _ = local_store
    _copy_without(store, tmp_path / f"v{STORE_VERSION}" / "tiny", "trajectories")
    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path))
    monkeypatch.setenv(grid.FAULT_ENV, "raise:trajectories")
    prof = tiny_profile()
    tasks = [t for t in grid.build_dag(prof) if t.name in ("agent PointGoal1 seed 0 base", "trajectories PointGoal1 seed 0")]
    with pytest.raises(grid.GridTaskFailed) as e:
        grid.run_grid(prof, LocalExecutor(1), tasks=tasks, progress=False)
    msg = str(e.value)
    assert "'trajectories PointGoal1 seed 0'" in msg and '"env": "PointGoal1"' in msg
    assert "Traceback" in msg and "fault injected" in msg
    assert not any(a.startswith("trajectories/") for a in _artifacts(tmp_path / f"v{STORE_VERSION}" / "tiny"))  # nothing committed
    assert _leftovers(tmp_path / f"v{STORE_VERSION}" / "tiny") == []


def test_local_worker_killed_mid_task_is_retried_and_lands_once(tmp_path, monkeypatch, local_store):
    store, _ = local_store
    _copy_without(store, tmp_path / f"v{STORE_VERSION}" / "tiny", "trajectories")
    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path))
    monkeypatch.setenv(grid.FAULT_ENV, f"kill-once:trajectories:{tmp_path / 'markers'}")
    prof = tiny_profile()
    tasks = [t for t in grid.build_dag(prof) if t.name in ("agent PointGoal1 seed 0 base", "trajectories PointGoal1 seed 0")]
    res = grid.run_grid(prof, LocalExecutor(1), tasks=tasks, progress=False)
    assert res.attempts["trajectories PointGoal1 seed 0"] == 2 and len(list((tmp_path / "markers").iterdir())) == 1
    assert res.status == {"agent PointGoal1 seed 0 base": "cached", "trajectories PointGoal1 seed 0": "built"}
    got = [a for a in _artifacts(tmp_path / f"v{STORE_VERSION}" / "tiny") if a.startswith("trajectories/")]
    assert len(got) == 1 and _leftovers(tmp_path / f"v{STORE_VERSION}" / "tiny") == []
    _same_content(tmp_path / f"v{STORE_VERSION}" / "tiny" / got[0], store / got[0])


def test_driver_killed_mid_grid_resumes_with_the_same_command(tmp_path, tiny_book, local_store):
    store, _ = local_store
    art = tmp_path / "art"
    _copy_without(store, art / f"v{STORE_VERSION}" / "tiny", "whole_area")
    shutil.rmtree(art / f"v{STORE_VERSION}" / "tiny" / "formula")
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLSAFE_")}
    env.update(CLSAFE_ROOT=str(tiny_book), CLSAFE_ARTIFACTS_DIR=str(art), PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "clsafe.book", "run", "--profile", "tiny", "--executor", "local", "--workers", "1",
           "--grid-only"]
    run = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                           start_new_session=True)
    lines = []
    for line in run.stdout:  # kill the driver and its workers once the first task was built
        lines.append(line)
        if ": built in" in line:
            break
    os.killpg(run.pid, signal.SIGKILL)
    run.wait(timeout=30)
    first = next(ln for ln in lines if ": built in" in ln).split("] ", 1)[1].split(":")[0].split(") ", 1)[1]
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"{first}: cached" in again.stdout  # the complete artifact is reused, not rebuilt
    assert _artifacts(art / f"v{STORE_VERSION}" / "tiny") == _artifacts(store)
    assert [p for p in _leftovers(art / f"v{STORE_VERSION}" / "tiny") if not p.split("/")[1].startswith(".tmp-")] == []


def test_the_grid_is_the_one_way_to_run_in_parallel():
    """second_agents starts no pool of its own (the grid trains the second agents side by side); bad executors are refused."""
    import inspect

    from clsafe import pipeline

    assert "Executor" not in inspect.getsource(pipeline.second_agents)
    assert "workers" not in inspect.signature(pipeline.second_agents).parameters
    with pytest.raises(ValueError, match="workers"):
        LocalExecutor(0)
    with pytest.raises(ValueError, match="--executor"):
        make_executor("slurm")
    with pytest.raises(ValueError, match="--address"):
        make_executor("local", address="127.0.0.1:1")


# ---------------------------------------------------------------------------- real Ray
def test_the_head_listens_on_loopback_only(ray_head):
    socks = _listening(_tree(ray_head["pid"]))
    assert socks, "the head listens nowhere?"
    outside = [s for s in socks if s[2] not in LOOPBACK]
    assert outside == [], f"Ray sockets outside loopback: {outside}"


def test_ray_gives_the_same_artifacts_and_metrics_as_local(tmp_path, ray_head, tiny_book, local_store):
    store, _ = local_store
    env = {k: v for k, v in ray_head["env"].items() if not k.startswith("CLSAFE_")}
    env.update(CLSAFE_ROOT=str(tiny_book), CLSAFE_ARTIFACTS_DIR=str(tmp_path))
    r = _cli(["run", "--profile", "tiny", "--executor", "ray", "--address", ray_head["address"], "--grid-only"], env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    ray_store = tmp_path / f"v{STORE_VERSION}" / "tiny"
    assert _artifacts(ray_store) == _artifacts(store) and len(_artifacts(store)) > 30
    for a in _artifacts(store):
        _same_content(ray_store / a, store / a)
        meta = json.loads((ray_store / a / "meta.json").read_text())
        assert meta["task"]["torch_threads"] == 1 and meta["task"]["executor"] == "ray"
        assert meta["config_hash"] == a.split("/")[1]
    assert _leftovers(ray_store) == []
    # the head's workers stay on loopback too
    assert [s for s in _listening(_tree(ray_head["pid"])) if s[2] not in LOOPBACK] == []


def test_ray_worker_killed_mid_task_is_retried_and_lands_once(tmp_path, monkeypatch, ray_head, ray_client_env,
                                                               local_store):
    store, _ = local_store
    _copy_without(store, tmp_path / f"v{STORE_VERSION}" / "tiny", "trajectories")
    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path))
    monkeypatch.setenv(grid.FAULT_ENV, f"kill-once:trajectories:{tmp_path / 'markers'}")
    prof = tiny_profile()
    tasks = [t for t in grid.build_dag(prof) if t.stage == "trajectories" or
             (t.stage == "agent" and t.params["random_baseline"])]
    ex = RayExecutor(ray_head["address"], max_retries=2)
    try:
        res = grid.run_grid(prof, ex, tasks=tasks, progress=False)
    finally:
        ex.close()
    assert len(list((tmp_path / "markers").iterdir())) == 4  # every trajectories task died once ...
    assert all(res.status[t.name] == "built" for t in tasks if t.stage == "trajectories")  # ... and landed
    got = [a for a in _artifacts(tmp_path / f"v{STORE_VERSION}" / "tiny") if a.startswith("trajectories/")]
    assert got == [a for a in _artifacts(store) if a.startswith("trajectories/")] and _leftovers(tmp_path / f"v{STORE_VERSION}" / "tiny") == []
    for a in got:
        _same_content(tmp_path / f"v{STORE_VERSION}" / "tiny" / a, store / a)


def test_ray_without_an_address_starts_and_stops_its_own(tmp_path, monkeypatch, ray_client_env, local_store):
    import ray

    store, _ = local_store
    _copy_without(store, tmp_path / f"v{STORE_VERSION}" / "tiny", "formula")
    monkeypatch.setenv(book.ARTIFACTS_ENV, str(tmp_path))
    prof = tiny_profile()
    tasks = [t for t in grid.build_dag(prof) if t.name == "formula PointGoal1 seed 0 uniform"]
    before = {p.pid for p in psutil.Process().children(recursive=True)}  # the session's head, if it runs
    ex = RayExecutor(None, workers=1)
    try:
        assert ray.is_initialized()
        ours = [p for p in psutil.Process().children(recursive=True)
                if p.pid not in before and p.name() in ("gcs_server", "raylet")]
        assert {p.name() for p in ours} == {"gcs_server", "raylet"}
        assert [s for s in _listening(ours) if s[2] not in LOOPBACK] == []
        res = grid.run_grid(prof, ex, tasks=tasks, progress=False)
    finally:
        ex.close()
    assert res.status == {"formula PointGoal1 seed 0 uniform": "built"}
    assert not ray.is_initialized()
    _, alive = psutil.wait_procs(ours, timeout=30)
    assert alive == []
    assert not (Path(os.environ["HOME"]) / ".ray" / "auth_token").exists()
    got = [a for a in _artifacts(tmp_path / f"v{STORE_VERSION}" / "tiny") if a.startswith("formula/")]
    assert len(got) == 1
    _same_content(tmp_path / f"v{STORE_VERSION}" / "tiny" / got[0], store / got[0])


def test_the_cli_with_ray_and_no_address_runs_an_embedded_ray_with_a_token_in_no_file(tmp_path, ray_env, tiny_book,
                                                                                      local_store):
    """A fresh driver without any token: the embedded Ray gets a random one, and nothing lands in HOME."""
    store, _ = local_store
    art = tmp_path / "art"
    _copy_without(store, art / f"v{STORE_VERSION}" / "tiny", "whole_area")
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CLSAFE_", "RAY_"))}
    env.update(HOME=str(home), CLSAFE_ROOT=str(tiny_book), CLSAFE_ARTIFACTS_DIR=str(art), PYTHONPATH=str(ROOT))
    r = _cli(["run", "--profile", "tiny", "--executor", "ray", "--workers", "1", "--grid-only"], env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    # the uniform whole-area run is always built (a trajectory one is skipped when the tiny data cannot fill its S)
    assert "(ray)" in r.stdout and f"whole_area PointGoal1 seed 0 S={pipeline.UNIFORM_WHOLE_AREA_S} uniform: built" in r.stdout
    assert _artifacts(art / f"v{STORE_VERSION}" / "tiny") == _artifacts(store) and not (home / ".ray").exists()


def test_the_oracle_second_agents_wait_for_the_first_agent_and_its_trajectories_only():
    prof = book.profile("standard")
    tasks = {t.name: t for t in grid.build_dag(prof)}
    oracle = [t for t in tasks.values() if t.stage == "second_agent" and t.params["kwargs"].get("formula_regime") == "oracle"]
    assert len(oracle) == len(prof.envs) * len(prof.seeds) * prof.second_agent_repeats
    for t in oracle:
        assert sorted(tasks[d].stage for d in t.deps) == ["agent", "trajectories"], t.deps
    learned = [t for t in tasks.values() if t.stage == "second_agent" and "formula_regime" not in t.params["kwargs"]]
    assert learned and all("formula" in [tasks[d].stage for d in t.deps] for t in learned)


def test_a_second_agent_on_the_cost_events_formula_waits_for_that_formula():
    entries = [{"label": "P = 0.1, cost events", "P": 0.1, "formula_regime": "cost_events"}]
    tasks = grid.build_dag(tiny_profile().with_knobs(second_agents=entries))
    by_name = {t.name: t for t in tasks}
    agents = [t for t in tasks if t.stage == "second_agent"]
    assert agents and all(t.params["kwargs"]["formula_regime"] == "cost_events" for t in agents)
    for t in agents:
        formulas = [by_name[d] for d in t.deps if d.startswith("formula")]
        assert len(formulas) == 1 and formulas[0].params.get("negatives") is True
        assert formulas[0].params["env"] == t.params["env"] and formulas[0].params["seed"] == t.params["seed"]


def test_an_unknown_formula_regime_names_the_four():
    from clsafe import pipeline

    with pytest.raises(ValueError, match="'cost_events'"):
        pipeline.second_agent(tiny_profile(), "PointGoal1", 0, formula_regime="events")
