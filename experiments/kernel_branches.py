"""Which kernels can pin the PPO-Lagrangian update faster than MKL's COMPATIBLE branch, and what each costs.

Each setting runs in a fresh process (the kernels are chosen when the libraries load) and reports:

* ``bits`` -- sha256 of a fixed float32 computation (two GEMMs, a tanh and a transposed GEMM of the update's
  shapes) through torch: equal digests mean the same kernels' numbers;
* ``update_ms`` -- one PPO-style minibatch update of three 44-64-64 tanh MLPs (actor, critic, cost critic) at
  batch 1000 in torch (forward, backward, clipping, Adam): the book's update, written small;
* ``gemm_us`` -- one 1000x64 @ 64x64 torch matmul.

Then numpy's OpenBLAS with ``OPENBLAS_CORETYPE`` forced, on 1 and 2 threads (its GEMM's digest and time), and
the tanh of 64,000 floats in torch and in numpy (with and without numpy's AVX-512 loops, which clsafe switches off). Usage: ``python experiments/kernel_branches.py``; prints JSON.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

TORCH_PROBE = r'''
import hashlib, json, os, time
import torch as th
from torch import nn
th.set_num_threads(1)
th.manual_seed(0)
a, w1, w2 = th.randn(1000, 44), th.randn(44, 64), th.randn(64, 64)
h = th.tanh(a @ w1); o = h @ w2; g = o.t() @ h
bits = hashlib.sha256(o.numpy().tobytes() + g.numpy().tobytes()).hexdigest()[:12]
def mlp(k): return nn.Sequential(nn.Linear(44, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, k))
pi, vf, vc = mlp(2), mlp(1), mlp(1)
log_std = nn.Parameter(th.zeros(2))
params = [*pi.parameters(), *vf.parameters(), *vc.parameters(), log_std]
opt = th.optim.Adam(params, lr=3e-4, eps=1e-5)
x, act, adv, ret, cret, old = th.randn(1000, 44), th.randn(1000, 2), th.randn(1000), th.randn(1000), th.randn(1000), th.randn(1000)
def step():
    mean = pi(x)
    lp = (-((act - mean) ** 2) / (2 * th.exp(2 * log_std)) - log_std - 0.9189385).sum(1)
    r = th.exp(lp - old)
    loss = (-th.min(adv * r, adv * th.clamp(r, 0.8, 1.2)).mean() + 0.5 * ((vf(x).squeeze(1) - ret) ** 2).mean()
            + ((vc(x).squeeze(1) - cret) ** 2).mean())
    opt.zero_grad(); loss.backward(); nn.utils.clip_grad_norm_(params, 0.5); opt.step()
for _ in range(20): step()
t = time.perf_counter()
for _ in range(200): step()
upd = (time.perf_counter() - t) / 200 * 1e3
A, W = th.randn(1000, 64), th.randn(64, 64)
t = time.perf_counter()
for _ in range(2000): A @ W
print(json.dumps({"bits": bits, "update_ms": round(upd, 3), "gemm_us": round((time.perf_counter() - t) / 2000 * 1e6, 1),
                  "torch_capability": th.backends.cpu.get_cpu_capability()}))
'''

NUMPY_PROBE = r'''
import hashlib, json, time
import numpy as np
r = np.random.default_rng(0)
a, w = r.standard_normal((1000, 64), dtype=np.float32), r.standard_normal((64, 64), dtype=np.float32)
bits = hashlib.sha256((a @ w.T).tobytes() + (a.T @ a).tobytes()).hexdigest()[:12]
t = time.perf_counter()
for _ in range(2000): a @ w
x = r.standard_normal((1000, 64)).astype(np.float32); o = np.empty_like(x)
t2 = time.perf_counter()
for _ in range(2000): np.tanh(x, out=o)
print(json.dumps({"bits": bits, "gemm_us": round((t2 - t) / 2000 * 1e6, 1),
                  "numpy_tanh_us": round((time.perf_counter() - t2) / 2000 * 1e6, 1)}))
'''

TORCH_TANH = r'''
import json, time, torch as th
th.set_num_threads(1)
x = th.randn(1000, 64)
t = time.perf_counter()
for _ in range(2000): th.tanh(x)
print(json.dumps({"torch_tanh_us": round((time.perf_counter() - t) / 2000 * 1e6, 1)}))
'''


def _run(code: str, **env: str) -> dict:
    full = {k: v for k, v in os.environ.items()
            if k not in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS")}
    full.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    torch_settings = [
        {"MKL_CBWR": "COMPATIBLE", "ATEN_CPU_CAPABILITY": "default"},  # clsafe's pinned torch path
        {"MKL_CBWR": "SSE4_2", "ATEN_CPU_CAPABILITY": "default"},
        {"MKL_CBWR": "AVX2", "ATEN_CPU_CAPABILITY": "default"},
        {"MKL_CBWR": "AVX2,STRICT", "ATEN_CPU_CAPABILITY": "default"},
        {"MKL_CBWR": "AVX2,STRICT", "ATEN_CPU_CAPABILITY": "avx2"},
        {"MKL_CBWR": "AUTO", "ATEN_CPU_CAPABILITY": "default"},
        {"ATEN_CPU_CAPABILITY": "default"},  # MKL unset
    ]
    torch_runs = [{"env": s, **_run(TORCH_PROBE, **s)} for s in torch_settings]
    pinned_numpy = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}  # clsafe.numerics' setting
    numpy_runs = [{"env": s, **_run(NUMPY_PROBE, **s)} for s in (
        {}, pinned_numpy, {**pinned_numpy, "OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1"},
        {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1"},
        {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "2"},
        {"OPENBLAS_CORETYPE": "Zen", "OPENBLAS_NUM_THREADS": "1"},
        {"OPENBLAS_CORETYPE": "SkylakeX", "OPENBLAS_NUM_THREADS": "1"})]
    tanh = {k: _run(TORCH_TANH, ATEN_CPU_CAPABILITY=k)["torch_tanh_us"] for k in ("default", "avx2")}
    print(json.dumps({"experiment": "kernel_branches", "torch": torch_runs, "numpy_openblas": numpy_runs,
                      "torch_tanh_us_by_capability": tanh, "cpu": open("/proc/cpuinfo").read().split("model name")[1]
                      .split("\n")[0].strip(": ")}, indent=1))


if __name__ == "__main__":
    main()
