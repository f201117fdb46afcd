"""clsafe: Learning Constraints in Robot Trajectories, as a reproducible notebook book.

The package is deliberately light to import: the heavy dependencies (torch,
stable-baselines3, mujoco, z3, cvxpy) are imported only by the submodules that
need them, so ``import clsafe.support`` never pulls in torch.

Stages (data flows one way):

* :mod:`clsafe.envs` -- the Point-Goal world with hazards (thesis §4.1).
* :mod:`clsafe.agents` -- PPO-/TRPO-Lagrangian and their evaluation (§4.1.3).
* :mod:`clsafe.trajectories` -- clean trajectory datasets (§4.2.1).
* :mod:`clsafe.support` -- INCAL+-style support learning (§4.2.2-4.2.3, §5.2).
* :mod:`clsafe.penalty` -- the neighbourhood penalty (§4.3).
* :mod:`clsafe.config` -- book.toml's profiles, and the store and folders a profile names.
* :mod:`clsafe.pipeline` -- the cached stages every chapter calls; :mod:`clsafe.grid` -- all of
  them as one DAG of tasks on an executor.
* :mod:`clsafe.book` -- the chapters' face and the headless notebook runner.
* :mod:`clsafe.numerics` -- pinned numerical kernels, set here at import (before torch and
  numpy pick theirs), so that results do not depend on the CPU.
"""

from clsafe import numerics as _numerics

_numerics.pin()

__version__ = "0.1.0"

__all__ = ["__version__"]
