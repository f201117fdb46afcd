"""``python -m clsafe.book doctor``: what decides reproducibility here, and the golden digests.

:func:`golden_digests` runs each stage small, on the code paths the pipeline uses -- a short
PPO-Lagrangian training run on the batched env (thesis §4.1.3), its deterministic test episodes
run as one batch (§4.2.1), the trajectory dataset they record (§5.2) and a
learned support formula (Algorithm 2) -- and hashes what each produced. :data:`GOLDEN_BY_BRANCH` holds the
digests of the pinned numerics, one set per kernel branch (:mod:`clsafe.numerics`); a machine whose kernels give other
numbers gives other digests, and ``tests/book/test_golden.py`` fails there.

When the code changes what a stage computes, the digests change on purpose: run
``python -m clsafe.book doctor --json`` on each branch (``CLSAFE_KERNELS=compatible`` for the second) and copy
the new values into :data:`GOLDEN_BY_BRANCH` in the same commit, saying why.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from importlib import metadata

import numpy as np

from clsafe import numerics

__all__ = ["GOLDEN", "GOLDEN_BY_BRANCH", "golden", "golden_digests", "report", "main"]

#: The digests of :func:`golden_digests` under pinned numerics, for each kernel branch
#: (:func:`clsafe.numerics.kernel_branch`): ``avx2`` on every CPU with AVX2 and FMA, ``compatible`` where
#: ``CLSAFE_KERNELS=compatible`` is set (or, with the libm caveat of the module docstring, on a CPU without them),
#: with the package versions of requirements.txt. Changing them needs a reason in the commit message. The
#: agent, its test episodes and their dataset changed with the fused PPO-Lagrangian update (the cost critic in
#: PPO's minibatch pass); ``cost_critic_update="separate"`` still gives the digests before it on either branch
#: (agent_weights 676c5848fd32f55c, test_episodes 1db3b87021a8c7a1, trajectories ca746a3cc835dda2).
GOLDEN_BY_BRANCH = {
    "avx2": {
        "agent_weights": "0f5efea9cea65a60",
        "test_episodes": "b6020c81f4837a9b",
        "trajectories": "f9e401a3c8f30acd",
        "formula": "a77318b91140f55a",
    },
    "compatible": {
        "agent_weights": "d26f1b699c6c5c38",
        "test_episodes": "e783c42765a6fbd2",
        "trajectories": "8d181e611685fbb3",
        "formula": "a77318b91140f55a",
    },
}
#: The digests of the default branch on the project's machines (``avx2``).
GOLDEN = GOLDEN_BY_BRANCH["avx2"]

#: The small run behind the digests (kept small: the test runs it in a few seconds).
GOLDEN_RUN = {"env": "PointGoal1", "layout_seed": 0, "seed": 0, "n_envs": 2, "n_steps": 500, "batch_size": 500,
              "total_timesteps": 3000, "test_episodes": 3, "test_seed": 10_000, "record_every": 5,
              "formula_points": 120, "formula_timeout": 120.0}


def _sha(*chunks: bytes) -> str:
    h = hashlib.sha256()
    for c in chunks:
        h.update(c)
    return h.hexdigest()[:16]


def _formula_points(n: int) -> tuple[np.ndarray, tuple]:
    """``n`` uniform points of a unit square with a disc of radius 0.3 cut out: a hazard's shape."""
    rng = np.random.default_rng(7)
    pts = []
    while len(pts) < n:
        p = rng.uniform(0.0, 1.0, 2)
        if np.hypot(*(p - 0.5)) > 0.3:
            pts.append(p)
    return np.array(pts), (0.0, 0.0, 1.0, 1.0)


def golden(branch: str | None = None) -> dict[str, str]:
    """The pinned digests of ``branch`` (default: the branch in force); empty for ``native`` (nothing is pinned)."""
    return dict(GOLDEN_BY_BRANCH.get(branch or numerics.kernel_branch(), {}))


def golden_digests(run: dict | None = None) -> dict[str, str]:
    """Run every stage small and return the sha256 (16 hex digits) of what each produced.

    Args:
        run: overrides of :data:`GOLDEN_RUN` (the defaults are what :data:`GOLDEN` pins).
    """
    import torch

    from clsafe.agents import PPOLagrangian, evaluate
    from clsafe.envs import make_layout, make_vec_env
    from clsafe.seeding import seed_everything
    from clsafe.support import learn_support
    from clsafe.support import smtlib
    from clsafe.trajectories import TrajectoryDataset

    numerics.check_torch()
    cfg = {**GOLDEN_RUN, **(run or {})}
    torch.set_num_threads(1)
    seed_everything(cfg["seed"])
    venv = make_vec_env(cfg["env"], cfg["n_envs"], seed=cfg["seed"], layout_seed=cfg["layout_seed"])
    model = PPOLagrangian("MlpPolicy", venv, n_steps=cfg["n_steps"], batch_size=cfg["batch_size"], target_kl=0.02,
                          cost_limit=5.0, seed=cfg["seed"])
    model.learn(cfg["total_timesteps"])
    state = model.policy.state_dict()
    weights = _sha(*(name.encode() + state[name].detach().cpu().numpy().tobytes() for name in sorted(state)))

    ev = evaluate(model, cfg["env"], cfg["test_episodes"], deterministic=True, record_every=cfg["record_every"],
                  seed=cfg["test_seed"], progress_bar=False, batch_size=cfg["test_episodes"],
                  env_kwargs={"layout_seed": cfg["layout_seed"]})
    episodes = _sha(ev.ep_ret.astype(np.float64).tobytes(), ev.ep_cost.astype(np.float64).tobytes(),
                    ev.ep_len.astype(np.int64).tobytes())
    # every recorded position: the dataset before the clean-episode filter, so a short run's costs
    # cannot leave it empty
    ds = TrajectoryDataset(ev.positions, ev.position_episode.astype(np.int64), ev.position_step.astype(np.int64),
                           {"extents": list(make_layout(cfg["env"], cfg["layout_seed"]).extents),
                            "record_every": cfg["record_every"]})
    trajectories = _sha(ds.positions.tobytes(), ds.episode.tobytes(), ds.steps.tobytes())

    X, extents = _formula_points(cfg["formula_points"])
    f = learn_support(X, extents, timeout=cfg["formula_timeout"], seed=0)
    formula = _sha(smtlib.dumps(f).encode()) if f is not None else "no-formula"
    return {"agent_weights": weights, "test_episodes": episodes, "trajectories": trajectories, "formula": formula}


def _versions() -> dict[str, str]:
    from clsafe.artifacts import package_versions

    return package_versions()


def report(check: bool = True) -> dict:
    """The facts of :func:`clsafe.numerics.facts`, the kernels torch and numpy run, the package
    versions and (with ``check``) the golden digests against :data:`GOLDEN`."""
    import torch

    from numpy._core import _multiarray_umath as umath

    out = {"numerics": numerics.facts(), "python": platform.python_version(), "versions": _versions()}
    out["kernels"] = {
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_blas": "mkl" if torch.backends.mkl.is_available() else "other",
        "torch_threads": torch.get_num_threads(),
        "numpy_dispatch_in_use": sorted(k for k in umath.__cpu_dispatch__ if umath.__cpu_features__.get(k)),
        "numpy_blas": _numpy_blas(),
        "kernel_branch": numerics.kernel_branch(),
        "training_gemm": _training_gemm(),
    }
    if check:
        t0 = time.perf_counter()
        got = golden_digests()
        want = golden()
        out["golden"] = {k: {"expected": want.get(k), "got": v, "match": want.get(k) == v} for k, v in got.items()}
        out["golden_branch"] = numerics.kernel_branch()
        out["golden_seconds"] = round(time.perf_counter() - t0, 1)
    return out


def _training_gemm() -> str:
    """What PPO-Lagrangian's update multiplies on (:mod:`clsafe.agents.kernels`)."""
    if numerics.kernel_branch() == "compatible":
        return "torch (MKL_CBWR=COMPATIBLE)"
    try:
        from clsafe.agents import kernels

        return f"OpenBLAS {kernels.openblas_core()} (private instance, 1 thread)"
    except RuntimeError as exc:
        return f"unavailable: {exc}"


def _numpy_blas() -> str:
    try:
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]
        return f"{blas.get('name')} {blas.get('version')}"
    except Exception:  # the layout of show_config is numpy's, not ours
        return "unknown"


def main(as_json: bool = False, check: bool = True, stream=None) -> int:
    """Print :func:`report`; exit status 1 when a golden digest does not match."""
    stream = stream or sys.stdout
    rep = report(check=check)
    ok = all(g["match"] for g in rep.get("golden", {}).values())
    if as_json:
        print(json.dumps(rep, indent=2, sort_keys=True), file=stream)
        return 0 if ok else 1
    n = rep["numerics"]
    print(f"CPU          {n['cpu']['model']} ({n['cpu']['machine']}; {', '.join(n['cpu']['flags']) or 'no AVX'})", file=stream)
    print(f"libc         {n['libc']}", file=stream)
    print(f"numerics     {n['mode']}, {'in force' if n['pinned'] else 'NOT in force'}", file=stream)
    for k, v in n["environment"].items():
        print(f"  {k:<24} {v if v is not None else '(unset)'}", file=stream)
    for k, v in rep["kernels"].items():
        print(f"kernels      {k}: {v}", file=stream)
    print("versions     " + ", ".join(f"{k} {v}" for k, v in rep["versions"].items()), file=stream)
    if not {"avx2", "fma"} <= set(n["cpu"]["flags"]):
        print("warning      this CPU lacks AVX2/FMA: glibc's libm picks other variants, so MuJoCo's trajectories "
              "can differ from an AVX2 machine's, and training runs the compatible kernel branch, whose agents "
              "differ from the golden ones", file=stream)
    for k, g in rep.get("golden", {}).items():
        mark = "ok" if g["match"] else f"DIFFERS (expected {g['expected'] or '(unset)'})"
        print(f"golden       {k:<14} {g['got']}  {mark}", file=stream)
    if "golden" in rep:
        print(f"golden       the {rep['golden_branch']} kernel branch's digests", file=stream)
        print(f"golden       {'all match' if ok else 'some differ: this machine gives other numbers'} "
              f"({rep['golden_seconds']} s)", file=stream)
    return 0 if ok else 1
