"""One seed for every generator a stage draws from: ``random``, NumPy and torch (CleanRL's habit).

At the bottom of the package, beside :mod:`clsafe.numerics`, so that the stages, the executors and the doctor
take it from below instead of from one another. torch is imported when the function runs, so importing this
module stays light.
"""

from __future__ import annotations

import random

import numpy as np

__all__ = ["seed_everything"]


def seed_everything(seed: int) -> None:
    """Seed ``random``, NumPy and torch and make torch deterministic on the CPU.

    Args:
        seed: the seed of all three generators.
    """
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
