"""Which numerical settings change a short training run's weights?  (lab notes: experiments/README.md)

Trains a small PPO-Lagrangian agent on Env-1 and prints one JSON line: the settings, the sha256 of
every policy parameter, a digest of a few numpy transcendental results, and the wall time. Run it under
different environment variables (MKL_CBWR, ATEN_CPU_CAPABILITY, NPY_DISABLE_CPU_FEATURES, ...) and
compare the digests; the variables must be set before Python starts, since the kernels are picked at load.

    python experiments/numerics_digest.py --steps 12000
"""

import argparse
import hashlib
import json
import os
import time

import numpy as np
import torch

torch.set_num_threads(1)
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from clsafe.agents import PPOLagrangian  # noqa: E402
from clsafe.envs import make_env  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=12000)
args = ap.parse_args()

rng = np.random.default_rng(0)
x = rng.normal(size=200_000) * 3
funcs = (np.exp, np.sin, np.cos, np.tanh, np.log1p, lambda v: np.arctan2(v, 1.3), np.sqrt)
numpy_digest = hashlib.sha256(b"".join(f(np.abs(x) if f in (np.log1p, np.sqrt) else x).tobytes() for f in funcs)).hexdigest()[:12]
mat = rng.normal(size=(64, 64))
blas_digest = hashlib.sha256((mat @ mat).tobytes()).hexdigest()[:12]

t0 = time.perf_counter()
torch.manual_seed(0)
np.random.seed(0)
venv = DummyVecEnv([lambda: make_env("PointGoal1", layout_seed=0) for _ in range(2)])
venv.seed(0)
model = PPOLagrangian("MlpPolicy", venv, n_steps=1000, batch_size=500, target_kl=0.02, cost_limit=5.0, seed=0)
model.learn(args.steps)
h = hashlib.sha256()
for name, p in sorted(model.policy.state_dict().items()):
    h.update(name.encode())
    h.update(p.detach().cpu().numpy().tobytes())
keys = ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE", "GLIBC_TUNABLES")
print(json.dumps({"settings": {k: os.environ.get(k) for k in keys if os.environ.get(k)},
                  "torch_capability": torch.backends.cpu.get_cpu_capability(),
                  "weights": h.hexdigest()[:16], "numpy_math": numpy_digest, "numpy_blas": blas_digest,
                  "seconds": round(time.perf_counter() - t0, 1)}))
